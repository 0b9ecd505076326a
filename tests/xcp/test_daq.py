"""DAQ: the dynamic configuration sequence, the DTOs it sends, and the bus budget that
`uwarm-hil busload` prints being the one the slave enforces."""

from __future__ import annotations

import os
import re
import struct
import subprocess
import sys

import pytest

from controller.config import ControllerConfig
from controller.xcp.link import BUS_BITRATE, BUS_BUDGET, cyclic_bits_per_s
from controller.xcp.memory import MEASUREMENT_LAYOUT, measurement_address
from controller.xcp.slave import XcpSlave
from tests.xcp import master as x
from uwarm_common.codec import load_codec


def slave() -> tuple[XcpSlave, x.Master]:
    s = XcpSlave(ControllerConfig(), key=None, a2l=b"", a2l_name="uwarm",
                 active=lambda: False, refresh=lambda: None, seed=os.urandom,
                 bus_bits_per_s=cyclic_bits_per_s(load_codec()),
                 budget_bits_per_s=BUS_BUDGET * BUS_BITRATE)
    m = x.Master(lambda p: s.handle(p, 1234))
    m.connect()
    return s, m


def configure(m: x.Master, lists: list[list[str]], event: int = 0, mode: int = 0) -> None:
    m.ask(bytes((x.FREE_DAQ,)))
    m.ask(bytes((x.ALLOC_DAQ, 0)) + struct.pack("<H", len(lists)))
    for n, names in enumerate(lists):
        m.ask(bytes((x.ALLOC_ODT, 0)) + struct.pack("<H", n) + bytes((len(names),)))
    for n, names in enumerate(lists):
        for odt in range(len(names)):
            m.ask(bytes((x.ALLOC_ODT_ENTRY, 0)) + struct.pack("<H", n) + bytes((odt, 1)))
    for n, names in enumerate(lists):
        for odt, name in enumerate(names):
            m.ask(bytes((x.SET_DAQ_PTR, 0)) + struct.pack("<H", n) + bytes((odt, 0)))
            m.ask(x.write_daq(4, measurement_address(name)))
        m.ask(bytes((x.SET_DAQ_LIST_MODE, mode)) + struct.pack("<HHBB", n, event, 1, 0))


def start(s: XcpSlave, n: int) -> bytes:
    (r,) = s.handle(bytes((x.START_STOP_DAQ_LIST, 1)) + struct.pack("<H", n), 0)
    return r


def test_the_busload_budget_is_the_one_the_slave_enforces() -> None:
    text = subprocess.run([sys.executable, "-m", "uwarm_hil.cli", "busload"],
                          capture_output=True, text=True, check=True).stdout
    per_ms = int(re.search(r"at most (\d+) DTOs per 1 ms event", text).group(1))
    s, m = slave()
    names = ["q1", "q2", "e1", "e2", "s1", "s2", "tau1", "tau2"]
    configure(m, [names[:per_ms], names[:per_ms + 1]])
    assert start(s, 0)[0] == x.RES
    s.handle(bytes((x.START_STOP_SYNCH, 0)), 0)
    r = start(s, 1)
    assert r[:2] == bytes((x.ERR, x.ERR_DAQ_CONFIG))
    assert "budget" in s.last_refusal


def test_dtos_carry_the_pid_and_the_measurement_bytes_in_order() -> None:
    s, m = slave()
    configure(m, [["q1", "q2"]], event=1)
    first = start(s, 0)[1]
    MEASUREMENT_LAYOUT.pack_into(s.measurements, 0, 7, 2, 0.25, -0.5, *([0.0] * 13))
    sent: list[bytes] = []
    s.daq.event(0, 0, lambda b: sent.append(bytes(b)))  # another event: nothing
    assert sent == []
    s.daq.event(1, 0, lambda b: sent.append(bytes(b)))
    assert sent == [bytes((first,)) + struct.pack("<f", 0.25),
                    bytes((first + 1,)) + struct.pack("<f", -0.5)]


def test_a_timestamped_first_odt_that_does_not_fit_a_frame_is_refused() -> None:
    s, m = slave()
    configure(m, [["q1", "q2"]], mode=0x10)  # PID + 4-byte timestamp + 4 bytes: 9 > 8
    assert start(s, 0)[:2] == bytes((x.ERR, x.ERR_DAQ_CONFIG))


def test_the_configuration_must_come_in_the_standards_order() -> None:
    s, m = slave()
    m.ask(bytes((x.FREE_DAQ,)))
    with pytest.raises(x.Refused) as e:
        m.ask(bytes((x.ALLOC_ODT, 0, 0, 0, 1)))  # no list allocated
    assert e.value.code == x.ERR_OUT_OF_RANGE
    m.ask(bytes((x.ALLOC_DAQ, 0, 1, 0)))
    with pytest.raises(x.Refused) as e:
        m.ask(bytes((x.ALLOC_ODT_ENTRY, 0, 0, 0, 0, 1)))  # before ALLOC_ODT
    assert e.value.code == x.ERR_SEQUENCE
    m.ask(bytes((x.ALLOC_ODT, 0, 0, 0, 1)))
    m.ask(bytes((x.ALLOC_ODT_ENTRY, 0, 0, 0, 0, 1)))
    with pytest.raises(x.Refused) as e:
        m.ask(bytes((x.ALLOC_DAQ, 0, 1, 0)))  # after ALLOC_ODT
    assert e.value.code == x.ERR_SEQUENCE
    with pytest.raises(x.Refused) as e:
        m.ask(x.write_daq(4, measurement_address("q1")))  # no SET_DAQ_PTR yet
    assert e.value.code == x.ERR_SEQUENCE
    m.ask(bytes((x.SET_DAQ_PTR, 0, 0, 0, 0, 0)))
    with pytest.raises(x.Refused) as e:
        m.ask(x.write_daq(4, 0x7000_0000))  # not readable memory
    assert e.value.code == x.ERR_OUT_OF_RANGE


def test_get_daq_clock_is_the_callers_microseconds() -> None:
    _, m = slave()
    r = m.ask(bytes((x.GET_DAQ_CLOCK,)))
    assert struct.unpack_from("<I", r, 4)[0] == 1234


def test_the_slaves_frame_bits_are_busloads() -> None:
    from controller.xcp.daq import frame_bits_worst_case
    from uwarm_hil.bus import busload

    assert all(frame_bits_worst_case(n) == busload.frame_bits_worst_case(n)
               for n in range(9))
