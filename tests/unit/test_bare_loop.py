"""The bare reference loop beside a real-time run, and the ratio the summary derives."""

from __future__ import annotations

import json
import threading
import time

from uwarm_hil.host.bare_loop import BareLoop, start_bare_loop, stop_bare_loop
from uwarm_hil.launch.cause import host_timing


def test_bare_loop_stops_when_told_and_summarises_its_wakes() -> None:
    loop = BareLoop(seconds=10.0, priority=80)
    ticks = threading.Timer(0.2, loop._stop.set)
    ticks.start()
    loop._run()  # here: SCHED_FIFO if allowed, else normal priority (said in the summary)
    out = loop.stop()
    assert 50 <= out["wakes"] < 10_000  # stopped after ~0.2 s, not at 10 s
    assert out["scheduling"].startswith(("SCHED_FIFO 80", "normal priority"))
    assert out["p50_us"] <= out["p99_us"] <= out["max_us"]
    assert out["spin_us"] == 0 and out["missed_deadlines"] >= 0


def test_bare_loop_process_writes_its_figures_on_sigterm(tmp_path) -> None:
    out = tmp_path / "bare.json"
    proc = start_bare_loop(60.0, 80, out)
    assert proc is not None
    while not out.exists():  # its SIGTERM handler is set before it writes this
        assert proc.poll() is None, "the bare loop exited on its own"
        time.sleep(0.01)
    figures = stop_bare_loop(proc, out)
    assert proc.returncode == 0, figures
    assert json.loads(out.read_text()) == figures
    # stopped after it was ready: the loop's own summary, however few its wakes
    assert figures["scheduling"] and figures["wakes"] >= 0 and figures["spin_us"] == 0


def test_host_timing_gives_the_wake_p99_as_a_multiple_of_the_bare_loops() -> None:
    ctrl = {"timing_us": {"wake_lateness": {"p99": 30.0}}}
    t = host_timing(ctrl, {}, {"p99_us": 12.0, "p50_us": 3.0})
    assert t["wake_p99_over_bare_p99"] == 2.5 and t["bare_loop"]["p99_us"] == 12.0
    assert host_timing(ctrl, {}, None)["wake_p99_over_bare_p99"] is None  # lockstep: none
