"""``uwarm-controller --xcp``: refused in one line when it cannot be served; the A2L CLI."""

from __future__ import annotations

import subprocess
import sys

import pytest

CTRL = [sys.executable, "-m", "controller.cli", "-i", "virtual", "--duration", "1",
        "--no-realtime", "--xcp"]


@pytest.mark.parametrize("extra, said", [
    (["--xcp-ids", "0x100,0x7E1"], "CAN ID 0x100 is the DBC's TORQUE_COMMAND"),
    (["--xcp-ids", "0x7E0,0x7E0"], "two different 11-bit IDs"),
    (["--profile", "cia402"], "only with the dbc profile"),
])
def test_xcp_that_cannot_be_served_is_refused_in_one_line(extra, said) -> None:
    r = subprocess.run(CTRL + extra, capture_output=True, text=True, timeout=120)
    errors = [line for line in r.stderr.splitlines() if line.startswith("error:")]
    assert r.returncode == 2 and len(errors) == 1 and said in errors[0], r.stderr
    assert "Traceback" not in r.stderr
