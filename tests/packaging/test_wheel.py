"""The package as a user installs it: a wheel, a fresh venv, its real dependencies (from the
configured index/cache, no --no-deps), run from a folder that is not the source tree."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from uwarm_common.netns import unshare_prefix

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.wheel


def sh(argv: list[str], cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    r = subprocess.run(argv, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, f"{argv}: {r.stdout}\n{r.stderr}"
    return r


def test_wheel_installs_and_runs_from_a_fresh_venv(tmp_path) -> None:
    # build from a clean copy: setuptools builds in the source folder (build/, *.egg-info),
    # and a stale build/lib there could slip removed modules into the wheel
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, symlinks=True, ignore=shutil.ignore_patterns(
        ".git", ".venv", "build", "dist", "runs", "results", "*.egg-info", "__pycache__",
        ".*_cache", ".hypothesis"))
    dist = tmp_path / "dist"
    sh([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(dist), str(src)],
       tmp_path)
    (wheel,) = dist.glob("uwarm_hil-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    for data in ("uwarm_common/data/uwarm.dbc", "uwarm_common/data/controller.example.toml",
                 "uwarm_common/data/plant.example.toml"):
        assert data in names
    assert any(n.endswith("licenses/LICENSE") for n in names)
    assert not any(".egg-info" in n for n in names)
    # the packaged DBC is the repository's, byte for byte
    assert zipfile.ZipFile(wheel).read("uwarm_common/data/uwarm.dbc") == \
        (ROOT / "dbc" / "uwarm.dbc").read_bytes()

    # a venv without its own pip (ensurepip costs 3 s of CPU), installed into by this pip
    # (`--python`: it runs in the new venv's interpreter, with the same index and cache)
    venv = tmp_path / "venv"
    sh([sys.executable, "-m", "venv", "--without-pip", str(venv)], tmp_path)
    pip = [sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python")]
    sh([*pip, "install", "-q", str(wheel)], tmp_path, timeout=600)
    installed = sh([*pip, "list", "--format", "json"], tmp_path).stdout
    have = {p["name"].lower() for p in json.loads(installed)}
    assert not have & {"matplotlib", "scipy", "scikit-fuzzy", "networkx"}  # extras only

    work = tmp_path / "elsewhere"
    work.mkdir()
    where = sh([str(venv / "bin" / "python"), "-c",
                "import uwarm_common.codec as c; print(c.DBC_PATH)"], work).stdout
    assert str(venv) in where  # the installed copy, not the source tree
    load = sh([str(venv / "bin" / "uwarm-hil"), "busload"], work).stdout
    assert "1000 kbit" in load and "27.0%" in load
    for script in ("uwarm-hil", "uwarm-plant", "uwarm-controller"):
        assert "0.1.0" in sh([str(venv / "bin" / script), "--version"], work).stdout
    if unshare_prefix() is None:
        pytest.skip("no isolated namespace here for the lockstep run")
    r = sh([str(venv / "bin" / "uwarm-hil"), "run", "--lockstep", "--duration", "1",
            "--out", str(work / "run"), "--quiet"], work)
    summary = json.loads((work / "run" / "summary.json").read_text())
    assert summary["ok"], summary["problems"]
    assert summary["bus"]["interface"] == "udp_multicast"
    assert summary["frames_on_bus"]["TORQUE_COMMAND"] >= 1000
    assert "ok" in r.stdout.splitlines()
