"""`uwarm-hil isolated -- CMD`: the command is passed on as typed."""

from __future__ import annotations

import subprocess
import sys

import pytest

from uwarm_common.netns import unshare_prefix


def test_only_the_first_double_dash_is_taken_the_commands_own_are_kept() -> None:
    """Every "--" was dropped: `isolated -- tools/steal.py -- CMD` lost its own."""
    if unshare_prefix() is None:
        pytest.skip("cannot create an isolated network namespace")
    r = subprocess.run([sys.executable, "-m", "uwarm_hil.cli", "isolated", "--", "sh", "-c",
                        'echo "$@"', "sh", "--", "a", "--", "b"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "-- a -- b"
