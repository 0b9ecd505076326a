"""Nothing lost on a full disk (issue 27, finding 7): a node that cannot write its CSVs still
writes its summary and says why, saving never raises, no ``*.tmp`` is left; events carry
real time stamps and a refusal flood cannot push the state changes out of the log."""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from controller.config import ControllerConfig
from controller.supervisor import REFUSAL_EVENTS_KEPT, Supervisor
from plant_emulator.node import PlantNodeConfig
from tests.small_disk import run_on_small_disk
from uwarm_common import runlog
from uwarm_common.protocol import OpCommand, Refusal
from uwarm_common.runlog import (
    PARTIAL_SUFFIX,
    ROOM_PREFIX,
    SUMMARY_ROOM_BYTES,
    RecordLog,
    recover_partial,
    remove_stale_rooms,
    save_outputs,
)
from uwarm_hil.simulation import inprocess


@dataclass(slots=True)
class Row:
    a: float = 0.0
    b: float = 0.0


def _disk_full_after_some_bytes(monkeypatch) -> list[Path]:
    """np.savetxt that writes a little of its file, then fails as a full disk does."""
    started: list[Path] = []

    def savetxt(path, *_args, **_kwargs) -> None:
        started.append(Path(path))
        Path(path).write_text("a,b\n1,")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(runlog.np, "savetxt", savetxt)
    return started


def test_a_csv_the_disk_refuses_keeps_its_rows_and_the_summary_says_why(tmp_path, monkeypatch,
                                                                         capsys) -> None:
    log = RecordLog(("a", "b"), tmp_path / f"x{PARTIAL_SUFFIX}", chunk_rows=64)
    row = Row()
    for k in range(100):
        row.a, row.b = k, -k
        log.append(row)
    started = _disk_full_after_some_bytes(monkeypatch)
    errors = save_outputs(tmp_path, {"x": log}, "x_summary.json", lambda: {"rows": log.rows})
    assert started == [tmp_path / "x.csv.tmp"]
    assert errors == [f"x.csv not written (disk full); its 100 rows stay in x{PARTIAL_SUFFIX}"]
    summary = json.loads((tmp_path / "x_summary.json").read_text())
    assert summary == {"rows": 100, "save_errors": errors}
    assert not list(tmp_path.glob("*.tmp")) and not (tmp_path / "x.csv").exists()
    err = capsys.readouterr().err
    assert err.strip() == f"error: {errors[0]}" and "Traceback" not in err
    monkeypatch.undo()  # the disk has room again: the rows are all there
    out = recover_partial(tmp_path / f"x{PARTIAL_SUFFIX}")
    assert out is not None
    table = np.loadtxt(out, delimiter=",", skiprows=1)
    assert table.shape == (100, 2) and table[99].tolist() == [99.0, -99.0]


def test_a_summary_the_disk_refuses_goes_to_stderr_whole(tmp_path, monkeypatch, capsys) -> None:
    def full(path, _data) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(runlog, "write_json", full)
    errors = save_outputs(tmp_path, {}, "n_summary.json", lambda: {"final_state": "READY"})
    assert errors == ["n_summary.json not written (disk full); it follows on stderr"]
    lines = capsys.readouterr().err.strip().splitlines()
    assert json.loads(lines[0]) == {"final_state": "READY", "save_errors": []}
    assert lines[1] == f"error: {errors[0]}"


def test_a_summary_that_cannot_be_made_is_still_a_summary(tmp_path) -> None:
    def broken() -> dict:
        raise ZeroDivisionError("x")

    errors = save_outputs(tmp_path, {}, "n_summary.json", broken)
    data = json.loads((tmp_path / "n_summary.json").read_text())
    assert data["summary_error"] == "ZeroDivisionError: x" and data["save_errors"] == errors


def test_room_for_the_summary_is_kept_until_it_is_saved(tmp_path) -> None:
    log = RecordLog(("a", "b"), tmp_path / f"x{PARTIAL_SUFFIX}")
    room = tmp_path / f"{ROOM_PREFIX}{os.getpid()}"
    assert room.stat().st_blocks * 512 >= SUMMARY_ROOM_BYTES  # allocated, not sparse
    save_outputs(tmp_path, {"x": log}, "x_summary.json", dict)
    assert not room.exists() and (tmp_path / "x.csv").exists()
    # a killed node's room: removed by whoever summarises the run
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True).stdout.strip()
    (tmp_path / f"{ROOM_PREFIX}{dead}").write_bytes(b"\0" * 10)
    remove_stale_rooms(tmp_path)
    assert not list(tmp_path.glob(f"{ROOM_PREFIX}*"))


def test_both_nodes_save_without_raising_on_a_full_disk(tmp_path, monkeypatch, capsys) -> None:
    cnode, pnode = inprocess.run_lockstep_virtual(ControllerConfig(), PlantNodeConfig(), 0.2)
    _disk_full_after_some_bytes(monkeypatch)
    cnode.save(tmp_path)
    pnode.save(tmp_path)
    for role, logs in (("controller", ("controller_timing", "controller_trace",
                                       "controller_torque_tx")),
                       ("plant", tuple(pnode.logs.file_logs))):
        summary = json.loads((tmp_path / f"{role}_summary.json").read_text())
        assert summary["save_errors"] == [f"{stem}.csv not written (disk full)"
                                          for stem in logs]
    assert not list(tmp_path.glob("*.tmp")) and not list(tmp_path.glob("*.csv"))
    assert "Traceback" not in capsys.readouterr().err


def test_events_carry_the_time_they_happened() -> None:
    cnode, _ = inprocess.run_lockstep_virtual(ControllerConfig(), PlantNodeConfig(), 0.1)
    events = cnode.sup.events
    assert [e["event"] for e in events[:2]] == ["state -> READY", "state -> ACTIVE"]
    assert all(e["t_ns"] > 0 for e in events), events
    stamps = [e["t_ns"] for e in events]
    assert stamps == sorted(stamps)


def test_a_refusal_flood_cannot_push_state_changes_out_of_the_log() -> None:
    sup = Supervisor()
    for k in range(5000):
        sup.now = k + 1
        sup.command(OpCommand.RESET, 0, True)  # INIT: refused, every time
    for state in range(3):
        sup.now = 10_000 + state
        sup.observe(True, True, False, False) if state == 0 else sup.command(
            (OpCommand.ENABLE, OpCommand.ESTOP)[state - 1], 0, True)
    changes = [e["event"] for e in sup.events if e["event"].startswith("state")]
    assert changes == ["state -> READY", "state -> ACTIVE", "state -> ESTOP"]
    assert sup.refusals[Refusal.STATE_FORBIDS] == 5000  # every refusal counted
    assert sup.events_not_logged == {"state": 0, "refusal": 5000 - REFUSAL_EVENTS_KEPT}


FULL_DISK_PAIR = """
import json, sys, uuid
from pathlib import Path
from controller.config import ControllerConfig
from controller.node import ControllerNode
from plant_emulator.node import PlantNode, PlantNodeConfig
from plant_emulator.lockstep import LockstepFace
from uwarm_common.bus import open_bus
from uwarm_common.codec import load_codec
from uwarm_hil.simulation.inprocess import NO_RT

run = Path(sys.argv[1]) / "run"
codec = load_codec()
channel = uuid.uuid4().hex
ctrl = ControllerConfig(lockstep=True, enable_on_start=True, realtime=NO_RT)
plant = PlantNodeConfig(lockstep=True, duration_s=60.0, realtime=NO_RT)
cnode = ControllerNode(ctrl, open_bus(interface="virtual", channel=channel), codec, run_dir=run)
pnode = PlantNode(plant, open_bus(interface="virtual", channel=channel), codec, run_dir=run)
face = LockstepFace(pnode)
face.begin()
cnode.begin()
while pnode.runner.lockstep_poll(face, 0.0) and cnode.runner.running:
    cnode.runner.lockstep_poll(cnode, 0.0)
cnode.shutdown_output()
cnode.save(run)
pnode.save(run)
print("saved", pnode.plant.steps)
"""


def test_a_real_full_disk_loses_no_summary(tmp_path) -> None:
    """A 3 MB tmpfs (root, a private mount namespace): the logs fill it within seconds; both
    nodes stop, cannot write their CSVs, and still write their summaries saying why."""
    if os.geteuid() != 0:
        pytest.skip("needs root for a private tmpfs")
    r = run_on_small_disk(tmp_path, FULL_DISK_PAIR, "3m",
                          then=f"cp -r {tmp_path}/small/run {tmp_path}/copy")
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    copy = tmp_path / "copy"
    summaries = {role: json.loads((copy / f"{role}_summary.json").read_text())
                 for role in ("controller", "plant")}
    # the node whose log could not grow stopped (zero torque first), saying so ...
    assert any("disk full" in (s["log_error"] or "") for s in summaries.values()), summaries
    # ... and the CSVs the full disk refused are named, with where their rows are
    errors = [e for s in summaries.values() for e in s["save_errors"]]
    assert errors and all("disk full" in e and "rows stay in" in e for e in errors), errors
    assert not list(copy.glob("*.tmp")) and not list(copy.glob(f"{ROOM_PREFIX}*"))
    for partial in copy.glob(f"*{PARTIAL_SUFFIX}"):  # on a disk with room: every row back
        out = recover_partial(partial)
        assert out is not None and len(out.read_text().splitlines()) > 4000
    lines = [line for line in r.stderr.splitlines() if line.startswith("error: ")]
    assert lines and all("disk full" in line for line in lines)


def test_the_survivor_writes_the_summary_the_inner_launcher_could_not(tmp_path, capsys) -> None:
    from uwarm_hil.launch.survivor import write_if_missing

    run = tmp_path / "run"
    run.mkdir()
    (run / "controller_summary.json").write_text(json.dumps(
        {"final_state": "READY", "fault": "NONE", "stop_reason": "stopped by signal",
         "cycles": 1234, "save_errors": [], "events": []}))
    log = RecordLog(("a", "b"), run / f"plant_trace{PARTIAL_SUFFIX}")  # a plant killed
    log.append(Row(1.0, 2.0))
    log.close()
    (run / "bus.log.tmp").write_text("cut short")
    written = write_if_missing(run, 137, started=0.0)
    assert written
    s = json.loads((run / "summary.json").read_text())
    assert s["ok"] is False and s["launcher_exit"] == 137
    assert "killed by SIGKILL, exit 137" in s["problems"][0]
    assert "plant_trace.csv: a node did not save its log (recovered from " \
           f"plant_trace{PARTIAL_SUFFIX})" in s["problems"]
    assert "no plant_summary.json (see plant.log)" in s["problems"]
    assert s["nodes"]["controller"]["cycles"] == 1234
    assert (run / "plant_trace.csv").exists() and not list(run.glob("*.tmp"))
    assert "summary.json written from the nodes' summaries" in capsys.readouterr().err
    # a summary the inner launcher wrote itself is left alone
    assert not write_if_missing(run, 0, started=0.0)
