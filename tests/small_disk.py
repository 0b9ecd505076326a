"""A script run with a small disk of its own: a tmpfs in a private mount namespace (root and
``unshare``), for the tests of what a full disk does."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

NO_TMPFS = 97  # the shell's exit status when the tmpfs could not be mounted


def run_on_small_disk(tmp_path: Path, script: str, size: str, then: str = "",
                      timeout: float = 300) -> subprocess.CompletedProcess[str]:
    """``script`` (Python source) run by this interpreter with a ``size`` tmpfs mounted at
    ``tmp_path/small`` as its argv[1]; ``then``: shell run after it inside the namespace
    (the script's status is in $rc).  Skips the test where no tmpfs can be mounted."""
    if shutil.which("unshare") is None:
        pytest.skip("needs unshare for a private tmpfs")
    mnt = tmp_path / "small"
    mnt.mkdir()
    path = tmp_path / "script.py"
    path.write_text(script)
    r = subprocess.run(["unshare", "--mount", "sh", "-c",
                        f"mount -t tmpfs -o size={size} none {mnt} || exit {NO_TMPFS}; "
                        f"{sys.executable} {path} {mnt}; rc=$?; {then or ':'}; exit $rc"],
                       capture_output=True, text=True, timeout=timeout)
    if r.returncode == NO_TMPFS:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    return r
