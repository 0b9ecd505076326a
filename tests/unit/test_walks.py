"""The two walks of docs/architecture.md, measured (issue 22): an encoder frame to its torque
frame crosses at most 10 of the project's files, an operator's ENABLE to the decision at
most 8, and the document says the numbers the trace measures."""

from __future__ import annotations

import re
import sys
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))

import pytest  # noqa: E402
import trace_cycle  # noqa: E402

from uwarm_common.port import BusPort  # noqa: E402


def _typical(tracers: list[trace_cycle.Tracer]) -> frozenset[str]:
    return Counter(frozenset(trace_cycle._files(t)) for t in tracers).most_common(1)[0][0]


def test_the_walks_stay_short_and_the_document_says_how_long(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # the scripted bus replaces BusPort.arrival_ns (its frames' stamps): put it back after
    monkeypatch.setattr(BusPort, "arrival_ns", BusPort.arrival_ns)
    traced = trace_cycle.run(False)
    torque, enable = _typical(traced["torque"]), _typical(traced["enable"])
    assert "controller/laws/steps.py" in torque and "uwarm_common/port.py" in torque
    assert "uwarm_common/secoc.py" in enable and "controller/core.py" in enable
    assert len(torque) <= 10, sorted(torque)
    assert len(enable) <= 8, sorted(enable)
    text = (ROOT / "docs" / "architecture.md").read_text()
    said = re.search(r"\*\*Encoder → torque\*\*.*?\*\*(\d+) files\*\*", text, re.S)
    said_enable = re.search(r"\*\*ENABLE\*\*.*?\*\*(\d+) files\*\*", text, re.S)
    assert said and said_enable
    assert int(said.group(1)) == len(torque)
    assert int(said_enable.group(1)) == len(enable)


def test_every_function_the_walks_name_is_one_the_trace_runs(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Each ``path.py``: ``name`` of the walks' steps is a function the traced cycles enter
    in that file: the walks cannot drift from the code without this failing."""
    monkeypatch.setattr(BusPort, "arrival_ns", BusPort.arrival_ns)
    traced = trace_cycle.run(True)
    ran = {s for tracers in traced.values() for t in tracers for s in t.seen}
    text = (ROOT / "docs" / "architecture.md").read_text()
    walks = text[text.index("## Two walks"):text.index("How the count came down")]
    named = re.findall(r"`((?:[a-z_0-9]+/)+[a-z_0-9]+\.py)`: `([A-Za-z_][\w.]*)`", walks)
    assert len(named) > 25
    missing = [f"{path}: {name}" for path, name in named
               if not any(s.startswith(f"{path}:") and (s.endswith(f":{name}")
                                                       or s.endswith(f".{name}"))
                          for s in ran)]
    assert not missing, missing
