"""The compiled codec against cantools' own strict codec, golden frames, every rejection."""

from __future__ import annotations

import math

import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uwarm_common.codec import DBC_PATH, DbcError, Receiver, Status, Transmitter, load_codec
from uwarm_common.e2e import crc8, e2e_crc

CODEC = load_codec()
DB = cantools.database.load_file(str(DBC_PATH), strict=True)
NAMES = sorted(CODEC.messages)


def test_crc8_j1850_check_value() -> None:
    assert crc8(b"123456789") == 0x4B  # the catalogue check value of CRC-8/SAE-J1850


def _in_range(sig) -> st.SearchStrategy[float]:
    return st.floats(sig.minimum, sig.maximum, allow_nan=False)


@st.composite
def message_values(draw, name: str):
    codec = CODEC[name]
    return [draw(_in_range(s)) for s in codec.signals]


@pytest.mark.parametrize("name", NAMES)
@settings(max_examples=200, deadline=None)
@given(data=st.data())
def test_round_trip_within_half_lsb_and_cantools_agrees(name, data) -> None:
    codec = CODEC[name]
    values = data.draw(message_values(name))
    values[codec.counter_index] = float(data.draw(st.integers(0, codec.counter_modulus - 1)))
    frame = bytearray(codec.length)
    codec.encode(values, frame)
    out = [0.0] * len(values)
    assert codec.decode(frame, out) == Status.OK
    for sig, v, back in zip(codec.signals, values, out, strict=True):
        assert abs(back - v) <= sig.scale / 2 + 1e-9, sig.name
    # cantools strict decodes our frame to the same numbers, and its CRC field is ours
    theirs = DB.get_message_by_frame_id(codec.frame_id).decode(bytes(frame), scaling=True,
                                                               decode_choices=False)
    for sig, back in zip(codec.signals, out, strict=True):
        assert theirs[sig.name] == pytest.approx(back, abs=1e-9)
    crc_name = next(k for k in theirs if k.endswith("_CRC"))
    assert theirs[crc_name] == e2e_crc(codec.data_id, bytes(frame[1:]))
    # and cantools strict encodes the decoded values to our exact bytes
    again = DB.get_message_by_frame_id(codec.frame_id).encode(theirs, strict=True)
    assert again == bytes(frame)


@pytest.mark.parametrize("name", NAMES)
@given(raw=st.binary(min_size=8, max_size=8))
@settings(max_examples=200, deadline=None)
def test_decode_agrees_with_cantools_on_any_valid_crc_frame(name, raw) -> None:
    codec = CODEC[name]
    body = raw[1 : codec.length]
    frame = bytes([e2e_crc(codec.data_id, body)]) + body
    out = [0.0] * len(codec.signals)
    status = codec.decode(frame, out)
    theirs = DB.get_message_by_frame_id(codec.frame_id).decode(frame, scaling=True,
                                                               decode_choices=False)
    # a raw value outside its DBC range (by cantools' reading) is refused, never passed on
    inside = all(s.minimum - 1e-9 <= theirs[s.name] <= s.maximum + 1e-9 for s in codec.signals)
    assert status == (Status.OK if inside else Status.OUT_OF_RANGE)
    if inside:
        for sig, value in zip(codec.signals, out, strict=True):
            assert theirs[sig.name] == pytest.approx(value, abs=1e-9)


def test_encode_clamps_to_dbc_range_and_zeroes_nan() -> None:
    codec = CODEC["TORQUE_COMMAND"]
    i1, i2 = codec.index("TorqueCmd_Joint1"), codec.index("TorqueCmd_Joint2")
    values = [0.0] * len(codec.signals)
    values[i1], values[i2] = 1e9, math.nan
    frame = bytearray(8)
    codec.encode(values, frame)
    out = [0.0] * len(values)
    codec.decode(frame, out)
    assert out[i1] == pytest.approx(60.0) and out[i2] == 0.0
    values[i1] = -math.inf
    codec.encode(values, frame)
    codec.decode(frame, out)
    assert out[i1] == pytest.approx(-60.0)


GOLDEN = {
    # name: (values in signal order, expected bytes); bytes checked by hand, CRC by a bitwise CRC-8
    "TORQUE_COMMAND": ([3, 7, 12.5, -4.25, 1], "9c736a18b3f70100"),
    "ENCODER_FEEDBACK": ([9, 1, 0, 1, 0, 262144, -131072], "a0590000040000fe"),
}


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_golden_frames(name) -> None:
    values, expected = GOLDEN[name]
    frame = bytearray(CODEC[name].length)
    CODEC[name].encode([float(v) for v in values], frame)
    assert frame.hex() == expected
    assert DB.get_message_by_name(name).decode(bytes(frame))  # cantools reads it too


def _frames(name: str, n: int) -> list[bytes]:
    tx = Transmitter(CODEC[name])
    return [bytes(tx.pack()) for _ in range(n)]


def test_receiver_counts_every_rejection_kind() -> None:
    rx = Receiver(CODEC["ENCODER_FEEDBACK"], max_delta=3)
    f = _frames("ENCODER_FEEDBACK", 12)
    assert rx.accept(f[0]) == Status.OK
    assert rx.accept(f[0]) == Status.STALE
    assert rx.accept(f[1][:7]) == Status.BAD_DLC
    corrupt = bytearray(f[1])
    corrupt[5] ^= 0x10
    assert rx.accept(bytes(corrupt)) == Status.BAD_CRC
    assert rx.accept(f[1]) == Status.OK
    assert rx.accept(f[3]) == Status.OK and rx.lost == 1  # one frame missing: accepted
    assert rx.accept(f[10]) == Status.COUNTER_JUMP  # 7 missing: rejected, then resync
    assert rx.accept(f[11]) == Status.OK
    # a frame of another message (other data ID) fails the CRC even with a valid layout
    assert rx.accept(_frames("TORQUE_COMMAND", 1)[0]) == Status.BAD_CRC
    counts = {Status(i).name: n for i, n in enumerate(rx.rejected) if n}
    assert counts == {"STALE": 1, "BAD_DLC": 1, "BAD_CRC": 2, "COUNTER_JUMP": 1}
    assert rx.accepted == 4


def test_rejected_frame_leaves_last_good_values() -> None:
    codec = CODEC["ENCODER_FEEDBACK"]
    tx = Transmitter(codec)
    tx.values[codec.index("Encoder_Joint1")] = 1234
    rx = Receiver(codec)
    rx.accept(bytes(tx.pack()))
    bad = bytearray(tx.pack())
    bad[3] ^= 1
    assert rx.accept(bytes(bad)) == Status.BAD_CRC
    assert rx.values[codec.index("Encoder_Joint1")] == 1234


def test_dbc_errors_name_the_file(tmp_path) -> None:
    with pytest.raises(DbcError, match="not found"):
        load_codec(tmp_path / "missing.dbc")
    broken = tmp_path / "broken.dbc"
    broken.write_text(DBC_PATH.read_text().replace(' SG_ Encoder_CRC : 0|8@1+ (1,0) [0|255] ""'
                                                   ' CONTROLLER\n', ""))
    with pytest.raises(DbcError, match=r"broken\.dbc.*ENCODER_FEEDBACK"):
        load_codec(broken)


def test_encoder_resolution_is_in_the_dbc() -> None:
    cpr = CODEC.encoder_counts_per_rev("ENCODER_FEEDBACK", "Encoder_Joint1")
    assert cpr >= 2**18
    sig = CODEC["ENCODER_FEEDBACK"].signal("Encoder_Joint1")
    assert sig.maximum >= cpr and sig.minimum <= -cpr  # at least +-1 turn
    assert CODEC["TORQUE_COMMAND"].signal("TorqueCmd_Joint1").scale <= 0.01
    assert CODEC["TORQUE_COMMAND"].signal("TorqueCmd_Joint1").maximum >= 50


def test_event_stream_accepts_a_second_sender_after_the_resync_window() -> None:
    rx = Receiver(CODEC["OPERATOR_COMMAND"], None, resync_after_ns=100)
    tool_a, tool_b = _frames("OPERATOR_COMMAND", 1)[0], _frames("OPERATOR_COMMAND", 1)[0]
    assert rx.accept(tool_a, now_ns=1000) == Status.OK
    assert rx.accept(tool_b, now_ns=1050) == Status.STALE  # a repeat inside the window
    assert rx.accept(tool_b, now_ns=1200) == Status.OK  # another tool, later: accepted
