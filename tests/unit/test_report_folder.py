"""`uwarm-hil report` reports only folders `uwarm-hil run` or `paper` wrote, and embeds only
their own figures (issue 26: the system's temporary folder once became a 79 MB page of
other programs' PNGs)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from tests.unit.test_report_format import _metrics

PNG = b"\x89PNG\r\n\x1a\n" + bytes(32)  # only embedded, never decoded here


def _report(folder: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "uwarm_hil.cli", "report", str(folder)],
                          capture_output=True, text=True, timeout=120)


def test_a_folder_that_is_not_a_run_is_refused_and_left_alone(tmp_path) -> None:
    (tmp_path / "someone-else").mkdir()
    (tmp_path / "someone-else" / "photo.png").write_bytes(PNG)
    (tmp_path / "summary.json").write_text(json.dumps({"name": "not ours"}))
    r = _report(tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.count("\n") == 1 and "not a run folder" in r.stderr
    assert not (tmp_path / "report.html").exists()


def test_a_run_folder_embeds_its_own_figures_not_those_below_it(tmp_path) -> None:
    (tmp_path / "summary.json").write_text(json.dumps({"ok": True, "problems": []}))
    (tmp_path / "tracking.png").write_bytes(PNG)
    (tmp_path / "older-copy").mkdir()
    (tmp_path / "older-copy" / "tracking.png").write_bytes(PNG)
    r = _report(tmp_path)
    assert r.returncode == 0, r.stderr
    page = (tmp_path / "report.html").read_text()
    assert page.count("data:image/png;base64,") == 1 and "older-copy" not in page


def test_a_paper_folder_embeds_its_per_run_figures_only(tmp_path) -> None:
    (tmp_path / "table.json").write_text(json.dumps({"smc": _metrics(0.83, 15393.7, 7, 153)}))
    (tmp_path / "experiment.json").write_text(json.dumps({}))
    (tmp_path / "cylinder" / "smc").mkdir(parents=True)
    (tmp_path / "cylinder" / "smc" / "tracking.png").write_bytes(PNG)
    (tmp_path / "unrelated" / "smc").mkdir(parents=True)
    (tmp_path / "unrelated" / "smc" / "tracking.png").write_bytes(PNG)
    r = _report(tmp_path)
    assert r.returncode == 0, r.stderr
    page = (tmp_path / "report.html").read_text()
    assert "cylinder/smc/tracking.png" in page and "unrelated" not in page
    assert page.count("data:image/png;base64,") == 1
