"""Verdicts the operator can trust (issue 27 finding 3): spoofed challenge, status and
verdict frames from a separate process do not make `uwarm-hil operator` report an
acceptance."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

PY = sys.executable
pytestmark = pytest.mark.netns


def test_spoofed_answers_are_reported_as_forged_and_the_tool_exits_non_zero(isolated) -> None:
    script = Path(__file__).with_name("scenario_forged_verdict.py")
    r = isolated([PY, str(script), "6"], timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    print(f"\nforged verdicts: {[(t['rc'], t['spoofed_frames']) for t in out['spoofed']]}; "
          f"genuine: {out['genuine']['lines']}")
    for t in out["spoofed"]:
        text = "\n".join(t["lines"])
        assert t["saw_command"] and t["spoofed_frames"] > 0, t
        assert t["rc"] != 0, t
        assert "FORGED CONTROLLER_VERDICT" in text and "accepted" not in text, t
        assert "controller: ACTIVE" not in text, t
        # the controller's own, verified answer still comes through
        assert "ENABLE refused by the controller: STATE_FORBIDS" in text, t
    assert out["genuine"]["rc"] == 1
    assert out["genuine"]["lines"][0] == "ENABLE refused by the controller: STATE_FORBIDS"
    assert out["controller_refused_enable"] == 7  # it refused each one
    assert out["controller_exit"] == 0
