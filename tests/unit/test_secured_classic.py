"""Secured classic profile: 8-byte TORQUE_COMMAND, 4-bit truncated freshness, 24-bit CMAC."""

from __future__ import annotations

import argparse
from pathlib import Path

import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.classic_secoc import CLASSIC_SECOC_DBC, CODEC, KEY, START_MS
from uwarm_common.codec import DbcError, Status, load_codec
from uwarm_common.config import ConfigError
from uwarm_common.port import InterleaveWatch
from uwarm_common.protocol import check_protocol, epoch_bits
from uwarm_common.secoc import cmac
from uwarm_common.secured import (
    ClassicSecuredReceiver,
    ClassicSecuredTransmitter,
    check_profile_choice,
    check_secured_classic_profile,
    cyclic_receiver,
    cyclic_transmitter,
)

TQ = CODEC["TORQUE_COMMAND"]
EPOCH_BITS = epoch_bits(CODEC, "TORQUE_COMMAND")


class FakeClock:
    def __init__(self, ms: int) -> None:
        self.ms = ms

    def __call__(self) -> int:
        return self.ms


def _tx(key: bytes = KEY, start: int = START_MS) -> ClassicSecuredTransmitter:
    return ClassicSecuredTransmitter(TQ, key, EPOCH_BITS, freshness=start)


def _rx(clock: FakeClock, sync_gap_ns: int | None = 0) -> ClassicSecuredReceiver:
    return ClassicSecuredReceiver(TQ, KEY, EPOCH_BITS, 3, clock_ms=clock,
                                  sync_gap_ns=sync_gap_ns)


def _frames(tx: ClassicSecuredTransmitter, n: int, tau1: float = 12.3) -> list[bytes]:
    tx.values[TQ.index("TorqueCmd_Joint1")] = tau1
    tx.values[TQ.index("TorqueCmd_Enable")] = 1
    return [bytes(tx.pack()) for _ in range(n)]


def _synced(clock: FakeClock, tx: ClassicSecuredTransmitter, **kw: int | None
            ) -> ClassicSecuredReceiver:
    rx = _rx(clock, **kw)  # type: ignore[arg-type]
    rx.synchronise(tx.epoch)
    return rx


def _reference_mac(frame: bytes, full: int) -> bytes:
    """Written from the DBC comment, not from the code: CMAC(key, data ID | FV >> 4 (8 bytes
    LE) | frame bytes 1..4), first 3 bytes."""
    return cmac(KEY, TQ.data_id.to_bytes(2, "little") + (full >> 4).to_bytes(8, "little")
                + frame[1:5])[:3]


def test_the_dbc_keeps_the_protocol_and_is_the_secured_classic_profile() -> None:
    check_protocol(CODEC)
    check_secured_classic_profile(CODEC)
    check_profile_choice(CODEC, True)  # a node with a key: whichever secured profile
    check_profile_choice(CODEC, False, True)  # --secured-classic
    with pytest.raises(DbcError, match="give --secured-classic"):
        check_profile_choice(CODEC, False, False)
    with pytest.raises(DbcError, match="no frame key is given"):
        check_profile_choice(CODEC, False)
    with pytest.raises(DbcError, match="--secured-classic runs the secured classic profile"):
        check_profile_choice(load_codec(), False, True)
    with pytest.raises(DbcError, match="--fd runs the secured CAN FD profile"):
        check_profile_choice(CODEC, True, False)
    assert TQ.length == 8 and not TQ.is_fd


def _edited_dbc(tmp_path: Path, old: str, new: str) -> str:
    text = Path(CLASSIC_SECOC_DBC).read_text()
    assert old in text
    path = tmp_path / "edited.dbc"
    path.write_text(text.replace(old, new))
    return str(path)


def test_the_validator_refuses_a_short_mac_and_a_mac_not_ending_the_frame(tmp_path: Path
                                                                        ) -> None:
    mac = ' SG_ TorqueCmd_MAC : 40|24@1+ (1,0) [0|16777215] "" PLANT'
    short = _edited_dbc(tmp_path, mac, ' SG_ TorqueCmd_MAC : 48|16@1+ (1,0) [0|65535] "" PLANT')
    with pytest.raises(DbcError, match="24 to 32 bits in whole bytes, and end the frame"):
        check_profile_choice(load_codec(short), False, True)
    inside = _edited_dbc(tmp_path, mac, ' SG_ TorqueCmd_MAC : 39|24@1+ (1,0) [0|16777215] "" '
                                        'PLANT')
    with pytest.raises(DbcError):  # overlaps Enable, or does not end the frame
        check_profile_choice(load_codec(inside), False, True)


def test_frames_round_trip_and_carry_the_documented_cmac() -> None:
    clock = FakeClock(START_MS)
    tx = _tx()
    rx = _synced(clock, tx)
    frames = _frames(tx, 20)
    for k, frame in enumerate(frames):
        assert len(frame) == 8
        assert frame[5:8] == _reference_mac(frame, START_MS + k)
        assert rx.accept(frame) == Status.OK
        assert rx.full == START_MS + k
    v = rx.values
    assert v[TQ.index("TorqueCmd_Joint1")] == pytest.approx(12.3, abs=0.03)  # 0.06 N m LSB
    assert v[TQ.index("TorqueCmd_Enable")] == 1
    assert rx.accepted == 20 and sum(rx.rejected) == 0


def test_a_forger_without_the_key_is_refused_by_the_mac() -> None:
    """The spoof after the controller's death: a node that saw the stream (so it knows the
    epoch, the counter and the CRC) continues it with its own key: every frame BAD_MAC."""
    clock = FakeClock(START_MS)
    tx = _tx()
    rx = _synced(clock, tx)
    for frame in _frames(tx, 50):
        assert rx.accept(frame) == Status.OK
    spoofer = _tx(key=bytes(16), start=tx.full)  # the genuine stream's next value
    verdicts = [rx.accept(frame) for frame in _frames(spoofer, 2000, tau1=20.0)]
    assert verdicts[:3] == [Status.BAD_MAC] * 3  # the next three values: the MAC fails
    assert Status.OK not in verdicts  # beyond: no longer the anchor's epoch or step either
    assert rx.accepted == 50 and sum(rx.rejected) == 2000
    assert rx.needs_sync is False  # refused frames never drop the anchor (no re-sync lure)


def test_replays_are_refused_recent_ones_and_a_whole_earlier_session() -> None:
    clock = FakeClock(START_MS)
    tx = _tx()
    recorded = _frames(tx, 300)
    rx = _rx(clock)
    rx.synchronise(((START_MS + 100) >> 4) & 0xFFFF)  # as published when frame 100 was sent
    for k in range(100, 300):
        assert rx.accept(recorded[k]) == Status.OK
        older = recorded[k - 1 - (k % 90)]
        assert rx.accept(older) in (Status.STALE, Status.REPLAYED, Status.BAD_CRC)
    assert rx.accept(recorded[-1]) == Status.STALE
    # a new session, 10 s later, with the same key: the recording never verifies
    clock.ms += 10_000
    new = _tx(start=clock.ms)
    rx2 = _synced(clock, new)
    rx2.synchronise(tx.epoch)  # ignored: only while unsynced... it is unsynced: a forged sync
    for frame in recorded:
        assert rx2.accept(frame) != Status.OK
    assert rx2.accepted == 0


def test_a_recording_one_freshness_wrap_old_fails_the_mac() -> None:
    """Epoch + counter (20 bits) wrap every 2^20 frames (17.5 min at 1 kHz); the frame
    recorded one wrap earlier has the same bytes before the MAC, and the MAC over the 64-bit
    value refuses it.  The receiver tracks across the wrap."""
    start = (START_MS | 0xFFFFF) - 10  # 10 frames before a wrap of the 20 bits
    clock = FakeClock(start)
    tx = _tx(start=start)
    rx = _synced(clock, tx)
    first = _frames(tx, 40)
    assert all(rx.accept(f) == Status.OK for f in first)
    assert rx.full == start + 39 and (rx.full & 0xFFFFF) < 40  # across the wrap
    tx.full += (1 << 20) - 40  # one wrap after the first frame
    again = _frames(tx, 1)[0]
    old_twin = first[0]
    assert again[1:5] == old_twin[1:5] and again[5:] != old_twin[5:]  # byte 0: the CRC
    rx_far = _rx(clock)
    rx_far.full = rx.full + (1 << 20) - 41
    rx_far.freshness = rx_far.full & 0xFFFFF
    rx_far.last_counter = rx_far.full & 0xF
    assert rx_far.accept(old_twin) == Status.BAD_MAC
    assert rx_far.accept(again) == Status.OK


def test_silence_after_lost_frames_is_recovered_by_the_guess() -> None:
    """Real time: our socket dropped 40 frames during a stall; the next frame's counter step
    is ambiguous, the time since the last one says where the stream is."""
    clock = FakeClock(START_MS)
    tx = _tx()
    rx = _synced(clock, tx, sync_gap_ns=None)
    frames = _frames(tx, 100)
    t = 1_000_000_000
    for k in range(10):
        assert rx.accept(frames[k], t + k * 1_000_000) == Status.OK
    assert rx.accept(frames[51], t + 51 * 1_000_000) == Status.OK
    assert rx.full == START_MS + 51


def test_lockstep_receiver_has_no_clock_bound_but_real_time_refuses_ahead() -> None:
    clock = FakeClock(START_MS)
    ahead = _tx(start=START_MS + 5_000)  # a lockstep recording that ran 5 s ahead of time
    frames = _frames(ahead, 3)
    real_time = ClassicSecuredReceiver(TQ, KEY, EPOCH_BITS, 3, clock_ms=FakeClock(
        START_MS + 5_000), sync_gap_ns=None)  # first frame: reconstructed near its clock
    real_time.synchronise(ahead.epoch)
    real_time.clock_ms = clock
    assert real_time.accept(frames[0]) == Status.REPLAYED
    lockstep = _rx(FakeClock(START_MS + 5_000))
    lockstep.synchronise(ahead.epoch)
    lockstep.clock_ms = clock
    assert [lockstep.accept(f) for f in frames] == [Status.OK] * 3


def test_nodes_get_the_secured_classic_stream_only_where_the_dbc_has_a_mac() -> None:
    tx = cyclic_transmitter(CODEC, "TORQUE_COMMAND", KEY)
    rx = cyclic_receiver(CODEC, "TORQUE_COMMAND", 3, KEY)
    assert isinstance(tx, ClassicSecuredTransmitter) and isinstance(rx, ClassicSecuredReceiver)
    fb_tx = cyclic_transmitter(CODEC, "ENCODER_FEEDBACK", KEY)
    fb_rx = cyclic_receiver(CODEC, "ENCODER_FEEDBACK", 3, KEY)
    # no MAC in the feedback frame: its authenticator frame carries it
    assert isinstance(fb_tx, ClassicSecuredTransmitter) and fb_tx.authenticator is not None
    assert isinstance(fb_rx, ClassicSecuredReceiver) and fb_rx.authenticator is not None
    plain = load_codec()  # the classic profile: no authenticator frame, bound E2E
    assert type(cyclic_transmitter(plain, "ENCODER_FEEDBACK", None)).__name__ == "Transmitter"


def test_a_forger_interleaved_with_the_genuine_stream_is_a_second_talker() -> None:
    clock = FakeClock(START_MS)
    tx = _tx()
    rx, watch = _synced(clock, tx), InterleaveWatch()
    genuine = _frames(tx, 200)
    verdicts = [watch.observe(rx.accept(f)) for f in genuine[:64]]
    forger = _tx(key=bytes(16), start=START_MS + 64)  # in step with the stream
    for g in genuine[64:]:
        f = _frames(forger, 1, tau1=-30.0)[0]
        verdicts += [watch.observe(rx.accept(f)), watch.observe(rx.accept(g))]
    assert not any(verdicts[:64]) and any(verdicts)
    assert rx.accepted == 200


DB = cantools.database.load_file(CLASSIC_SECOC_DBC, strict=True)
TORQUE = st.floats(-60, 60, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(tau1=TORQUE, tau2=TORQUE, enable=st.booleans(), echo=st.integers(0, 15),
       start=st.integers(0, 2**63))
def test_codec_matches_cantools_decode(tau1: float, tau2: float, enable: bool, echo: int,
                                       start: int) -> None:
    tx = _tx(start=start)
    v = tx.values
    v[TQ.index("TorqueCmd_Joint1")], v[TQ.index("TorqueCmd_Joint2")] = tau1, tau2
    v[TQ.index("TorqueCmd_Enable")], v[TQ.index("TorqueCmd_EchoCounter")] = enable, echo
    frame = bytes(tx.pack())
    decoded = DB.get_message_by_name("TORQUE_COMMAND").decode(frame, decode_choices=False)
    assert decoded["TorqueCmd_Joint1"] == pytest.approx(tau1, abs=0.03 + 1e-9)
    assert decoded["TorqueCmd_Joint2"] == pytest.approx(tau2, abs=0.03 + 1e-9)
    assert decoded["TorqueCmd_Enable"] == int(enable)
    assert decoded["TorqueCmd_EchoCounter"] == echo
    assert decoded["TorqueCmd_Counter"] == start & 0xF
    assert int(decoded["TorqueCmd_MAC"]).to_bytes(3, "little") == _reference_mac(frame, start)
    rx = _rx(FakeClock(start))
    rx.synchronise((start >> 4) & 0xFFFF)
    assert rx.accept(frame) == Status.OK
    for name, value in decoded.items():
        if name != "TorqueCmd_CRC":
            assert rx.values[TQ.index(name)] == pytest.approx(value)


def test_busload_secured_classic_prints_the_bit_budget(capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    from uwarm_hil.cli import main

    assert main(["busload", "--secured-classic"]) == 0
    out = capsys.readouterr().out
    # 8 + 4 counter (the truncated freshness) + 24 MAC; 4 echo + 2 x 11 + 1 enable; 1 free
    assert "TORQUE_COMMAND              64      36      27     1       4" in out
    assert "TORQUE_COMMAND          0x100   8    1ms   135" in out  # classic: 8 bytes, 135 b
    # + ENCODER_AUTH, 6 bytes (115 bits) a period: 27.0 % -> 38.5 % of the 1 kHz loop
    assert "ENCODER_AUTH            0x102   6    1ms   115" in out
    assert "  1000 kbit       38.5%       49.3%" in out  # all cyclic: still within half load
    assert "ENCODER_AUTH                48      44       0     4       4" in out
    assert "secured classic ENCODER_FEEDBACK: authenticated by ENCODER_AUTH" in out


def _args(**kw: object) -> argparse.Namespace:
    base: dict[str, object] = {"fd": False, "secured_classic": False, "fd_key_file": None,
                               "profile": "dbc"}
    base.update(kw)
    return argparse.Namespace(**base)


def test_profile_flags_select_the_dbc_and_need_the_key(tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    from uwarm_common.cli_support import node_frame_key, profile_dbc

    monkeypatch.delenv("UWARM_FD_KEY_FILE", raising=False)
    key = tmp_path / "frame.key"
    key.write_bytes(KEY)
    key.chmod(0o600)
    assert profile_dbc(_args(secured_classic=True, fd_key_file=str(key)), "").endswith(
        "uwarm_classic_secoc.dbc")
    assert node_frame_key(_args(secured_classic=True, fd_key_file=str(key))) == KEY
    with pytest.raises(ConfigError, match="--secured-classic: the secured classic profile "
                                          "needs a key"):
        profile_dbc(_args(secured_classic=True), "")
    with pytest.raises(ConfigError, match="two profiles"):
        profile_dbc(_args(secured_classic=True, fd=True, fd_key_file=str(key)), "")
    with pytest.raises(DbcError, match="this DBC is the secured classic profile"):
        profile_dbc(_args(), CLASSIC_SECOC_DBC)
