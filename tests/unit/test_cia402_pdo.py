"""The CiA 402 PDO mapping, its generated DBC, the project's EDS and the plain codec."""

from __future__ import annotations

import canopen
import cantools
import pytest
from hypothesis import given
from hypothesis import strategies as st

from uwarm_common.cia402_pdo import (
    EDS_PATH,
    NODE_IDS,
    PDO_DBC_PATH,
    PDOS,
    TPDO1,
    mapping_value,
    message_name,
    pdo_dbc_text,
)
from uwarm_common.codec import DBC_PATH, DbcError
from uwarm_common.plain_codec import load_plain_codec

SIGNED = {2: 8, 3: 16, 4: 32}  # CANopen data types INTEGER8/16/32 -> bits
UNSIGNED = {5: 8, 6: 16, 7: 32}


def test_committed_dbc_is_the_generated_one() -> None:
    assert PDO_DBC_PATH.read_text() == pdo_dbc_text(), \
        "run tools/gen_cia402_pdo_dbc.py and commit dbc/uwarm_cia402_pdo.dbc"


@pytest.mark.parametrize("node_id", NODE_IDS)
def test_the_eds_defaults_are_the_mapping(node_id) -> None:
    od = canopen.import_od(str(EDS_PATH), node_id)
    assert od[0x1000].default == 0x00020192  # CiA 402 servo drive
    for pdo in PDOS:
        assert od[pdo.comm_index][1].default == pdo.cob_base + node_id
        assert od[pdo.comm_index][2].default == pdo.transmission
        assert od[pdo.map_index][0].default == len(pdo.entries)
        for i, e in enumerate(pdo.entries, start=1):
            assert od[pdo.map_index][i].default == mapping_value(e)
            obj = od[e.index]
            types = SIGNED if e.signed else UNSIGNED
            assert types.get(obj.data_type) == e.bits, f"0x{e.index:04X} type"
            assert obj.pdo_mappable


def test_dbc_layout_is_the_mapping() -> None:
    db = cantools.database.load_file(str(PDO_DBC_PATH), strict=True)
    for joint, node in enumerate(NODE_IDS, start=1):
        for pdo in PDOS:
            msg = db.get_message_by_name(message_name(pdo, joint))
            assert msg.frame_id == pdo.cob_base + node and msg.length == pdo.length
            start = 0
            for e in pdo.entries:
                sig = msg.get_signal_by_name(f"J{joint}_{e.signal}")
                assert (sig.start, sig.length, sig.is_signed) == (start, e.bits, e.signed)
                start += e.bits
    assert db.get_message_by_name("SYNC").frame_id == 0x80


def test_plain_codec_refuses_e2e_messages() -> None:
    with pytest.raises(DbcError, match="E2E CRC"):
        load_plain_codec(DBC_PATH)


CODEC = load_plain_codec(PDO_DBC_PATH)
DB = cantools.database.load_file(str(PDO_DBC_PATH), strict=True)


@given(st.integers(0, 0xFFFF), st.integers(-(1 << 31), (1 << 31) - 1),
       st.integers(-32768, 32767))
def test_plain_codec_against_cantools(word, position, torque) -> None:
    c = CODEC["TPDO1_J2"]
    frame = bytearray(8)
    c.encode([word, position, torque], frame)
    ref = DB.get_message_by_name("TPDO1_J2").encode(
        {"J2_Statusword": word, "J2_PositionActual": position, "J2_TorqueActual": torque})
    assert bytes(frame) == ref
    out = [0.0] * 3
    assert c.decode(ref, out) == 0
    assert out == [word, position, torque]


def test_plain_codec_clamps_and_checks_length() -> None:
    c = CODEC["RPDO1_J1"]
    frame = bytearray(4)
    c.encode([0x0F, 1e9], frame)
    assert DB.decode_message(0x201, bytes(frame))["J1_TargetTorque"] == 32767
    assert c.decode(b"\x0f\x00\x00", [0.0, 0.0]) != 0  # 3 bytes for a 4-byte PDO


def test_plain_codec_equals_the_canopen_librarys_pdo_decoding() -> None:
    """The library's own TPDO path (an independent implementation) reads the same values."""
    net = canopen.Network()
    node = net.add_node(1, str(EDS_PATH))
    node.tpdo.read(from_od=True)
    node.tpdo[TPDO1.number].subscribe()
    frame = bytes.fromhex("3702" "E8FFFFFF" "38FF")
    net.notify(0x181, frame, 0.0)
    m = node.tpdo[TPDO1.number]
    library = [m["Statusword"].raw, m["Position actual value"].raw,
               m["Torque actual value"].raw]
    ours = [0.0] * 3
    assert CODEC["TPDO1_J1"].decode(frame, ours) == 0
    assert ours == library == [0x0237, -24, -200]
