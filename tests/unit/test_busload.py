"""The DBC's 1 kHz traffic fits in 30 % of a 1 Mbit/s bus with worst-case stuffing."""

from __future__ import annotations

from uwarm_hil.busload import bus_load, frame_bits_worst_case


def test_worst_case_frame_bits() -> None:
    assert frame_bits_worst_case(8) == 135  # the textbook figure for an 8-byte 11-bit frame
    assert frame_bits_worst_case(0) == 55
    assert frame_bits_worst_case(8, extended=True) == 160


def test_fast_loop_fits_in_30_percent_of_1_mbit() -> None:
    fast = sum(r["bits_per_s"] for r in bus_load() if r["cycle_ms"] <= 1)
    assert fast / 1e6 <= 0.30
    names = {r["message"] for r in bus_load() if r["cycle_ms"] <= 1}
    assert names == {"TORQUE_COMMAND", "ENCODER_FEEDBACK"}  # one frame per direction
