"""The generated A2L: an A2L library (pya2ldb) parses it, and every address it gives reads,
through the slave, what the controller holds there."""

from __future__ import annotations

import struct
import subprocess
import sys

import numpy as np
import pytest

from controller.config import ControllerConfig
from controller.xcp.a2l import a2l_text
from controller.xcp.memory import read_path
from tests.xcp.pair import Pair

FORMATS = {"FLOAT32_IEEE": "<f", "ULONG": "<I", "UBYTE": "<B"}


@pytest.fixture(scope="module")
def parsed(tmp_path_factory):
    """(characteristics, measurements) as pya2ldb reads the file `uwarm-hil a2l` prints."""
    pya2l = pytest.importorskip("pya2l")
    from pya2l import model

    d = tmp_path_factory.mktemp("a2l")
    text = subprocess.run([sys.executable, "-m", "uwarm_hil.cli", "a2l"], capture_output=True,
                          text=True, check=True).stdout
    (d / "uwarm.a2l").write_text(text)
    import os
    here = os.getcwd()
    os.chdir(d)  # pya2ldb resolves the name against the working folder
    try:
        session = pya2l.import_a2l("uwarm.a2l", in_memory=True, progress_bar=False,
                                   loglevel="ERROR")
    finally:
        os.chdir(here)
    chars = {c.name: (c.address, c.type, c.lowerLimit, c.upperLimit)
             for c in session.query(model.Characteristic).all()}
    meas = {m.name: (m.ecu_address.address, m.datatype)
            for m in session.query(model.Measurement).all()}
    return text, chars, meas


def test_the_a2l_parses_with_every_parameter_and_signal(parsed) -> None:
    text, chars, meas = parsed
    assert {"lambda", "N1", "N2", "K_smc", "alpha", "phi", "fuzzy_s_scale",
            "fuzzy_sdot_scale", "observer_bandwidth"} <= set(chars)
    assert {"q1", "q2", "q1_ref", "e1", "s1", "kfuzz1", "tau1", "tau2", "state",
            "lateness_us"} <= set(meas)
    assert text == a2l_text(ControllerConfig())  # the CLI prints what the slave serves


def test_every_characteristic_address_reads_its_startup_value(parsed, tmp_path) -> None:
    _, chars, _ = parsed
    pair = Pair(tmp_path / "run", enable=False)
    pair.master.connect()
    cfg = pair.ctrl.cfg
    paths = {c.name: c.path for c in pair.link.slave.pages.table}
    for name, (address, kind, lower, upper) in chars.items():
        values = read_path(cfg, paths[name])
        data = pair.master.upload(address, 4 * len(values))
        got = struct.unpack(f"<{len(values)}f", data)
        assert got == tuple(float(np.float32(v)) for v in values), name
        assert kind == ("VAL_BLK" if len(values) > 1 else "VALUE")
        assert lower <= min(values) and max(values) <= upper
    pair.close()


def test_every_measurement_address_reads_what_the_controller_recorded(parsed,
                                                                      tmp_path) -> None:
    """One UPLOAD of the block (one snapshot), each signal decoded at the A2L's address and
    type, against the trace row of the cycle it names."""
    _, _, meas = parsed
    pair = Pair(tmp_path / "run")
    pair.run_to(200)
    pair.master.connect()
    base = min(a for a, _ in meas.values())
    size = max(a for a, _ in meas.values()) + 4 - base
    block = pair.master.upload(base, size)
    pair.run_to(210)
    pair.close()

    def value(name: str) -> float:
        address, kind = meas[name]
        return struct.unpack_from(FORMATS[kind], block, address - base)[0]

    trace = np.genfromtxt(tmp_path / "run" / "controller_trace.csv", delimiter=",",
                          names=True)
    row = trace[trace["cycle"] == value("cycle")]
    assert len(row) == 1
    row = row[0]
    same = {"q1": "q1", "q2": "q2", "qd1": "qd1", "qd2": "qd2", "q1_ref": "q1d",
            "q2_ref": "q2d", "tau1": "tau1", "tau2": "tau2", "s1": "s1", "s2": "s2",
            "kfuzz1": "kfuzz1", "kfuzz2": "kfuzz2", "state": "state"}
    for signal, column in same.items():
        assert value(signal) == np.float32(row[column]), signal
    assert value("e1") == np.float32(row["q1d"] - row["q1"])
    assert value("e2") == np.float32(row["q2d"] - row["q2"])
