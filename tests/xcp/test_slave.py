"""The XCP slave's command set against a master written from the standard's layouts."""

from __future__ import annotations

import math
import struct
import zlib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.xcp.memory import CAL_BASE, MEAS_BASE, layout
from controller.xcp.slave import SEED_BYTES, unlock_key
from tests.xcp import master as x
from tests.xcp.slave_fixture import KEY, Rig

TABLE = {c.name: c for c in layout(Rig().slave.pages.cfg)}
N1 = TABLE["N1"]
LAMBDA = TABLE["lambda"]
START = Rig().slave.pages.cfg.law
N1_START = START.n1  # the configured start-up value


def refused(rig: Rig, packet: bytes) -> int:
    (r,) = rig.slave.handle(packet, 0)
    assert r[0] == x.ERR, r.hex()
    return r[1]


def test_connect_reports_can_sizes_and_resources() -> None:
    info = Rig().master.connect()
    assert info["max_cto"] == 8 and info["max_dto"] == 8
    assert info["resource"] & x.RESOURCE_CAL_PAG and info["resource"] & x.RESOURCE_DAQ
    assert info["comm_mode_basic"] & 0x01 == 0  # Intel byte order
    assert info["comm_mode_basic"] & 0x06 == 0  # byte granularity
    assert info["protocol"] == 1 and info["transport"] == 1


def test_a_disconnected_slave_answers_connect_only() -> None:
    rig = Rig()
    assert rig.slave.handle(bytes((x.GET_STATUS,)), 0) == []
    rig.master.connect()
    rig.master.ask(bytes((x.DISCONNECT,)))
    assert rig.slave.handle(x.set_mta(CAL_BASE), 0) == []


def test_unknown_commands_and_short_packets_get_the_standard_errors() -> None:
    rig = Rig()
    rig.master.connect()
    assert refused(rig, bytes((0xC5,))) == x.ERR_CMD_UNKNOWN
    assert refused(rig, bytes((0xC0, 0x01))) == x.ERR_CMD_UNKNOWN  # level-1 commands
    assert refused(rig, bytes((x.SET_MTA, 0))) == x.ERR_CMD_SYNTAX
    assert refused(rig, bytes((x.SYNCH,))) == x.ERR_CMD_SYNCH  # SYNCH's answer is this error


def test_get_id_names_the_a2l_and_uploads_it() -> None:
    rig = Rig()
    rig.master.connect()
    assert rig.master.get_id(1) == b"uwarm"
    assert rig.master.get_id(4) == b"A2L TEXT " * 40


def test_calibration_is_locked_until_the_key_from_the_operator_key() -> None:
    rig = Rig()
    m = rig.master
    m.connect()
    assert m.protection() & x.RESOURCE_CAL_PAG
    with pytest.raises(x.Refused) as e:
        m.download(N1.address, struct.pack("<f", 10.0))
    assert e.value.code == x.ERR_ACCESS_LOCKED
    assert refused(rig, bytes((x.UNLOCK, 6)) + bytes(6)) == x.ERR_SEQUENCE  # no seed asked
    assert m.unlock(x.RESOURCE_CAL_PAG, rig.key_of) & x.RESOURCE_CAL_PAG == 0
    assert m.protection() & x.RESOURCE_CAL_PAG == 0


def test_the_key_is_the_cmac_of_the_seed_under_the_operator_key() -> None:
    """Computed here from RFC 4493 through ``cryptography``, not the slave's helper."""
    from cryptography.hazmat.primitives import cmac
    from cryptography.hazmat.primitives.ciphers import algorithms

    seed = bytes(range(SEED_BYTES))
    c = cmac.CMAC(algorithms.AES(KEY))
    c.update(b"uwarm-xcp-unlock" + bytes((1,)) + seed)
    assert unlock_key(KEY, 1, seed) == c.finalize()[:6]


def test_a_wrong_key_disconnects() -> None:
    rig = Rig()
    m = rig.master
    m.connect()
    with pytest.raises(x.Refused) as e:
        m.unlock(x.RESOURCE_CAL_PAG, lambda r, s: bytes(6))
    assert e.value.code == x.ERR_ACCESS_LOCKED
    assert rig.slave.handle(bytes((x.GET_STATUS,)), 0) == []  # disconnected
    m.connect()
    assert m.protection() & x.RESOURCE_CAL_PAG  # locked again


def test_without_an_operator_key_calibration_cannot_be_unlocked() -> None:
    rig = Rig(key=None)
    rig.master.connect()
    assert refused(rig, bytes((x.GET_SEED, 0, 1))) == x.ERR_ACCESS_DENIED
    assert "key" in rig.slave.last_refusal
    # measurement needs no unlock
    assert len(rig.master.short_upload(MEAS_BASE, 4)) == 4


def test_upload_reads_the_startup_values_in_every_mode() -> None:
    rig = Rig()
    m = rig.master
    m.connect()
    assert struct.unpack("<2f", m.upload(N1.address, 8)) == N1_START
    assert struct.unpack("<f", m.short_upload(N1.address + 4, 4))[0] == N1_START[1]
    whole = m.upload(CAL_BASE, rig.slave.pages.size)  # slave block mode: several packets
    assert whole == bytes(rig.slave.pages.reference)
    assert refused(rig, x.short_upload(8, CAL_BASE)) == x.ERR_OUT_OF_RANGE
    assert refused(rig, x.short_upload(4, 0x5000_0000)) == x.ERR_OUT_OF_RANGE


def test_upload_advances_the_mta() -> None:
    rig = Rig()
    m = rig.master
    m.connect()
    m.ask(x.set_mta(N1.address))
    first = m.ask(bytes((x.UPLOAD, 4)))[1:5]
    second = m.ask(bytes((x.UPLOAD, 4)))[1:5]
    assert struct.unpack("<f", first)[0] == N1_START[0]
    assert struct.unpack("<f", second)[0] == N1_START[1]


def test_download_of_both_joints_is_one_staged_change() -> None:
    rig = Rig()
    m = rig.unlocked()
    m.download(N1.address, struct.pack("<2f", 12.0, 3.0))
    staged = rig.slave.take_staged()
    assert staged is not None
    assert staged.config.law.n1 == (12.0, 3.0)
    assert [c.name for _, c in staged.changes] == ["N1[0]", "N1[1]"]
    assert struct.unpack("<2f", m.upload(N1.address, 8)) == (12.0, 3.0)


def test_an_unchanged_element_keeps_its_float64_startup_value() -> None:
    rig = Rig()
    m = rig.unlocked()
    alpha = TABLE["alpha"]
    m.download(N1.address, struct.pack("<f", 12.0))
    staged = rig.slave.take_staged()
    assert staged is not None
    assert staged.config.law.alpha == START.alpha  # the float64, not its float32
    assert staged.config.law.n1 == (12.0, N1_START[1])
    m.download(alpha.address, m.upload(alpha.address, 4))  # same bytes: no change
    assert rig.slave.take_staged() is None


def test_a_write_outside_the_limits_is_refused_and_changes_nothing() -> None:
    rig = Rig()
    m = rig.unlocked()
    before = bytes(rig.slave.pages.working)
    for value in (50.5, -1.0, math.nan, math.inf):
        with pytest.raises(x.Refused) as e:
            m.download(N1.address, struct.pack("<f", value))
        assert e.value.code == x.ERR_OUT_OF_RANGE
    assert "N1[0]" in rig.slave.last_refusal and "0..50" in rig.slave.last_refusal
    assert bytes(rig.slave.pages.working) == before
    assert rig.slave.take_staged() is None


def test_a_block_with_one_bad_joint_writes_neither() -> None:
    rig = Rig()
    m = rig.unlocked()
    with pytest.raises(x.Refused):
        m.download(N1.address, struct.pack("<2f", 12.0, 99.0))
    assert struct.unpack("<2f", m.upload(N1.address, 8)) == N1_START


def test_download_next_out_of_sequence() -> None:
    rig = Rig()
    m = rig.unlocked()
    m.ask(x.set_mta(N1.address))
    assert rig.slave.handle(x.download(8, struct.pack("<f", 1.0) + b"\0\0"), 0) == []
    (r,) = rig.slave.handle(x.download_next(3, b"\0\0\0"), 0)  # 2 were left
    assert r[:3] == bytes((x.ERR, x.ERR_SEQUENCE, 2))
    assert rig.slave.handle(x.download(8, bytes(6)), 0) == []
    assert refused(rig, x.download(2, b"\0\0")) == x.ERR_SEQUENCE  # DOWNLOAD mid-block
    assert struct.unpack("<2f", m.upload(N1.address, 8)) == N1_START
    assert refused(rig, x.download_next(2, b"\0\0")) == x.ERR_SEQUENCE  # no block open


def test_read_only_memory_is_write_protected() -> None:
    rig = Rig()
    m = rig.unlocked()
    for address in (MEAS_BASE, MEAS_BASE + 8):
        with pytest.raises(x.Refused) as e:
            m.download(address, bytes(4))
        assert e.value.code == x.ERR_WRITE_PROTECTED
    with pytest.raises(x.Refused) as e:
        m.download(0x4000_0000, bytes(4))
    assert e.value.code == x.ERR_OUT_OF_RANGE
    assert refused(rig, bytes((x.SHORT_DOWNLOAD, 4, 0, 0)) + struct.pack("<I", CAL_BASE)) \
        == x.ERR_OUT_OF_RANGE  # no room for data in an 8-byte CTO


def test_in_active_only_live_safe_parameters_change() -> None:
    rig = Rig()
    m = rig.unlocked()
    rig.active = True
    with pytest.raises(x.Refused) as e:
        m.download(LAMBDA.address, struct.pack("<f", 8.0))
    assert e.value.code == x.ERR_WRITE_PROTECTED
    assert "lambda" in rig.slave.last_refusal and "ACTIVE" in rig.slave.last_refusal
    m.download(N1.address, struct.pack("<f", 12.0))  # live-safe
    rig.active = False
    m.download(LAMBDA.address, struct.pack("<f", 8.0))
    staged = rig.slave.take_staged()
    assert staged is not None and staged.config.law.lam == (8.0, START.lam[1])
    assert staged.config.law.n1 == (12.0, N1_START[1])


def test_pages_reference_is_read_only_and_copy_restores_the_startup_values() -> None:
    rig = Rig()
    m = rig.unlocked()
    m.download(N1.address, struct.pack("<2f", 12.0, 3.0))
    rig.slave.take_staged()
    assert m.ask(bytes((x.GET_CAL_PAGE, 0x01, 0)))[3] == 0  # ECU on the working page
    m.ask(bytes((x.SET_CAL_PAGE, 0x02, 0, 1)))  # XCP access: reference page
    assert struct.unpack("<2f", m.upload(N1.address, 8)) == N1_START
    with pytest.raises(x.Refused) as e:
        m.download(N1.address, struct.pack("<f", 1.0))
    assert e.value.code == x.ERR_WRITE_PROTECTED
    assert refused(rig, bytes((x.COPY_CAL_PAGE, 0, 0, 0, 1))) == x.ERR_WRITE_PROTECTED
    m.ask(bytes((x.COPY_CAL_PAGE, 0, 1, 0, 0)))  # reference -> working
    staged = rig.slave.take_staged()
    assert staged is not None and staged.config.law.n1 == N1_START
    m.ask(bytes((x.SET_CAL_PAGE, 0x02, 0, 0)))
    assert struct.unpack("<2f", m.upload(N1.address, 8)) == N1_START
    assert refused(rig, bytes((x.SET_CAL_PAGE, 0x03, 0, 2))) == x.ERR_PAGE_NOT_VALID
    assert refused(rig, bytes((x.SET_CAL_PAGE, 0x03, 1, 0))) == x.ERR_SEGMENT_NOT_VALID
    assert refused(rig, bytes((x.GET_CAL_PAGE, 0x03, 0))) == x.ERR_MODE_NOT_VALID


def test_switching_the_ecu_to_the_reference_page_is_a_change() -> None:
    rig = Rig()
    m = rig.unlocked()
    m.download(N1.address, struct.pack("<f", 12.0))
    rig.slave.take_staged()
    m.ask(bytes((x.SET_CAL_PAGE, 0x01, 0, 1)))
    staged = rig.slave.take_staged()
    assert staged is not None and staged.config.law.n1 == N1_START
    m.download(N1.address, struct.pack("<f", 11.0))  # the working page, ECU not on it
    assert rig.slave.take_staged() is None


def test_build_checksum_is_crc32_of_the_block() -> None:
    rig = Rig()
    m = rig.master
    m.connect()
    m.ask(x.set_mta(CAL_BASE))
    size = rig.slave.pages.size
    r = m.ask(bytes((x.BUILD_CHECKSUM, 0, 0, 0)) + struct.pack("<I", size))
    assert r[1] == 0x09  # XCP_CRC_32
    assert struct.unpack_from("<I", r, 4)[0] == zlib.crc32(m.upload(CAL_BASE, size))


@settings(max_examples=300, deadline=None)
@given(st.binary(min_size=1, max_size=8))
def test_any_packet_gets_at_most_well_formed_answers(packet: bytes) -> None:
    """Nothing a master sends crashes the slave or breaks CAN's 8-byte frame."""
    rig = Rig()
    rig.master.connect()
    rig.master.unlock(1, rig.key_of)
    for r in rig.slave.handle(packet, 0):
        assert 2 <= len(r) <= 8 or r == bytes((x.RES,))
        assert r[0] in (x.RES, x.ERR)
    assert rig.slave.pages.out_of_limits(rig.slave.pages.working, 0,
                                         rig.slave.pages.size) == ""


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(sorted(TABLE)), st.floats(width=32, allow_nan=True),
       st.integers(0, 1))
def test_a_value_lands_if_and_only_if_within_its_limits(name: str, value: float,
                                                       joint: int) -> None:
    c = TABLE[name]
    joint = min(joint, c.count - 1)
    rig = Rig()
    m = rig.unlocked()
    address = c.address + 4 * joint
    ok = math.isfinite(value) and c.lower <= value <= c.upper
    if ok:
        try:
            m.download(address, struct.pack("<f", value))
        except x.Refused:  # in its limits, but not a valid configuration (none today)
            pytest.fail(rig.slave.last_refusal)
        got = struct.unpack("<f", m.short_upload(address, 4))[0]
        assert got == value or (got == 0.0 and value == 0.0)
    else:
        with pytest.raises(x.Refused):
            m.download(address, struct.pack("<f", value))
        assert m.short_upload(address, 4) == rig.slave.pages.reference[
            address - CAL_BASE:address - CAL_BASE + 4]
