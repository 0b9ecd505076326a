"""What users do on SocketCAN vcan0 (README "On vcan0"), through the CLIs and the bus only.

Where the kernel has no SocketCAN these skip; CI runs them in a QEMU guest that has it:
``tools/vcan-vm -- .venv/bin/python -m pytest -m vcan``.  Under emulation nothing is
timed: the nodes run in lockstep and every wait is for a frame, a state or a file.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest

from tests.bus.vcan_support import (
    BIN,
    REPO,
    WAIT_S,
    BusWatch,
    Candump,
    Processes,
    drives_off,
    drives_on,
    is_operator,
    is_state,
    read_candump,
    torque,
    write_candump,
)
from uwarm_common.bus import id_filters, open_bus
from uwarm_common.codec import load_codec
from uwarm_common.protocol import OpCommand, State

pytestmark = pytest.mark.vcan
PY = sys.executable
ERROR_FRAMES = 5
CAN_ERR_BUSERROR = 0x080  # linux/can/error.h: bus error (may flood)
UNRELATED_ID, UNRELATED_FRAMES = 0x123, 100  # an ID the DBC does not have


def cli(*argv: str, timeout: float = WAIT_S, **kwargs: Any) -> subprocess.CompletedProcess[str]:
    return subprocess.run(list(argv), capture_output=True, text=True, timeout=timeout,
                          cwd=REPO, **kwargs)


# ----------------------------------------------------------------- tools/setup_vcan.sh
def test_setup_vcan_is_idempotent(vcan0, root) -> None:
    """Run twice on an existing, up vcan0 (as in the guest): both succeed, classic CAN MTU."""
    for _ in range(2):
        r = cli("tools/setup_vcan.sh", vcan0)
        assert r.returncode == 0, r.stdout + r.stderr
    link = cli("ip", "-details", "link", "show", vcan0).stdout
    assert "mtu 16 " in link and "state UNKNOWN" in link and "vcan" in link, link
    assert "UP" in link.split(">")[0], link


# ------------------------------------- plant + controller processes, operator commands
@dataclass
class OperatorSession:
    frames: list[tuple[str, dict[str, float]]]
    marks: dict[str, int]  # index of the first frame after each step
    exit_codes: dict[str, int]
    run_dir: Path


@pytest.fixture(scope="module")
def operator_session(vcan0, tmp_path_factory) -> OperatorSession:
    """uwarm-controller and uwarm-plant on vcan0 in lockstep, driven by uwarm-hil operator
    enable, estop, reset, enable, then Ctrl-C to the controller and to the plant."""
    run_dir = tmp_path_factory.mktemp("operator")
    bus = ["-i", "socketcan", "-c", vcan0]
    common = [*bus, "--lockstep", "--no-realtime", "--run-dir", str(run_dir)]
    marks: dict[str, int] = {}
    exit_codes: dict[str, int] = {}
    with Processes(run_dir) as procs, BusWatch(vcan0, procs) as watch:
        # lockstep runs flat out: niced, so the operator commands get the CPU they need
        procs.start("controller", ["nice", "-n", "10", str(BIN / "uwarm-controller"), *common])
        procs.start("plant", ["nice", "-n", "10", str(BIN / "uwarm-plant"), *common,
                              "--duration", "600"])
        marks["ready"] = watch.wait_for(is_state(State.READY), "READY status")
        for step, command, state in (("enable", OpCommand.ENABLE, State.ACTIVE),
                                     ("estop", OpCommand.ESTOP, State.ESTOP),
                                     ("reset", OpCommand.RESET, State.READY),
                                     ("enable again", OpCommand.ENABLE, State.ACTIVE)):
            start = watch.count()
            r = cli(str(BIN / "uwarm-hil"), "operator", step.split()[0], *bus)
            assert r.returncode == 0, r.stdout + r.stderr
            marks[f"{step} sent"] = sent = watch.wait_for(is_operator(command),
                                                          f"{step} command", start)
            marks[step] = watch.wait_for(is_state(state), f"{state.name} after {step}", sent)
        watch.wait_for(drives_on, "torque with drives on", marks["enable again"])
        # error frames, as a real controller reports bus errors: counted, not fatal
        marks["error frames"] = watch.count()
        for _ in range(ERROR_FRAMES):
            watch.bus.send(can.Message(arbitration_id=CAN_ERR_BUSERROR, is_error_frame=True,
                                       is_extended_id=False, data=bytes(8)))
        watch.wait_for(drives_on, "torque after the error frames", marks["error frames"] + 50)
        # traffic neither node asked for: the kernel's receive filters keep it from them
        marks["unrelated"] = watch.count()
        for i in range(UNRELATED_FRAMES):
            watch.bus.send(can.Message(arbitration_id=UNRELATED_ID, is_extended_id=False,
                                       data=[i & 0xFF]))
        watch.wait_for(drives_on, "torque after the unrelated frames", marks["unrelated"] + 50)
        marks["ctrl-c"] = watch.count()
        exit_codes["controller"] = procs.interrupt("controller")
        watch.mark(0xEE)  # we have read the controller's last frames
        marks["controller stopped"] = watch.count()
        exit_codes["plant"] = procs.interrupt("plant")
        assert watch.undecodable == 0
        frames = list(watch.frames)
    return OperatorSession(frames, marks, exit_codes, run_dir)


def test_operator_enable_on_vcan0_makes_the_controller_active(operator_session) -> None:
    s = operator_session
    before = s.frames[s.marks["ready"]:s.marks["enable sent"]]
    assert any(torque(*f) for f in before)
    assert all(drives_off(*f) for f in before if torque(*f))  # READY: zero torque, drives off
    assert is_state(State.ACTIVE)(*s.frames[s.marks["enable"]])
    after = s.frames[s.marks["enable sent"]:s.marks["estop sent"]]
    assert any(drives_on(*f) for f in after)


def test_operator_estop_on_vcan0_drops_torque_until_reset(operator_session) -> None:
    s = operator_session
    # from the first ESTOP status on (sent after that cycle's torque) until the reset
    after = s.frames[s.marks["estop"]:s.marks["reset sent"]]
    assert is_state(State.ESTOP)(*after[0])
    torques = [f for f in after if torque(*f)]
    assert torques and all(drives_off(*f) for f in torques)
    assert all(not is_state(State.ACTIVE)(*f) for f in after)


def test_operator_reset_on_vcan0_returns_to_ready_and_enable_works_again(
        operator_session) -> None:
    s = operator_session
    assert is_state(State.READY)(*s.frames[s.marks["reset"]])
    assert all(drives_off(*f) for f in s.frames[s.marks["reset"]:s.marks["enable again sent"]]
               if torque(*f))
    assert any(drives_on(*f) for f in s.frames[s.marks["enable again"]:s.marks["ctrl-c"]])


def test_ctrl_c_leaves_zero_torque_with_drives_off(operator_session) -> None:
    s = operator_session
    assert s.exit_codes == {"controller": 0, "plant": 0}
    last = [f for f in s.frames[:s.marks["controller stopped"]] if torque(*f)][-3:]
    assert len(last) == 3 and all(drives_off(*f) for f in last)
    summary = json.loads((s.run_dir / "controller_summary.json").read_text())
    assert summary["cycles"] > 0
    assert (s.run_dir / "plant_summary.json").exists()


def test_error_frames_are_counted_not_fatal(operator_session) -> None:
    """Error frames sent on vcan0 while ACTIVE reach both nodes (python-can's socketcan
    bus subscribes to them): each counts them once and neither faults."""
    s = operator_session
    after = s.frames[s.marks["error frames"]:s.marks["ctrl-c"]]
    assert any(drives_on(*f) for f in after)
    assert not any(is_state(State.FAULT)(*f) for f in after)
    ctrl = json.loads((s.run_dir / "controller_summary.json").read_text())
    plant = json.loads((s.run_dir / "plant_summary.json").read_text())
    assert ctrl["frames"]["error_frames"] == ERROR_FRAMES
    assert plant["error_frames"] == ERROR_FRAMES
    assert not any(e["state"] == "FAULT" for e in ctrl["events"]), ctrl["events"]


def test_kernel_filters_keep_unrelated_frames_from_the_nodes(operator_session) -> None:
    """Each node asked the kernel for the IDs it acts on: the frames of an ID nobody uses
    sent while ACTIVE never reached them (without the filters each node counts every one
    of them as UNKNOWN_ID)."""
    s = operator_session
    codec = load_codec()
    ids = {n: codec[n].frame_id for n in ("ENCODER_FEEDBACK", "TORQUE_COMMAND",
                                         "OPERATOR_COMMAND", "PLANT_CHALLENGE",
                                         "CONTROLLER_CHALLENGE", "CONTROLLER_STATUS")}
    ctrl = json.loads((s.run_dir / "controller_summary.json").read_text())["frames"]
    plant = json.loads((s.run_dir / "plant_summary.json").read_text())
    assert ctrl["kernel_filters"] == sorted(ids[n] for n in (
        "ENCODER_FEEDBACK", "OPERATOR_COMMAND", "PLANT_CHALLENGE", "TORQUE_COMMAND"))
    assert plant["kernel_filters"] == sorted(ids[n] for n in (
        "TORQUE_COMMAND", "OPERATOR_COMMAND", "CONTROLLER_CHALLENGE", "CONTROLLER_STATUS",
        "ENCODER_FEEDBACK"))
    assert ctrl["rejected"]["UNKNOWN_ID"] == 0
    assert plant["rejected"]["UNKNOWN_ID"] == 0
    after = s.frames[s.marks["unrelated"]:s.marks["ctrl-c"]]
    assert any(drives_on(*f) for f in after)


# ------------------------------- uwarm-hil run on vcan0 with candump capturing alongside
@dataclass
class AutoRun:
    result: subprocess.CompletedProcess[str]
    run_dir: Path
    candump: Path


def without_bus_config() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if not k.startswith("CAN_")}


@pytest.fixture(scope="module")
def auto_run(vcan0, can_utils, tmp_path_factory) -> AutoRun:
    """`uwarm-hil run --lockstep` with no bus flags (it should take vcan0 by itself), while
    `candump -L vcan0` records the same bus."""
    folder = tmp_path_factory.mktemp("auto")
    with Candump(vcan0, folder / "candump.log", "-L"):
        r = cli(str(BIN / "uwarm-hil"), "run", "--lockstep", "--duration", "0.2", "--out",
                str(folder / "run"), "--quiet", "--no-realtime", "--no-report",
                "--startup-timeout", str(WAIT_S), env=without_bus_config(),
                timeout=3 * WAIT_S)  # three node starts under emulation
    return AutoRun(r, folder / "run", folder / "candump.log")


def test_uwarm_hil_run_takes_vcan0_by_itself(auto_run) -> None:
    assert auto_run.result.returncode == 0, auto_run.result.stdout + auto_run.result.stderr
    assert "isolated" not in auto_run.result.stderr
    summary = json.loads((auto_run.run_dir / "summary.json").read_text())
    assert summary["ok"]
    assert summary["bus"]["interface"] == "socketcan" and summary["bus"]["channel"] == "vcan0"
    assert summary["controller"]["cycles"] >= 200


def test_candump_equals_bus_log_frame_for_frame(auto_run) -> None:
    """Same frames, in the same order per ID, with the same timestamps to the microsecond:
    both are the kernel's receive stamp (two sockets get the one stamp), not times taken in
    Python.  candump prints it truncated to microseconds, python-can rounds its nanoseconds.
    Across IDs the order may differ: two senders on two CPUs deliver to each socket in turn,
    so two sockets can get two simultaneous frames in opposite orders (seen in the guest)."""
    dumped = read_candump(auto_run.candump)
    logged = read_candump(auto_run.run_dir / "bus.log")
    assert len(logged) > 600  # 200 cycles: torque + feedback each, and status frames
    assert len(dumped) == len(logged)
    for frame_id in {f.frame_id for f in logged} | {f.frame_id for f in dumped}:
        a = [f for f in dumped if f.frame_id == frame_id]
        b = [f for f in logged if f.frame_id == frame_id]
        assert [(f.channel, f.data) for f in a] == [(f.channel, f.data) for f in b], \
            hex(frame_id)
        gaps = np.array([float(x.timestamp) - float(y.timestamp)
                         for x, y in zip(a, b, strict=True)])
        assert np.abs(gaps).max() <= 1.5e-6, hex(frame_id)


def test_candump_decodes_with_cantools(auto_run, tmp_path) -> None:
    """`candump -L vcan0 | cantools decode dbc/uwarm.dbc`: every frame readable."""
    frames = read_candump(auto_run.candump)
    capture = write_candump(frames, tmp_path / "nodes.log")  # the nodes' frames, no markers
    with capture.open() as stdin:
        r = subprocess.run([str(BIN / "cantools"), "decode", "--single-line",
                            "dbc/uwarm.dbc"], stdin=stdin, capture_output=True, text=True,
                           timeout=WAIT_S, cwd=REPO)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert len(lines) == len(frames)
    names = {line.split(" :: ")[1].split("(")[0] for line in lines}
    assert {"TORQUE_COMMAND", "ENCODER_FEEDBACK", "CONTROLLER_STATUS", "PLANT_STATUS"} <= names
    assert not any("Unknown" in line for line in lines)
    first_torque = next(line for line in lines if ":: TORQUE_COMMAND(" in line)
    assert "TorqueCmd_Enable:" in first_torque and "N.m" in first_torque


def test_canplayer_replay_of_bus_log_agrees_with_uwarm_hil_replay(vcan0, auto_run,
                                                                  tmp_path) -> None:
    """canplayer puts a recorded bus.log back on vcan0; what candump records from it
    decodes, with `uwarm-hil replay`, to the same joint angles and torques."""
    bus_log = auto_run.run_dir / "bus.log"
    with Candump(vcan0, tmp_path / "replayed.log", "-L"):
        r = cli("canplayer", "-t", "-I", str(bus_log))
        assert r.returncode == 0, r.stdout + r.stderr
    replayed = read_candump(tmp_path / "replayed.log")
    original = read_candump(bus_log)
    assert [(f.frame_id, f.data) for f in replayed] == [(f.frame_id, f.data) for f in original]
    write_candump(replayed, tmp_path / "replayed_nodes.log")
    results = {}
    for name, log in (("original", bus_log), ("replayed", tmp_path / "replayed_nodes.log")):
        out = tmp_path / name
        r = cli(str(BIN / "uwarm-hil"), "replay", str(log), "--out", str(out))
        assert r.returncode == 0, r.stdout + r.stderr
        results[name] = out
    a, b = (json.loads((results[n] / "replay.json").read_text()) for n in results)
    for key in ("frames", "feedback_frames", "torque_frames", "rejected"):
        assert a[key] == b[key], key
    assert a["torque_frames"] > 100 and not a["rejected"]
    for csv in ("replay_feedback.csv", "replay_torque.csv"):
        x, y = (np.genfromtxt(results[n] / csv, delimiter=",", names=True) for n in results)
        keep = [c for c in (x.dtype.names or ()) if c not in ("t", "latency_us")]
        for column in keep:  # times differ (canplayer -t sends at once); values may not
            np.testing.assert_array_equal(x[column], y[column], err_msg=f"{csv}:{column}")


# ------------------------------------------------- what SocketCAN gives, at the socket
def test_receive_timestamps_are_the_kernels(vcan0) -> None:
    """Two sockets get the same stamp for each frame, taken while it was sent."""
    with open_bus(interface="socketcan", channel=vcan0) as tx, \
            open_bus(interface="socketcan", channel=vcan0) as rx1, \
            open_bus(interface="socketcan", channel=vcan0) as rx2:
        for i in range(5):
            before = time.time()
            tx.send(can.Message(arbitration_id=0x123, is_extended_id=False, data=[i]))
            after = time.time()
            a, b = rx1.recv(WAIT_S), rx2.recv(WAIT_S)
            assert a is not None and b is not None and a.data == b.data == bytearray([i])
            assert a.timestamp == b.timestamp  # one kernel stamp, seen by both sockets
            assert before - 1e-6 <= a.timestamp <= after  # microsecond resolution


def test_kernel_receive_filters_wake_a_node_only_for_its_ids(vcan0) -> None:
    """open_bus(can_filters=id_filters(...)): the kernel drops the other IDs before the
    socket, so reading the raw socket yields only the wanted frames."""
    codec = load_codec()
    wanted = codec["ENCODER_FEEDBACK"].frame_id
    with open_bus(interface="socketcan", channel=vcan0) as tx, \
            open_bus(interface="socketcan", channel=vcan0,
                     can_filters=id_filters([wanted])) as rx:
        sock = rx.socket  # type: ignore[attr-defined]
        for frame_id in (codec["TORQUE_COMMAND"].frame_id, 0x7FF, wanted,
                         codec["CONTROLLER_STATUS"].frame_id, wanted):
            tx.send(can.Message(arbitration_id=frame_id, is_extended_id=False,
                                data=[frame_id & 0xFF]))
        got = [rx.recv(WAIT_S) for _ in range(2)]
        assert [m.arbitration_id for m in got if m] == [wanted, wanted]
        sock.setblocking(False)
        with pytest.raises(BlockingIOError):
            sock.recv(16)  # nothing else reached the socket


# ------------------------------------------------------------------ bus round trips
def test_bustest_on_vcan0(vcan0) -> None:
    """vcan loses nothing: with a reply timeout no emulator stall reaches, every frame of
    the two-process exchange is answered."""
    r = cli(PY, "-m", "uwarm_hil.cli", "bustest", "-i", "socketcan", "-c", vcan0, "--count",
            "500", "--timeout-ms", "10000")
    assert r.returncode == 0, r.stderr
    ini = json.loads(r.stdout)["initiator"]
    assert ini["replies"] == 500 and ini["timeouts"] == 0, ini


def test_cia402_lockstep_run_on_vcan0(vcan0, tmp_path) -> None:
    r = subprocess.run([sys.executable, "-m", "uwarm_hil.cli", "run", "--profile", "cia402",
                        "-i", "socketcan", "-c", vcan0, "--duration", "1", "--out",
                        str(tmp_path / "c"), "--quiet", "--lockstep", "--no-realtime",
                        "--no-report",
                        "--startup-timeout", str(WAIT_S)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    summary = json.loads((tmp_path / "c" / "summary.json").read_text())
    assert summary["ok"] and summary["profile"] == "cia402"
    assert summary["controller"]["frames"]["encoder_accepted"] >= 1000
    assert summary["tracking"]["percent_tracking_error"] < 5.0
