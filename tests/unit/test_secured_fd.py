"""Secured CAN FD profile: 16-byte frames, full freshness, truncated CMAC."""

from __future__ import annotations

import cantools
import pytest

from uwarm_common.codec import DbcError, Status, load_codec
from uwarm_common.protocol import check_protocol
from uwarm_common.secoc import cmac
from uwarm_common.secured import SecuredReceiver, SecuredTransmitter, check_secured_profile
from uwarm_hil.bus.busload import bus_load, fd_frame_bits_worst_case

FD_DBC = "dbc/uwarm_fd_secoc.dbc"
CODEC = load_codec(FD_DBC)
KEY = bytes(range(16))
TQ = CODEC["TORQUE_COMMAND"]


def _frames(n: int, key: bytes = KEY, start: int = 100) -> list[bytes]:
    tx = SecuredTransmitter(TQ, key, start)
    tx.values[TQ.index("TorqueCmd_Joint1")] = 12.5
    return [bytes(tx.pack()) for _ in range(n)]


def test_the_fd_profile_keeps_the_protocol_and_the_classic_dbc_is_not_secured() -> None:
    check_protocol(CODEC)
    check_secured_profile(CODEC)
    with pytest.raises(DbcError, match="TORQUE_COMMAND is not a CAN FD frame"):
        check_secured_profile(load_codec())


def test_fd_frames_carry_freshness_and_a_cmac_cantools_reads() -> None:
    frame = _frames(1)[0]
    assert TQ.is_fd and len(frame) == 16
    # counter freshness: the high part the MAC covers is 0
    assert frame[12:16] == cmac(KEY, TQ.data_id.to_bytes(2, "little") + bytes(4)
                                + frame[1:12])[:4]
    db = cantools.database.load_file(FD_DBC, strict=True)
    decoded = db.get_message_by_name("TORQUE_COMMAND").decode(frame)
    assert decoded["TorqueCmd_Freshness"] == 100 and decoded["TorqueCmd_Joint1"] == 12.5


def test_any_replay_is_refused_however_old_and_forgeries_fail_the_mac() -> None:
    frames = _frames(3000)
    rx = SecuredReceiver(TQ, KEY)
    for k in range(1000, 3000):
        assert rx.accept(frames[k]) == Status.OK
        assert rx.accept(frames[k - (k - 1000)]) in (Status.STALE, Status.REPLAYED)
    forged = _frames(1, key=bytes(16), start=5000)[0]  # valid CRC, the wrong key
    assert rx.accept(forged) == Status.BAD_MAC
    assert rx.accepted == 2000 and rx.rejected[Status.REPLAYED] == 1999
    assert rx.rejected[Status.STALE] == 1 and rx.rejected[Status.BAD_MAC] == 1


def test_fd_frame_bits_and_busload_by_hand() -> None:
    # 16-byte FD frame: nominal 17 + 4 stuff + 13 = 34; data 133 + 33 stuff + 4 + 17 + 6 = 193
    assert fd_frame_bits_worst_case(16) == (34, 193)
    fast = [r for r in bus_load(FD_DBC, data_bitrate=2_000_000) if r["cycle_ms"] <= 1]
    assert {r["message"] for r in fast} == {"TORQUE_COMMAND", "ENCODER_FEEDBACK"}
    # two frames a millisecond: 2 * 1000 * (34 / 1e6 + 193 / 2e6) = 26.1 % of 1 Mbit/s
    assert sum(r["load_1mbit"] for r in fast) == pytest.approx(0.261)


class FakeClock:
    def __init__(self, us: int) -> None:
        self.us = us

    def __call__(self) -> int:
        return self.us


def test_clock_freshness_refuses_a_recording_older_than_the_window_even_at_start() -> None:
    clock = FakeClock(2**32 - 300_000)  # the microsecond clock wraps during the recording
    tx = SecuredTransmitter(TQ, KEY, clock_us=clock)
    recorded = []
    for _ in range(1500):
        recorded.append(bytes(tx.pack()))
        clock.us += 1000
    # 1.5 s after the first frame, a receiver that has just started
    rx = SecuredReceiver(TQ, KEY, clock_us=clock, window_us=1_000_000)
    assert rx.accept(recorded[0]) == Status.REPLAYED  # 1.5 s old
    assert rx.accept(recorded[499]) == Status.REPLAYED  # 1.001 s old
    assert rx.accept(recorded[501]) == Status.OK  # 0.999 s old: inside the window
    assert rx.accept(recorded[501]) == Status.STALE
    assert rx.accept(recorded[500]) == Status.REPLAYED  # older than the last accepted
    assert rx.accept(recorded[502]) == Status.OK
    assert rx.accept(recorded[510]) == Status.COUNTER_JUMP  # authentic, 7 frames missing
    assert rx.accept(recorded[511]) == Status.OK
    counts = {Status(i).name: n for i, n in enumerate(rx.rejected) if n}
    assert counts == {"REPLAYED": 3, "STALE": 1, "COUNTER_JUMP": 1} and rx.accepted == 3


def test_two_frames_in_one_microsecond_still_get_increasing_freshness() -> None:
    clock = FakeClock(10)
    tx = SecuredTransmitter(TQ, KEY, clock_us=clock)
    rx = SecuredReceiver(TQ, KEY, clock_us=clock)
    assert [rx.accept(bytes(tx.pack())) for _ in range(3)] == [Status.OK] * 3


def test_clock_freshness_macs_the_high_part_so_a_recording_one_wrap_old_fails() -> None:
    """The frame carries the low 32 bits of the microsecond clock; a recording made 2^32 us
    (71.6 min) earlier, replayed 0.5 s ahead of the genuine stream, lands inside the window
    on the wire bits alone: the MAC over the high part refuses it."""
    clock = FakeClock(5 * 2**32 + 123_456)
    tx = SecuredTransmitter(TQ, KEY, clock_us=clock)
    old = bytes(tx.pack())
    assert old[12:16] == cmac(KEY, TQ.data_id.to_bytes(2, "little")
                              + (5).to_bytes(4, "little") + old[1:12])[:4]
    clock.us += 2**32 - 500_000  # one wrap later, less 0.5 s: the recording reads 0.5 s new
    rx = SecuredReceiver(TQ, KEY, clock_us=clock)
    assert rx.accept(old) == Status.BAD_MAC
    assert rx.accept(bytes(tx.pack())) == Status.OK


def test_busload_fd_prints_the_secured_profile(capsys) -> None:
    from uwarm_hil.cli import main

    assert main(["busload", "--fd"]) == 0
    out = capsys.readouterr().out
    assert "TORQUE_COMMAND          0x100  16    1ms   227" in out  # 34 + 193 bits, by hand
    assert "  1000 kbit       26.1%" in out


def test_a_forger_on_the_peers_stream_is_a_second_talker() -> None:
    """Frames with a valid CRC that fail the MAC, interleaved with the genuine stream."""
    from uwarm_common.port import InterleaveWatch

    genuine, forged = _frames(200), _frames(200, key=bytes(16), start=10**6)
    rx, watch = SecuredReceiver(TQ, KEY), InterleaveWatch()
    verdicts = [watch.observe(rx.accept(f)) for f in genuine[:64]]
    for g, f in zip(genuine[64:], forged[64:], strict=True):
        verdicts += [watch.observe(rx.accept(f)), watch.observe(rx.accept(g))]
    assert not any(verdicts[:64]) and any(verdicts)  # armed after 64, tripped on the forger
    assert rx.rejected[Status.BAD_MAC] == 136 and rx.accepted == 200
