"""The DBC is validated, not trusted: each layout rule refuses a bad DBC with one line, and
over generated layouts an accepted DBC never lets an encoded value change sign or range."""

from __future__ import annotations

import math

import cantools
import pytest
from hypothesis import assume, event, given, settings
from hypothesis import strategies as st

from uwarm_common.codec import DBC_PATH, Codec, DbcError, Status, load_codec
from uwarm_common.protocol import check_protocol

TEXT = DBC_PATH.read_text()
TORQUE_J1 = ' SG_ TorqueCmd_Joint1 : 16|16@1- (0.002,0) [-60|60] "N.m" PLANT'


def _edited(tmp_path, old: str, new: str, name: str = "edited.dbc"):
    assert old in TEXT, old
    path = tmp_path / name
    path.write_text(TEXT.replace(old, new))
    return path


def test_finding_1_scale_edit_that_reversed_torque_is_refused(tmp_path) -> None:
    # scale 0.002 -> 0.001 with [-60|60]: 60 N m needs raw 60000, a 16-bit signed field holds
    # 32767; before the check this loaded and +40 N m arrived as -25.536 N m
    path = _edited(tmp_path, TORQUE_J1, TORQUE_J1.replace("(0.002,0)", "(0.001,0)"))
    with pytest.raises(DbcError) as err:
        load_codec(path)
    line = str(err.value)
    assert "\n" not in line
    assert "TORQUE_COMMAND.TorqueCmd_Joint1" in line and "wrap" in line
    # cantools' strict encoder agrees that this layout cannot carry 40 N m
    db = cantools.database.load_file(str(path), strict=True)
    values = dict.fromkeys((s.name for s in db.get_message_by_name("TORQUE_COMMAND").signals),
                           0)
    values["TorqueCmd_Joint1"] = 40.0
    with pytest.raises(OverflowError):
        db.get_message_by_name("TORQUE_COMMAND").encode(values, strict=True)


def test_range_of_600_is_refused_too(tmp_path) -> None:
    path = _edited(tmp_path, TORQUE_J1, TORQUE_J1.replace("[-60|60]", "[-600|600]"))
    with pytest.raises(DbcError, match=r"TorqueCmd_Joint1: range \[-600\|600\].*wrap"):
        load_codec(path)


BAD_EDITS = [
    # (old, new, expected message fragment)
    (TORQUE_J1, TORQUE_J1.replace("16|16", "56|16"), r"TorqueCmd_Joint1: bits 56\.\.71 lie "
                                                    r"outside the 8-byte frame"),
    (TORQUE_J1, TORQUE_J1.replace("16|16", "12|16"), r"TorqueCmd_Joint1: overlaps "
                                                    r"TorqueCmd_EchoCounter"),
    (' SG_ Encoder_Counter : 8|4@1+ (1,0) [0|15]', ' SG_ Encoder_Counter : 8|4@1+ (1,0) [0|7]',
     r"ENCODER_FEEDBACK\.Encoder_Counter: an alive counter must be .*range \[0\|15\]"),
    (' SG_ Encoder_CRC : 0|8@1+ (1,0) [0|255]', ' SG_ Encoder_CRC : 0|8@1- (1,0) [-128|127]',
     r"ENCODER_FEEDBACK\.Encoder_CRC: the CRC must be one unsigned 8-bit signal at bit 0"),
    ('BA_ "E2EDataID" BO_ 257 4353;', 'BA_ "E2EDataID" BO_ 257 4352;',
     r"E2EDataID 4352 is also TORQUE_COMMAND's"),
    ('BO_ 256 TORQUE_COMMAND: 8 CONTROLLER', 'BO_ 256 TORQUE_COMMAND: 6 CONTROLLER',
     r"TORQUE_COMMAND\.TorqueCmd_Enable: bits 48\.\.48 lie outside the 6-byte frame"),
    (' SG_ CtrlStatus_State : 12|4@1+ (1,0) [0|4]', ' SG_ CtrlStatus_State : 12|2@1+ (1,0) [0|3]',
     r"CtrlStatus_State: value table entry 4 does not fit 2 bits"),
    (' SG_ CtrlSurface_Kfuzz1 : 44|10@1+ (0.001,0) [0|1]',
     ' SG_ CtrlSurface_Kfuzz1 : 44|10@1+ (0.001,0.5) [0|1]',
     r"CtrlSurface_Kfuzz1: range \[0\|1\] at scale 0\.001 offset 0\.5 needs raw -500, outside "
     r"the 10-bit unsigned field"),
]


@pytest.mark.parametrize(("old", "new", "fragment"), BAD_EDITS)
def test_each_layout_rule_refuses_with_one_line_naming_the_signal(tmp_path, old, new,
                                                                  fragment) -> None:
    path = _edited(tmp_path, old, new)
    with pytest.raises(DbcError) as err:
        load_codec(path)
    assert "\n" not in str(err.value) and "edited.dbc" in str(err.value)
    # cantools' strict loader catches fit and overlap itself; the codec checks them again for a
    # database loaded any other way (non-strict, built in code)
    with pytest.raises(DbcError, match=fragment):
        Codec(cantools.database.load_string(path.read_text(), strict=False))


def test_a_node_clamp_wider_than_the_dbc_range_is_refused() -> None:
    tq = load_codec()["TORQUE_COMMAND"]
    tq.require_inside("TorqueCmd_Joint1", -50.0, 50.0, "tau_max")
    with pytest.raises(DbcError, match=r"TORQUE_COMMAND\.TorqueCmd_Joint1: tau_max "
                                       r"\[-1000000000\.0\|1000000000\.0\] exceeds the DBC "
                                       r"range \[-60"):
        tq.require_inside("TorqueCmd_Joint1", -1e9, 1e9, "tau_max")


def test_echo_counter_must_be_as_wide_as_the_encoder_counter(tmp_path) -> None:
    path = _edited(tmp_path, ' SG_ TorqueCmd_EchoCounter : 12|4@1+ (1,0) [0|15]',
                   ' SG_ TorqueCmd_EchoCounter : 12|3@1+ (1,0) [0|7]')
    with pytest.raises(DbcError, match="EchoCounter must be as wide as"):
        check_protocol(load_codec(path))


def test_counter_modulus_is_read_from_the_dbc(tmp_path) -> None:
    # a 6-bit torque counter (bits 49..54 are free) wraps at 64, not 16
    text = TEXT.replace(' SG_ TorqueCmd_Counter : 8|4@1+ (1,0) [0|15] "" PLANT',
                        ' SG_ TorqueCmd_Counter : 49|6@1+ (1,0) [0|63] "" PLANT')
    path = tmp_path / "wide.dbc"
    path.write_text(text)
    codec = load_codec(path)["TORQUE_COMMAND"]
    assert codec.counter_modulus == 64
    from uwarm_common.codec import Receiver, Transmitter
    tx, rx = Transmitter(codec), Receiver(codec, max_delta=3)
    frames = [bytes(tx.pack()) for _ in range(70)]
    assert [rx.accept(f) for f in frames] == [Status.OK] * 70  # 63 -> 0 is a step of 1
    assert rx.lost == 0 and int(rx.values[codec.counter_index]) == 69 % 64


# ---- generated layouts ---------------------------------------------------------------------

HEADER = TEXT[: TEXT.index("BO_ ")]
SCALES = [m * 10.0**e for e in range(-4, 3) for m in (1, 2, 5)] + [0.0625, 0.25, 1 / 3]


@st.composite
def layouts(draw):
    length = draw(st.integers(2, 32))
    start = draw(st.integers(16, 64 - length))
    signed = draw(st.booleans())
    scale = draw(st.sampled_from(SCALES)) * draw(st.sampled_from([1, -1]))
    offset = draw(st.sampled_from([0.0, 0.0, 1.0, -3.5, 100.0]))
    # ends on the scale grid (most DBCs) or anywhere
    k1, k2 = draw(st.integers(-2**33, 2**33)), draw(st.integers(-2**33, 2**33))
    k1, k2 = (k1 >> draw(st.integers(0, 33))), (k2 >> draw(st.integers(0, 33)))
    lo, hi = offset + k1 * scale, offset + k2 * scale
    if draw(st.booleans()):
        lo += draw(st.floats(-abs(scale), abs(scale)))
    lo, hi = min(lo, hi), max(lo, hi)
    return length, start, signed, scale, offset, lo, hi


def _database(length, start, signed, scale, offset, lo, hi, sign_intended=None) -> str:
    """One torque message; a negative scale says it is intended (NegativeScaleIntended)
    unless ``sign_intended`` is False."""
    sign = "-" if signed else "+"
    intended = scale < 0 if sign_intended is None else sign_intended
    return HEADER + (
        "BO_ 256 TORQUE_COMMAND: 8 CONTROLLER\n"
        ' SG_ T_CRC : 0|8@1+ (1,0) [0|255] "" PLANT\n'
        ' SG_ T_Counter : 8|4@1+ (1,0) [0|15] "" PLANT\n'
        f' SG_ T_Value : {start}|{length}@1{sign} ({scale!r},{offset!r}) [{lo!r}|{hi!r}] "" PLANT\n'
        '\nBA_DEF_ BO_ "E2EDataID" INT 0 65535;\nBA_DEF_ SG_ "NegativeScaleIntended" INT 0 1;'
        '\nBA_DEF_DEF_ "E2EDataID" 0;\nBA_DEF_DEF_ "NegativeScaleIntended" 0;\n'
        'BA_ "E2EDataID" BO_ 256 4352;\n'
        + ('BA_ "NegativeScaleIntended" SG_ 256 T_Value 1;\n' if intended else ""))


@pytest.mark.parametrize("intended", [False, True])
def test_a_negative_scale_needs_the_dbc_to_say_it_is_intended(intended) -> None:
    db = cantools.database.load_string(_database(16, 16, True, -0.002, 0.0, -60.0, 60.0,
                                                 intended), strict=True)
    if intended:
        assert Codec(db)["TORQUE_COMMAND"].signal("T_Value").scale == -0.002
    else:
        with pytest.raises(DbcError, match=r"T_Value: negative scale -0.002 flips the sign on "
                                           r"the wire; .* NegativeScaleIntended = 1"):
            Codec(db)


@pytest.mark.parametrize("lo, hi, end", [(-60.001, 60.0, "-60.001"), (-59.9999, 60.0, "-59.9999"),
                                         (-60.0, 59.9991, "59.9991")])
def test_a_range_end_off_the_scale_grid_is_refused(lo, hi, end) -> None:
    db = cantools.database.load_string(_database(16, 16, True, 0.002, 0.0, lo, hi),
                                       strict=True)
    with pytest.raises(DbcError, match=rf"T_Value: range end {end} is not on the scale grid"):
        Codec(db)


@settings(max_examples=400, deadline=None)
@given(layout=layouts(), fractions=st.lists(st.floats(0, 1), min_size=1, max_size=6))
def test_any_accepted_layout_round_trips_with_sign_and_range_kept(layout, fractions) -> None:
    length, start, signed, scale, offset, lo, hi = layout
    try:
        db = cantools.database.load_string(_database(*layout), strict=True)
    except Exception:  # noqa: BLE001  cantools itself refuses it (e.g. scale/range syntax)
        assume(False)
        return
    message = db.get_message_by_name("TORQUE_COMMAND")
    try:
        codec = Codec(db)["TORQUE_COMMAND"]
    except DbcError as exc:
        event("refused")
        # refused: the layout really cannot carry one end of its range (cantools' strict
        # encoder overflows there, or the raw value wraps in the field)
        assert "T_Value" in str(exc) and "\n" not in str(exc)
        if "scale grid" in str(exc):  # an end between two raw values
            end = lo if f"end {lo} is not" in str(exc) else hi
            raw = round((end - offset) / scale)
            assert abs(raw * scale + offset - end) > abs(scale) * 1e-6
            return
        ends_fit = True
        for end in (lo, hi):
            try:
                frame = message.encode({"T_CRC": 0, "T_Counter": 0, "T_Value": end},
                                       strict=True)
            except (OverflowError, cantools.database.EncodeError):
                ends_fit = False
                continue
            back = message.decode(frame)["T_Value"]
            ends_fit = ends_fit and abs(back - end) <= abs(scale) / 2 + 1e-6 * max(1, abs(end))
        assert not ends_fit
        return
    event("accepted")
    i = codec.index("T_Value")
    frame = bytearray(8)
    out = [0.0] * len(codec.signals)
    for f in [0.0, 1.0, *fractions]:
        value = lo + f * (hi - lo)
        values = [0.0] * len(codec.signals)
        values[i] = value
        codec.encode(values, frame)
        assert codec.decode(frame, out) == Status.OK
        back = out[i]
        tol = abs(scale) / 2 + 1e-9 * max(1.0, abs(value))
        assert lo - tol <= back <= hi + tol
        assert abs(back - value) <= tol
        if abs(value) > abs(scale):  # away from zero: never the opposite sign
            assert math.copysign(1, back) == math.copysign(1, value)
        # cantools' strict encoder writes the same bits (the CRC byte aside)
        theirs = message.encode({"T_CRC": frame[0], "T_Counter": 0, "T_Value": back},
                                strict=True)
        assert theirs[1:] == bytes(frame[1:])


def test_the_clis_refuse_that_dbc_with_exit_2_and_one_line(tmp_path, capsys) -> None:
    from controller.cli import main as controller_main
    from plant_emulator.cli import main as plant_main
    from uwarm_hil.cli import main as hil_main

    path = _edited(tmp_path, TORQUE_J1, TORQUE_J1.replace("(0.002,0)", "(0.001,0)"))
    assert hil_main(["busload", "--dbc", str(path)]) == 2
    for node_main in (plant_main, controller_main):
        with pytest.raises(SystemExit) as stop:
            node_main(["--dbc", str(path), "-i", "virtual"])
        assert stop.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 3 and all("TORQUE_COMMAND.TorqueCmd_Joint1" in ln for ln in lines)
