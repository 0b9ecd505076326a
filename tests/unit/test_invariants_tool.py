"""tools/invariants.py: compare finds the first differing line, ignores only raw/, and the
summaries keep every key while dropping only the excluded values."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path
from types import ModuleType

import pytest

TOOL = Path(__file__).resolve().parents[2] / "tools" / "invariants.py"


@pytest.fixture(scope="module")
def inv() -> ModuleType:
    spec = importlib.util.spec_from_file_location("invariants", TOOL)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(TOOL.parent))  # as when run: its folder's rt_runs
    try:
        spec.loader.exec_module(mod)
    finally:
        sys.path.remove(str(TOOL.parent))
    return mod


def _capture(root: Path, files: dict[str, str]) -> Path:
    for name, text in files.items():
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text(text)
    return root


BASE = {"paper/table.md": "a\nb\nc\n", "help/x.txt": "usage\n", "raw/summary.json": "1",
        "run/trace.csv": "t,tau1,tau2\n0,16.9,4.9\n"}


def test_identical_captures_pass_and_raw_is_not_compared(inv, tmp_path, capsys):
    a = _capture(tmp_path / "a", BASE)
    b = _capture(tmp_path / "b", {**BASE, "raw/summary.json": "2", "raw/extra.err": "x"})
    assert inv.compare(a, b) == 0
    out = capsys.readouterr().out
    assert "help: identical" in out and "paper: identical" in out and "raw" not in out
    assert "3 of 3 items identical" in out


def test_first_differing_line_and_missing_files_are_reported(inv, tmp_path, capsys):
    a = _capture(tmp_path / "a", BASE)
    b = _capture(tmp_path / "b", {**BASE, "paper/table.md": "a\nb\nC\nd\n",
                                  "help/y.txt": "new\n",
                                  "run/trace.csv": "t,tau1,tau2\n0,16.9,5\n"})
    assert inv.compare(a, b) == 1
    out = capsys.readouterr().out
    assert "paper: DIFFERS" in out and "table.md: line 3:" in out
    assert "A: c" in out and "B: C" in out
    assert "y.txt: only in B" in out and "0 of 3 items identical" in out
    assert "trace.csv: line 2, column tau2 (4.9 against 5):" in out


def test_a_longer_file_and_a_missing_item_differ(inv, tmp_path, capsys):
    a = _capture(tmp_path / "a", BASE)
    b = _capture(tmp_path / "b", {"paper/table.md": "a\nb\nc\nd\n", "run/trace.csv": "t\n"})
    assert inv.compare(a, b) == 1
    out = capsys.readouterr().out
    assert "table.md: 3 lines against 4" in out and "help: DIFFERS\n  only in A" in out


def test_summary_keeps_every_key_and_drops_only_excluded_values(inv, tmp_path):
    tree = tmp_path / "checkout"
    summary = {"run_dir": "/somewhere", "law": "smc", "timing_us": {"exec": {"p50": 80.1}},
               "events": [{"kind": "ENABLE", "t_ns": 123}], "frames_on_bus":
               {"CONTROLLER_STATUS": 287, "TORQUE_COMMAND": 2005},
               "dbc": f"{tree}/dbc/uwarm.dbc"}
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    keys, values = inv.summary_lines({"summary.json": tmp_path / "summary.json"}, tree)
    assert keys == sorted(f"summary.json:{k}" for k in (
        "run_dir", "law", "timing_us.exec.p50", "events", "dbc",
        "frames_on_bus.CONTROLLER_STATUS", "frames_on_bus.TORQUE_COMMAND"))
    assert values == ['summary.json:dbc = "<tree>/dbc/uwarm.dbc"',
                      'summary.json:events.0.kind = "ENABLE"',
                      "summary.json:frames_on_bus.TORQUE_COMMAND = 2005",
                      'summary.json:law = "smc"']


def test_drop_columns_keeps_the_others_in_order(inv, tmp_path):
    (tmp_path / "in.csv").write_text("t,latency_us,tau1\n0,261.1,16.9\n0.001,219.6,17.0\n")
    inv.drop_columns(tmp_path / "in.csv", tmp_path / "out.csv", {"latency_us"})
    assert (tmp_path / "out.csv").read_text() == "t,tau1\n0,16.9\n0.001,17.0\n"
