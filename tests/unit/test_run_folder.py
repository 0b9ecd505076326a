"""`uwarm-hil run`'s default run folder: a new one per run, even for runs started in the
same millisecond, and never one that exists already (issue 26)."""

from __future__ import annotations

import argparse
import datetime as dt
import os

import pytest

from uwarm_hil.launch import bus_policy
from uwarm_hil.launch import folder as run

INSTANT = dt.datetime(2026, 12, 20, 12, 0, 0, 123000)


class FrozenClock:
    """Every run starts at the same instant."""

    @staticmethod
    def now() -> dt.datetime:
        return INSTANT


def _args(**changes: object) -> argparse.Namespace:
    return argparse.Namespace(**{"out": None, "lockstep": True, "law": "smc", **changes})


def test_runs_started_at_the_same_instant_get_different_folders(monkeypatch, tmp_path) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(run.dt, "datetime", FrozenClock)
    names = {run.run_dir_path(_args()) for _ in range(50)}
    assert len(names) == 50
    for name in names:
        assert name.parent == tmp_path / "runs"
        assert name.name.startswith("20261220-120000-smc-lockstep-")
        assert f"-{os.getpid()}-" in name.name  # another process's run differs here


def test_a_default_folder_that_exists_is_never_reused(tmp_path) -> None:
    folder = tmp_path / "runs" / "taken"
    folder.mkdir(parents=True)
    (folder / "summary.json").write_text("{}")
    with pytest.raises(bus_policy.Refused, match="already exists"):
        run.prepare_run_dir(folder, fresh=True)
    run.prepare_run_dir(folder, fresh=False)  # --out: the user named it, it is theirs
    assert (folder / "summary.json").read_text() == "{}"


def test_the_default_folder_is_made_with_its_parent(tmp_path) -> None:
    folder = tmp_path / "runs" / "new"
    run.prepare_run_dir(folder, fresh=True)
    assert folder.is_dir() and not list(folder.iterdir())


def test_two_runs_started_together_write_two_folders(tmp_path) -> None:
    """As a user types it: two `uwarm-hil run` at once in one folder (each on its own
    isolated loopback bus), each with its own complete run folder."""
    import json
    import subprocess
    import sys

    from uwarm_common.netns import unshare_prefix

    if unshare_prefix() is None:
        pytest.skip("cannot create an isolated network namespace for the demo bus")
    argv = [sys.executable, "-m", "uwarm_hil.cli", "run", "--lockstep", "--duration", "0.3",
            "--no-report", "--quiet", "--no-realtime"]
    env = {k: v for k, v in os.environ.items() if not k.startswith("CAN_")}
    procs = [subprocess.Popen(argv, cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True) for _ in range(2)]
    outputs = [p.communicate(timeout=300)[0] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [o[-1500:] for o in outputs]
    folders = sorted((tmp_path / "runs").iterdir())
    assert len(folders) == 2, outputs
    # each folder names its own run's pid (sorted by name they are in time order, which
    # under load need not be the pids' order: the two starts may straddle a second)
    assert sorted(int(f.name.split("-")[-2]) for f in folders) == sorted(p.pid for p in procs)
    for folder in folders:
        summary = json.loads((folder / "summary.json").read_text())
        assert summary["run_dir"] == str(folder) and summary["controller"]["cycles"] > 0


@pytest.mark.parametrize("changes, kind", [
    ({}, "smc-lockstep"),
    ({"profile": "cia402", "lockstep": False}, "smc-cia402-realtime"),
    ({"profile": "dbc", "fd": True}, "smc-fd-lockstep"),
    ({"profile": "dbc", "secured_classic": True}, "smc-secured-classic-lockstep"),
])
def test_the_default_folder_names_the_profile(monkeypatch, tmp_path, changes, kind) -> None:
    """Issue 26: a CiA 402 run's folder did not say it was one."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(run.dt, "datetime", FrozenClock)
    assert run.run_dir_path(_args(**changes)).name.startswith(f"20261220-120000-{kind}-")
