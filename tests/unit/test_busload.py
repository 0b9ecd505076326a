"""The DBC's 1 kHz traffic fits in 30 % of a 1 Mbit/s bus with worst-case stuffing."""

from __future__ import annotations

from uwarm_hil.bus.busload import bus_load, frame_bits_worst_case, required_bitrate


def test_worst_case_frame_bits() -> None:
    assert frame_bits_worst_case(8) == 135  # the textbook figure for an 8-byte 11-bit frame
    assert frame_bits_worst_case(0) == 55
    assert frame_bits_worst_case(8, extended=True) == 160


def test_fast_loop_fits_in_30_percent_of_1_mbit() -> None:
    fast = sum(r["bits_per_s"] for r in bus_load() if r["cycle_ms"] <= 1)
    assert fast / 1e6 <= 0.30
    names = {r["message"] for r in bus_load() if r["cycle_ms"] <= 1}
    assert names == {"TORQUE_COMMAND", "ENCODER_FEEDBACK"}  # one frame per direction


def test_cia402_loop_is_sync_and_one_pdo_each_way_per_drive() -> None:
    rows = [r for r in bus_load(profile="cia402") if r["cycle_ms"] <= 1]
    assert sorted(r["message"] for r in rows) == ["RPDO1_J1", "RPDO1_J2", "SYNC", "TPDO1_J1",
                                                  "TPDO1_J2"]
    fast = sum(r["bits_per_s"] for r in rows)
    # by hand: SYNC 1 byte 65 bits, RPDO 4 bytes 95 bits, TPDO 8 bytes 135 bits, 1000/s
    assert fast == (65 + 2 * 95 + 2 * 135) * 1000
    assert required_bitrate(fast, 1.0) == 1_000_000  # 525 kbit/s: only 1 Mbit/s carries it
    assert required_bitrate(fast) is None  # and not within half of any classic rate


def test_cia402_all_cyclic_counts_the_status_and_challenge_frames() -> None:
    rows = {r["message"]: r for r in bus_load(profile="cia402")}
    for name in ("CONTROLLER_STATUS", "CONTROLLER_CHALLENGE", "PLANT_CHALLENGE",
                 "CONTROLLER_VERDICT", "PLANT_VERDICT"):
        assert rows[name]["cycle_ms"] == 10 and rows[name]["bits"] == 135
    # by hand: the 1 kHz loop, TPDO2 (4 bytes, 95 bits) per drive every 10 ms, heartbeats
    # (1 byte, 65 bits) every 100 ms, five 8-byte frames (135 bits) every 10 ms
    total = (65 + 2 * 95 + 2 * 135) * 1000 + 2 * 95 * 100 + 2 * 65 * 10 + 5 * 135 * 100
    assert sum(r["bits_per_s"] for r in rows.values()) == total  # 612.8 kbit/s
