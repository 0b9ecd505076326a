"""Issue 21's three situations, driven from outside with SIGSTOP/SIGCONT on the isolated
bus: a frozen controller, a silent plant, a plant at half speed.  Each must end in a fault
with its own reason and zero torque, without a torque kick and without divergence."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from .host_gate import needs_realtime, on_a_realtime_host, scenario_result

PY = sys.executable
pytestmark = pytest.mark.netns


def _run(isolated, folder: Path, *names: str) -> dict:
    """The scenario's situations; a pair that cannot reach ACTIVE before the freeze (the host
    stopped it) is a real-time check (scenario exit 75)."""
    r = isolated([PY, str(Path(__file__).with_name("scenario_stall.py")), str(folder), *names],
                 timeout=400)
    scenario_result(r)
    out = json.loads(r.stdout.strip().splitlines()[-1])
    print(f"\nstall scenario: {json.dumps(out, indent=1)}")
    return out


def _no_kick_no_divergence(s: dict) -> None:
    assert s["state_before"] == "ACTIVE"
    assert s["torque_after_fault"] == {"tau1": 0.0, "tau2": 0.0, "enable": False}
    # no kick: the torque the plant applied never rose in one period after the freeze by
    # more than the run's normal total variation in a second (issue 21's measure; a kick is
    # a rise, the fault's drop to zero is not; the kick measured before was 50 N m)
    assert s["later_max_rise"] <= max(2 * s["normal_max_rise"] + 0.5,
                                      s["normal_tv_nm_per_s"] * 1.0), s
    # the guards: a fault beyond 0.3 rad, or beyond 50 ms (50 steps) at the torque limit
    assert s["worst_error_rad"] < 0.3 and s["longest_saturation_ms"] <= 50
    assert s["exit_codes"] == [0, 0]


def test_frozen_controller_faults_without_a_kick(isolated, tmp_path) -> None:
    on_a_realtime_host(lambda folder: _frozen_controller(isolated, folder), tmp_path)


def _frozen_controller(isolated, folder: Path) -> None:
    out = _run(isolated, folder, "frozen_controller", "frozen_controller_short")
    long, short = out["frozen_controller"], out["frozen_controller_short"]
    for s in (long, short):
        _no_kick_no_divergence(s)
        assert s["plant_watchdog_trips"] >= 1  # the plant ran on and zeroed the torque
    # "did I run?": 210 ms is over the controller's own stall limit (100 ms)
    assert long["fault_on_bus"] == long["controller_fault"] == "OVERRUN"
    assert long["stalls"]["longest"][0]["ms"] > 150 and long["stalls"]["over_limit"] == 1
    # 60 ms is not, but the plant's watchdog (20 ms) tripped meanwhile (a host stall on top
    # of the freeze can take it over the stall limit: then the freeze was not the one meant)
    stall = short["stalls"]["longest"][0]["ms"]
    needs_realtime(40 < stall < 100, f"the 60 ms freeze was a {stall} ms stall")
    assert short["fault_on_bus"] == short["controller_fault"] == "PLANT_WATCHDOG"


def test_silent_plant_is_stale_feedback_and_the_plant_says_it_stalled(isolated,
                                                                      tmp_path) -> None:
    on_a_realtime_host(lambda folder: _silent_plant(isolated, folder), tmp_path)


def _silent_plant(isolated, folder: Path) -> None:
    s = _run(isolated, folder, "silent_plant")["silent_plant"]
    _no_kick_no_divergence(s)
    assert s["fault_on_bus"] == s["controller_fault"] == "FEEDBACK_STALE"
    kept = s["plant_realtime_kept"]
    assert kept["lag_events"] >= 1 and kept["longest"][0]["ms"] >= 100


def test_half_speed_plant_stops_the_controller_instead_of_diverging(isolated,
                                                                   tmp_path) -> None:
    on_a_realtime_host(lambda folder: _half_speed_plant(isolated, folder), tmp_path)


def _half_speed_plant(isolated, folder: Path) -> None:
    s = _run(isolated, folder, "half_speed_plant")["half_speed_plant"]
    _no_kick_no_divergence(s)
    assert s["controller_fault"] in ("PLANT_LAGGING", "FEEDBACK_STALE")
    assert s["plant_realtime_kept"]["lag_events"] >= 5
