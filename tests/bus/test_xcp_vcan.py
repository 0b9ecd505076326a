"""pyxcp, the master nobody here wrote, against the controller's XCP slave on SocketCAN vcan0
(CI: in the QEMU guest, ``tools/vcan-vm``); tests/bus/test_xcp_bus.py does the same on the
isolated bus.  Lockstep, nothing timed: CONNECT, GET_ID, unlock with the key, N1 read at the
address of the generated A2L, a new N1 downloaded, a write outside N1's limits refused, and
DAQ of the angles every cycle equal to the controller's own trace.  Short on purpose: the
guest emulates every instruction, and CI's vcan stage is time-bounded.
"""

from __future__ import annotations

import csv
import json
import logging
import os
import struct
import time
from pathlib import Path

import can
import numpy as np
import pytest

from tests.bus.scenario_support import wait_until
from tests.bus.scenario_xcp import (
    MASTER_ID,
    SLAVE_ID,
    DaqCollector,
    a2l_address,
    angle_samples,
    connect,
    key_function,
    refused_code,
)
from tests.bus.vcan_support import BIN, WAIT_S, Processes
from uwarm_common.bus import open_bus

pytestmark = pytest.mark.vcan
pytest.importorskip("pyxcp")
NEW_N1 = (11.0, 3.0)
DAQ_SAMPLES = 200


def test_pyxcp_calibrates_and_measures_the_controller_on_vcan0(vcan0, tmp_path: Path) -> None:
    from pyxcp.config import create_application_from_config
    from pyxcp.master import Master

    from controller.config import ControllerConfig
    from controller.xcp.a2l import a2l_text

    a2l = a2l_text(ControllerConfig())  # what `uwarm-hil a2l` writes
    key = os.urandom(16)
    key_file = tmp_path / "operator.key"
    key_file.write_bytes(key)
    key_file.chmod(0o600)
    run = tmp_path / "run"
    common = ["-i", "socketcan", "-c", vcan0, "--lockstep", "--no-realtime", "--key-file",
              str(key_file), "--run-dir", str(run)]
    app = create_application_from_config(
        {"General": {"diagnostics_on_failure": False},
         "Transport": {"layer": "CAN", "timeout": 10.0,  # an emulated guest: answers are slow
                       "CAN": {"can_id_master": MASTER_ID, "can_id_slave": SLAVE_ID}}},
        log_level=logging.ERROR)
    r: dict[str, object] = {}
    with Processes(tmp_path) as procs:
        # ACTIVE from the start: the law steps every cycle (N1 is live-safe)
        # the emulated guest under load stalled the pair for seconds: 5 s without feedback
        # is the lockstep fault (FEEDBACK_STALE), and DAQ then saw no law step (2 of 10)
        config = tmp_path / "controller.toml"
        config.write_text("lockstep_feedback_timeout_s = 600.0\n")
        procs.start("controller", ["nice", "-n", "10", str(BIN / "uwarm-controller"), *common,
                                   "--xcp", "--enable-on-start", "--config", str(config)])
        procs.start("plant", ["nice", "-n", "10", str(BIN / "uwarm-plant"), *common])
        bus = open_bus(interface="socketcan", channel=vcan0)
        listen = open_bus(interface="socketcan", channel=vcan0,
                          can_filters=[{"can_id": SLAVE_ID, "can_mask": 0x7FF,
                                        "extended": False}])
        daq = DaqCollector()
        notifier = can.Notifier(listen, [daq], timeout=0.1)
        t0 = time.monotonic()
        try:
            with Master("can", config=app, transport_layer_interface=bus) as x:
                x.seed_n_key_function = key_function(key)
                _, r["connect_attempts"] = connect(x, attempts=int(WAIT_S // 30))
                r["name"] = x.identifier(1)
                n1 = a2l_address(a2l, "CHARACTERISTIC", "N1")
                x.cond_unlock("calpag")
                r["locked_after"] = x.getCurrentProtectionStatus()["calpag"]
                x.setMta(n1)
                r["n1_before"] = list(struct.unpack("<2f", x.upload(8)))
                new = struct.pack("<2f", *NEW_N1)
                x.setMta(n1)
                x.download(new[:6], block_mode_length=8)
                x.downloadNext(new[6:], 2, last=True)
                r["out_of_range"] = refused_code(lambda: (x.setMta(n1),
                                                          x.download(struct.pack("<f", 80.0))))
                x.setMta(n1)
                r["n1_after"] = list(struct.unpack("<2f", x.upload(8)))
                r["first_pid"] = _daq_of_the_angles(x, a2l, daq)
                x.disconnect()
        finally:
            notifier.stop()
            listen.shutdown()
            bus.shutdown()
            r["pyxcp_s"] = round(time.monotonic() - t0, 1)
            print(f"pyxcp session on {vcan0}: {r['pyxcp_s']} s")
        for name in ("controller", "plant"):
            assert procs.interrupt(name) == 0, procs.output(name)[-1500:]
    assert r["name"] == "uwarm" and not r["locked_after"]
    assert r["n1_before"] == list(ControllerConfig().law.n1)
    assert r["out_of_range"] == 0x22  # ERR_OUT_OF_RANGE
    assert r["n1_after"] == list(NEW_N1)  # the refused write changed nothing
    with (run / "xcp_changes.csv").open() as f:
        assert [row["parameter"] for row in csv.DictReader(f)] == ["N1[0]", "N1[1]"]
    samples = angle_samples([f for _, f in daq.frames], int(r["first_pid"]))  # type: ignore[call-overload]
    assert len(samples) >= DAQ_SAMPLES
    cycles = sorted(samples)
    assert cycles == list(range(cycles[0], cycles[0] + len(cycles)))  # every cycle
    trace = np.genfromtxt(run / "controller_trace.csv", delimiter=",", names=True)
    by_cycle = {int(c): (np.float32(a), np.float32(b))
                for c, a, b in zip(trace["cycle"], trace["q1"], trace["q2"], strict=True)}
    # the trace has the cycles the law stepped on (fresh feedback)
    traced = [c for c in cycles if c in by_cycle]
    assert len(traced) >= DAQ_SAMPLES // 2, _controller_said(run)
    assert all(samples[c] == by_cycle[c] for c in traced)


def _controller_said(run: Path) -> str:
    """Its own account of a run whose law did not step while DAQ ran (the guest's files are
    gone after the boot): the state it ended in and its last events."""
    s = json.loads((run / "controller_summary.json").read_text())
    return (f"controller ended {s['final_state']} (fault {s['fault']}) after {s['cycles']} "
            f"cycles, stop: {s['stop_reason']}; last events: {s['events'][-4:]}")


def _daq_of_the_angles(x: object, a2l: str, daq: DaqCollector) -> int:
    """cycle, q1, q2 every cycle (event 0), until DAQ_SAMPLES samples came; the first PID."""
    entries = [a2l_address(a2l, "MEASUREMENT", n) for n in ("cycle", "q1", "q2")]
    x.freeDaq()  # type: ignore[attr-defined]
    x.allocDaq(1)  # type: ignore[attr-defined]
    x.allocOdt(0, len(entries))  # type: ignore[attr-defined]
    for odt in range(len(entries)):
        x.allocOdtEntry(0, odt, 1)  # type: ignore[attr-defined]
    for odt, address in enumerate(entries):
        x.setDaqPtr(0, odt, 0)  # type: ignore[attr-defined]
        x.writeDaq(0xFF, 4, 0, address)  # type: ignore[attr-defined]
    x.setDaqListMode(0, 0, 0, 1, 0)  # type: ignore[attr-defined]
    first = int(x.startStopDaqList(1, 0).firstPid)  # type: ignore[attr-defined]
    wait_until(lambda: sum(1 for _, f in daq.frames if f[0] == first) > DAQ_SAMPLES + 1, WAIT_S)
    x.startStopSynch(0)  # type: ignore[attr-defined]
    return first
