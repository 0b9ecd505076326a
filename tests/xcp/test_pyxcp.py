"""pyxcp, the Python XCP master, drives the slave of a lockstep pair (in process, virtual
CAN; the pair steps in a thread while pyxcp waits for answers).  The same script drives
the cross-process run on the isolated bus (tests/bus/test_xcp_bus.py)."""

from __future__ import annotations

import threading
from dataclasses import replace

import can
import numpy as np
import pytest

from tests.bus.scenario_xcp import DaqCollector, angle_samples, drive
from tests.xcp.pair import Pair, assert_same_torques
from tests.xcp.slave_fixture import KEY

pytest.importorskip("pyxcp")


def test_pyxcp_measures_and_calibrates_a_running_pair(tmp_path) -> None:
    run = tmp_path / "run"
    pair = Pair(run)
    master_bus = can.Bus(interface="virtual", channel=pair.channel)
    listen_bus = can.Bus(interface="virtual", channel=pair.channel)
    daq = DaqCollector()
    notifier = can.Notifier(listen_bus, [daq], timeout=0.05)
    stop = threading.Event()

    def loop() -> None:
        while not stop.is_set():
            pair.step()

    stepper = threading.Thread(target=loop, daemon=True)
    stepper.start()
    try:
        r = drive(master_bus, KEY, run, daq)
    finally:
        stop.set()
        stepper.join(10)
        notifier.stop()
        master_bus.shutdown()
        listen_bus.shutdown()
    last = pair.ctrl.runner.cycles
    pair.close()
    assert r["name"] == "uwarm" and r["a2l_is_the_generated_one"]
    assert r["locked_before"] and not r["locked_after"]
    assert r["write_locked"] == "NotImplementedError: Pre-action UNLOCK_SLAVE"  # 0x25's
    assert r["n1_before"] == list(pair.ctrl.cfg.law.n1)
    assert r["n1_after"] == [11.0, 3.0] == r["n1_after_refusal"]
    assert r["out_of_range"] == 0x22
    assert r["logged"] and [line.split(",")[2] for line in r["changes"][1:]] == [
        "N1[0]", "N1[1]"]
    first = int(r["changes"][1].split(",")[1])
    # the torque: as a run switched to that N1 by hand at that point of the reference
    ta = np.genfromtxt(run / "controller_trace.csv", delimiter=",", names=True)
    t_first = float(ta["t"][ta["cycle"] == first][0])
    by_hand = Pair(tmp_path / "by_hand", xcp=False)
    by_hand.run_to_reference_time(t_first)
    core = by_hand.ctrl.core
    core.use_params(replace(core.law_params, n1=(11.0, 3.0)))
    by_hand.run_to(by_hand.ctrl.runner.cycles + last - first)
    by_hand.close()
    assert_same_torques(ta, tmp_path / "by_hand", t_first)
    # DAQ: the angles on both events; eight signals at 1 kHz do not fit the bus budget
    assert r["budget_refusal"] == 0x2A and r["daq_eight"] == 0
    slow = angle_samples([bytes.fromhex(f) for f in r["daq_10ms"]], r["first_pid_10ms"])
    fast = angle_samples([bytes.fromhex(f) for f in r["daq_1ms"]], r["first_pid_1ms"])
    assert len(slow) >= 30 and len(fast) >= 500
    assert all(b - a == 10 for a, b in zip(sorted(slow), sorted(slow)[1:], strict=False))
    assert sorted(fast) == list(range(min(fast), min(fast) + len(fast)))  # every cycle
    by_cycle = {int(c): (q1, q2) for c, q1, q2 in zip(ta["cycle"], ta["q1"], ta["q2"],
                                                        strict=True)}
    for cycle, angles in {**slow, **fast}.items():
        want = by_cycle[cycle]
        assert angles == (np.float32(want[0]), np.float32(want[1])), cycle
