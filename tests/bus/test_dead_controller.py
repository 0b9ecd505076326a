"""A dead controller cannot be impersonated (issue 27 finding 2), from an attacker's process
on the isolated bus: scenario_dead_controller.py, three trials of each attack."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from .host_gate import on_a_realtime_host, scenario_result

PY = sys.executable
# trials of each attack: 3 (an attempt of 5 took 122 s of CI's 25 minutes)
TRIALS = 3
pytestmark = pytest.mark.netns


def test_after_the_controllers_death_a_spoofer_gets_nothing_once_the_watchdog_tripped(
        isolated, tmp_path) -> None:
    on_a_realtime_host(lambda _: _dead_controller(isolated), tmp_path)


def _dead_controller(isolated) -> None:
    script = Path(__file__).with_name("scenario_dead_controller.py")
    r = isolated([PY, str(script), str(TRIALS)], timeout=1500)
    scenario_result(r)
    out = json.loads(r.stdout.strip().splitlines()[-1])
    by_kind: dict[str, list[dict]] = {}
    for attack in out["attacks"]:
        by_kind.setdefault(attack["kind"], []).append(attack)
    print("\ndead controller: " + "; ".join(
        f"{kind}: periods applied {[a['periods_applied'] for a in attacks]} of "
        f"{[a['sent'] for a in attacks]} frames" for kind, attacks in by_kind.items()))
    print(f"plant: {out['plant']}")
    assert {k: len(v) for k, v in by_kind.items()} == {"seamless": TRIALS, "late": TRIALS,
                                                       "blind": TRIALS}
    # (a) a seamless continuation within the watchdog: an unkeyed classic torque stream
    # cannot tell it from the controller (measured, printed; the secured profiles close it)
    # (b) 2 s after the kill the watchdog has tripped and latched: nothing applied
    assert [a["periods_applied"] for a in by_kind["late"]] == [0] * TRIALS
    assert all(a["watchdog_bit_after"] for a in by_kind["late"])
    # (c) junk + forged challenges: an epoch change (latched) on top of the latched watchdog
    assert [a["periods_applied"] for a in by_kind["blind"]] == [0] * TRIALS
    assert all(a["watchdog_bit_after"] and a["plant_fault_bit_after"] for a in by_kind["blind"])
    assert out["plant"]["epoch_changes"] >= TRIALS * 3  # each forged challenge counted
    # after every attack the legit restart (authenticated RESET, then ENABLE) revived the
    # plant: the scenario waited for its watchdog bit to clear 15 times
    assert out["exit_codes"] == [0, 0]
