"""The README's commands leave no secrets or build output for git to pick up (issue 26)."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def test_keys_and_wheels_are_ignored_by_git() -> None:
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    paths = ["operator.key", "frames.key", "configs/site.key", "dist/uwarm_hil-0.1.0.whl",
             "msgpack-1.1.0-cp311-cp311-linux_x86_64.whl"]
    r = subprocess.run(["git", "check-ignore", "--no-index", *paths], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.stdout.split() == paths, r.stdout + r.stderr


def test_the_readme_s_wheel_command_writes_only_our_wheel_to_dist() -> None:
    commands = re.findall(r"pip wheel[^\n`]*", (ROOT / "README.md").read_text())
    assert commands, "the README shows how to build the wheel"
    for command in commands:
        assert "--no-deps" in command and "-w dist" in command, command
