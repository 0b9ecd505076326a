"""`uwarm-hil run --key-file`: the operator key for both nodes and the launcher's own
commands (issue 26), given as a path: the key itself never on a command line."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from uwarm_hil.cli import build_parser
from uwarm_hil.launch.children import child_commands


def _key(tmp_path):
    path = tmp_path / "op.key"
    path.write_text(os.urandom(16).hex())
    path.chmod(0o600)
    return path


def test_both_nodes_get_the_key_file_by_path_never_the_key(tmp_path) -> None:
    key = _key(tmp_path)
    args = build_parser().parse_args(["run", "--key-file", str(key)])
    ctrl, plant = child_commands(args, {"interface": "udp_multicast"}, tmp_path / "run")
    for argv in (ctrl, plant):
        assert argv[argv.index("--key-file") + 1] == str(key.resolve())
        assert key.read_text() not in " ".join(argv)  # ps shows argv; the key stays a file


def test_a_run_with_a_key_file_authenticates_both_nodes(tmp_path) -> None:
    """As a user types it: both nodes check commands with the key (their own summaries), the
    launcher says so before the run and in summary.json."""
    from uwarm_common.netns import unshare_prefix

    if unshare_prefix() is None:
        pytest.skip("cannot create an isolated network namespace for the demo bus")
    key, out = _key(tmp_path), tmp_path / "run"
    env = {k: v for k, v in os.environ.items()
           if not k.startswith("CAN_") and k != "UWARM_KEY_FILE"}
    r = subprocess.run([sys.executable, "-m", "uwarm_hil.cli", "run", "--lockstep",
                        "--duration", "0.3", "--no-report", "--quiet", "--no-realtime",
                        "--key-file", str(key), "--out", str(out)], env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert f"operator commands: authenticated (key {key}, both nodes)" in r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["operator_key"] == {"controller": str(key), "plant": str(key)}
    for node in ("controller", "plant"):
        assert json.loads((out / f"{node}_summary.json").read_text())["config"]["key_file"] \
            == str(key)
        assert "unauthenticated" not in (out / f"{node}.log").read_text()
