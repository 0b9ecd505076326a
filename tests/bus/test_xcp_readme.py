"""The README's "Calibration over XCP" section, run as written (its commands and what it says
they print are read from the README itself).

Lockstep from end to end: nothing in it needs real time, so nothing goes through the host
gate.  The commands run in a scratch folder whose .venv points at the repository's, so
uwarm.a2l, operator.key and runs/xcp land there.
"""

from __future__ import annotations

import csv
import json
import re
import subprocess

import pytest

from tests.bus.vcan_support import REPO

pytestmark = pytest.mark.netns
pytest.importorskip("pyxcp")


def readme_section() -> str:
    return (REPO / "README.md").read_text().split("\n## Calibration over XCP\n", 1)[1] \
        .split("\n## ", 1)[0]


def readme_commands(section: str) -> list[str]:
    block = section.split("```sh\n", 1)[1].split("```", 1)[0]
    return [line.strip() for line in block.splitlines() if line.strip()]


def readme_promises(section: str) -> list[str]:
    """The lines the README says the commands print, in order."""
    text = " ".join(section.split())
    listed = re.search(r"It prints ((?:`[^`]+`(?:, then )?)+)", text)
    assert listed is not None, "the README no longer says what the commands print"
    return re.findall(r"`([^`]+)`", listed.group(1))


def test_readme_calibration_over_xcp_runs_as_written(isolated, tmp_path) -> None:
    section = readme_section()
    commands = readme_commands(section)
    promised = readme_promises(section)
    assert [c.split()[1] for c in commands] == ["a2l", "keygen", "isolated"], commands
    assert len(promised) == 3, promised
    work = tmp_path / "checkout"
    work.mkdir()
    (work / ".venv").symlink_to(REPO / ".venv")
    lines: list[str] = []
    for command in commands:
        r = subprocess.run(["sh", "-c", command], cwd=work, capture_output=True, text=True,
                           timeout=300)
        lines += (r.stdout + r.stderr).splitlines()
        if command.split()[1] != "isolated":
            assert r.returncode == 0, r.stdout + r.stderr
    # the promised lines, in that order (the pair's summary lines come after them)
    at = 0
    for want in promised:
        found = [i for i, line in enumerate(lines[at:], at) if line.strip() == want]
        assert found, f"{want!r} not printed after line {at}:\n" + "\n".join(lines)
        at = found[0] + 1
    run = work / "runs" / "xcp"
    with (run / "xcp_changes.csv").open() as f:
        changes = list(csv.DictReader(f))
    assert [(c["parameter"], float(c["new"]), c["state"]) for c in changes] == [
        ("N1[0]", 11.0, "READY"), ("N1[1]", 3.0, "READY")]
    summary = json.loads((run / "controller_summary.json").read_text())
    assert summary["xcp"]["parameter_changes"] == 2
    assert summary["xcp"]["last_refusal"].startswith("OUT_OF_RANGE: N1[0] = 80")
    assert summary["xcp"]["unlock_possible"]
