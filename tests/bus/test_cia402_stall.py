"""The CiA 402 plant SIGSTOPped for 150 ms in an ACTIVE real-time run (issue 21's silent
plant, for the drives' profile): the controller faults with zero torque, the drives' own
watchdog does not take the emulator's stall for the master's silence, and the plant's
``realtime_kept`` says what it did not simulate."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from .host_gate import needs_realtime, on_a_realtime_host, scenario_result

PY = sys.executable
pytestmark = pytest.mark.netns


def test_a_stalled_cia402_plant_faults_the_controller_and_says_so(isolated, tmp_path) -> None:
    on_a_realtime_host(lambda folder: _stalled_plant(isolated, folder), tmp_path)


def _stalled_plant(isolated, folder: Path) -> None:
    """A pair that cannot reach ACTIVE before the freeze (the host stopped it) is a real-time
    check (scenario exit 75); what happens after the freeze is asserted."""
    r = isolated([PY, str(Path(__file__).with_name("scenario_cia402_stall.py")),
                  str(folder)], timeout=900)
    scenario_result(r)
    s = json.loads(r.stdout.strip().splitlines()[-1])
    print(f"\ncia402 stall: {json.dumps(s, indent=1)}")
    # was the plant silent while the controller ran? yes: FEEDBACK_STALE, zero torque
    assert s["controller_fault"] == "FEEDBACK_STALE" and s["final_state"] == "FAULT", s
    assert s["last_rpdo"]["target_permille"] == 0
    assert s["last_rpdo"]["controlword"] in (0x0002, 0x0000)  # quick stop, disable voltage
    after = [tuple(t) for t in s["applied_torque_at_end"]]  # from the freeze on
    # the stall's last fraction of a period is integrated with the torque held (as a drive
    # holds it within a period: the policy for a short miss); every period after it is zero
    assert len(after) > 1 and all(t == (0.0, 0.0) for t in after[1:]), after
    # the guards (0.3 rad, 50 steps at the limit) hold whatever the host does; tracking
    # within 0.1 rad up to the freeze needs a host that kept real time
    assert s["worst_error_rad"] < 0.3 and s["longest_saturation_ms"] <= 50, s
    needs_realtime(s["worst_error_rad"] < 0.1,
                   f"tracked within {s['worst_error_rad']} rad (0.1 expected) before the freeze")
    # the emulator's own 150 ms: not simulated, counted, and not the master's silence
    kept = s["plant_realtime_kept"]
    assert kept["lag_events"] >= 1 and kept["longest"][0]["ms"] >= 100, kept
    assert s["plant_watchdog_trips"] == 0 and "0x8250" not in s["drive_faults"], s
    assert s["exit_codes"] == [0, 0]
