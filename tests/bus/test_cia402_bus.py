"""The CiA 402 profile across two real processes on the isolated loopback bus."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import cantools
import numpy as np
import pytest

from controller.config import ControllerConfig
from controller.core import ControllerCore
from controller.laws import LawParams
from plant_emulator.physics.arm import Plant, PlantConfig
from uwarm_common.cia402_pdo import PDO_DBC_PATH
from uwarm_hil.launch.cause import explain
from uwarm_hil.simulation.closed_loop import simulate
from uwarm_hil.simulation.metrics import tracking_metrics

from .host_gate import HOST_FAULT_NAMES, needs_realtime, on_a_realtime_host

PY = sys.executable
SCENARIO = str(Path(__file__).with_name("scenario_cia402.py"))
pytestmark = pytest.mark.netns
LINE = re.compile(r"\((\d+\.\d+)\) \S+ ([0-9A-Fa-f]{3})#([0-9A-Fa-f]*)")
QUANTUM = 0.02  # N m per per-mille: the EDS's rated torque 0x6076 = 20000 mN m
COUNTS_PER_REV = 1048576  # the EDS's 0x608F


def _frames(path: Path) -> list[tuple[float, int, bytes]]:
    out = []
    for line in path.read_text().splitlines():
        m = LINE.search(line)
        if m:
            out.append((float(m.group(1)), int(m.group(2), 16), bytes.fromhex(m.group(3))))
    return out


def _run(isolated, out: Path, *flags: str, duration: float = 2.0) -> dict:
    # a wide start-up timeout: the SDO set-up took over 60 s on a machine loaded by other
    # real-time runs (the tests are about what follows)
    r = isolated([PY, "-m", "uwarm_hil.cli", "run", "--profile", "cia402", "-i",
                  "udp_multicast", "--duration", str(duration), "--out", str(out), "--quiet",
                  "--startup-timeout", "600", *flags], timeout=1200)
    if "--lockstep" not in flags:  # in real time: ok needs the host (host_gate)
        summary = json.loads((out / "summary.json").read_text())
        assert (r.returncode == 0) == bool(summary["ok"]), r.stdout + r.stderr
        needs_realtime(r.returncode == 0, r.stdout + r.stderr)
    assert r.returncode == 0, r.stdout + r.stderr
    return dict(json.loads((out / "summary.json").read_text()))


def _scenario(isolated, out: Path, ctrl_s: float, plant_s: float, *extra: str) -> None:
    r = isolated([PY, SCENARIO, str(out), str(ctrl_s), str(plant_s), *extra], timeout=240)
    assert r.returncode == 0, r.stderr
    rc = json.loads(r.stdout.strip().splitlines()[-1])
    assert rc["plant_rc"] == 0, (out / "plant.log").read_text()


def _trace(run: Path, name: str = "plant_trace.csv") -> np.ndarray:
    return np.loadtxt(run / name, delimiter=",", skiprows=1, ndmin=2)


def _quantised_reference(steps: int) -> np.ndarray:
    """The lockstep data path without a bus, written out here: encoder counts -> law ->
    torque rounded to whole per-mille of 20 N m (clamped to 3000 per mille = 60 N m) ->
    one period of the plant.  Rows: q1, q2, qd1, qd2, tau1, tau2 per step."""
    cfg = ControllerConfig(law=LawParams(law="sm_pidfc_exp"))
    core = ControllerCore(cfg.law, cfg.nominal, cfg.trajectory, cfg.period, COUNTS_PER_REV,
                          cfg.velocity_bandwidth_hz)
    plant = Plant(PlantConfig(model="cylinder"), COUNTS_PER_REV)
    rows = np.zeros((steps, 6))
    for k in range(steps):
        c1, c2 = plant.encoder_counts()
        tau = core.from_counts(k * cfg.period, c1, c2)
        applied = [max(-3000, min(3000, round(t / QUANTUM))) * QUANTUM for t in tau[:2]]
        rows[k] = (*plant.x, *applied)
        plant.advance(applied[0], applied[1])
    return rows


def test_lockstep_is_repeatable_and_tracks_like_the_dbc_profile(isolated, tmp_path) -> None:
    sa = _run(isolated, tmp_path / "a", "--lockstep", "--no-realtime")
    _run(isolated, tmp_path / "b", "--lockstep", "--no-realtime")
    a, b = _trace(tmp_path / "a"), _trace(tmp_path / "b")
    assert a.shape == (2000, 13)
    events = [json.loads((tmp_path / r / "controller_summary.json").read_text())["events"]
              for r in "ab"]
    # t .. torques, bit for bit, run to run
    assert np.array_equal(a[:, :8], b[:, :8]), events
    # every applied torque is a whole number of the drive's per-mille
    assert np.abs(a[:, 6:8] / QUANTUM - np.round(a[:, 6:8] / QUANTUM)).max() < 1e-6
    ref = _quantised_reference(len(a))
    q_err = np.abs(a[:, 2:4] - ref[:, 0:2]).max()
    tau_err = np.abs(a[:, 6:8] - ref[:, 4:6]).max()
    # the HIL run is the quantised closed loop (float rounding of the unit conversion aside)
    assert q_err < 2 * math.pi / COUNTS_PER_REV, q_err
    assert tau_err <= QUANTUM + 1e-9, tau_err
    # ... and tracks as the DBC profile does, to within what the coarser torque unit costs
    dbc = simulate(ControllerConfig(law=LawParams(law="sm_pidfc_exp")),
                   PlantConfig(model="cylinder"), 2.0, measurement="encoder")
    err_cia = sa["tracking"]["percent_tracking_error"]
    t = dbc.col("t")
    err_dbc = tracking_metrics(t, dbc.trace[:, 1:3], dbc.trace[:, 5:7], dbc.trace[:, 7:9],
                               1e-3)["percent_tracking_error"]
    q_gap = np.abs(a[:, 2:4] - dbc.trace[:, 1:3]).max()
    print(f"\ncia402 lockstep: tracking error {err_cia:.4f} % (DBC profile {err_dbc:.4f} %), "
          f"max |q - q_dbc| {q_gap * 1e3:.3f} mrad, vs quantised reference: q {q_err:.2e} rad, "
          f"tau {tau_err:.3f} N m")
    assert abs(err_cia - err_dbc) < 0.1 * err_dbc
    assert q_gap < 2e-3
    assert sa["controller"]["frames"]["rejected"] == {k: 0 for k in
                                                      sa["controller"]["frames"]["rejected"]}
    # `uwarm-hil replay` rebuilds the run from the bus log alone (PDOs decoded with the PDO
    # DBC), as in the DBC profile: the commanded torques are the applied ones, the angles
    # each torque answered are the plant's at that step (within one count), and a re-run of
    # the law on them gives the recorded torques to half a per-mille
    from uwarm_hil.replay.log import first_responses, read_log, rerun, run_config

    rep = read_log(tmp_path / "a" / "bus.log")
    assert rep.rejected == {} and rep.counter_modulus == 240
    cmd = first_responses(rep)
    cmd = cmd[cmd[:, 5] > 0.5][: len(a)]
    assert np.array_equal(cmd[:, 3:5], a[:, 6:8])
    used = rep.feedback[cmd[:, 7].astype(int)]
    assert np.abs(used[:, 4:6] - a[:, 2:4]).max() <= 2 * math.pi / COUNTS_PER_REV
    again = rerun(rep, run_config(tmp_path / "a" / "bus.log"))[: len(a)]
    assert np.abs(again - a[:, 6:8]).max() <= QUANTUM / 2 + 1e-9
    cli = subprocess.run([PY, "-m", "uwarm_hil.cli", "replay", str(tmp_path / "a" / "bus.log"),
                          "--rerun", "--out", str(tmp_path / "replay")], capture_output=True,
                         text=True, timeout=120)
    assert cli.returncode == 0, cli.stderr
    replayed = json.loads((tmp_path / "replay" / "replay.json").read_text())
    assert replayed["rerun"]["steps"] >= len(a) and replayed["rejected"] == {}
    assert replayed["rerun"]["max_abs_diff_nm"] <= QUANTUM / 2 + 1e-9


def test_realtime_run_ends_disabled_and_cantools_reads_the_log(isolated, tmp_path) -> None:
    on_a_realtime_host(lambda out: _realtime_run(isolated, out), tmp_path)


def _realtime_run(isolated, out: Path) -> None:
    s = _run(isolated, out, duration=1.5)
    c, p = s["controller"], s["plant"]
    assert c["final_state"] == "READY" and c["fault"] == "NONE"
    needs_realtime(c["frames"]["encoder_accepted"] > 1000
                   and p["encoder_to_torque_latency_us"]["n"] > 500,
                   f"{c['frames']['encoder_accepted']} feedback frames in 1.5 s")
    # real time on a shared VM: a loose bound (lockstep above checks the tracking exactly)
    assert s["tracking"]["percent_tracking_error"] < 10.0
    plant = json.loads((out / "plant_summary.json").read_text())
    assert plant["drive_states"] == ["SWITCH_ON_DISABLED", "SWITCH_ON_DISABLED"]
    db = cantools.database.load_file(str(PDO_DBC_PATH))
    frames = _frames(out / "bus.log")
    for joint in (1, 2):
        rpdo = [d for _, fid, d in frames if fid == 0x200 + joint]
        assert len(rpdo) > 500  # the launcher's logger may miss some on a loaded machine
        last = db.decode_message(0x200 + joint, rpdo[-1])
        # the drives' own record (above) says where they ended; the log's last frame is
        # DISABLE's switched-on, or the controller's quick stop / disable voltage after it
        assert last[f"J{joint}_Controlword"] in (0x0007, 0x0002, 0x0000)
        assert last[f"J{joint}_TargetTorque"] == 0
    dec = subprocess.run([PY, "-m", "cantools", "decode", str(PDO_DBC_PATH)],
                         input=(out / "bus.log").read_text(), capture_output=True, text=True)
    assert dec.returncode == 0
    for name in ("SYNC(", "RPDO1_J1(", "TPDO1_J2(", "TPDO2_J1(", "HEARTBEAT_J2("):
        assert name in dec.stdout
    print(f"\ncia402 real time: tracking {s['tracking']['percent_tracking_error']:.3f} %, "
          f"feedback age p50 {c['timing_us']['feedback_age']['p50']:.0f} us, "
          f"SYNC -> RPDO p50 {p['encoder_to_torque_latency_us']['p50']:.0f} us")


def _statuswords(frames, fid: int, after: float) -> list[int]:
    return [int.from_bytes(d[:2], "little") for t, f, d in frames if f == fid and t > after]


def test_a_cia402_run_names_its_profile_and_shows_the_drives_live(isolated, tmp_path) -> None:
    """Issue 26, as a user types it: the default run folder says cia402, the live line shows
    SYNCs and both drives (it stayed blank the whole run), the frame counts name the PDOs
    (0x201/0x202 were counted as CONTROLLER_SURFACE and PLANT_STATUS)."""
    r = isolated([PY, "-m", "uwarm_hil.cli", "run", "--profile", "cia402", "--lockstep",
                  "--duration", "1", "--no-report", "--startup-timeout", "600",
                  "--no-realtime", "-i", "udp_multicast"], timeout=1200, cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    (folder,) = (tmp_path / "runs").iterdir()
    assert "-sm_pidfc_exp-cia402-lockstep-" in folder.name
    live = [line for line in r.stderr.splitlines() if " SYNC " in line]
    assert live and "drive 1 on" in live[-1] and "drive 2 on" in live[-1], r.stderr
    counts = json.loads((folder / "summary.json").read_text())["frames_on_bus"]
    assert counts["RPDO1_J1"] > 900 and counts["TPDO1_J2"] > 900 and counts["SYNC"] > 900
    assert "PLANT_STATUS" not in counts and "CONTROLLER_SURFACE" not in counts, counts


def test_emcy_faults_the_controller_and_the_other_drive_quick_stops(isolated,
                                                                    tmp_path) -> None:
    out = tmp_path / "emcy"
    _scenario(isolated, out, 1.5, 5.0, "--lockstep", "--drive-fault-at", "1.0")
    c = json.loads((out / "controller_summary.json").read_text())
    assert c["final_state"] == "FAULT" and c["fault"] == "PLANT_FAULT"
    assert c["frames"]["emcy"][0]["node"] == 2 and c["frames"]["emcy"][0]["code"] == "0x5000"
    # the run's cause line names the drive and why (issue 26: it said PLANT_FAULT alone)
    plant = json.loads((out / "plant_summary.json").read_text())
    cause, host = explain(c, plant)
    print(f"\ncause: {cause}")
    assert "PLANT_FAULT" in cause and not host
    assert "drive node 2 (joint 2): EMCY 0x5000 (device hardware) at t = " in cause
    frames = _frames(out / "bus.log")
    t_emcy = next(t for t, fid, d in frames if fid == 0x082)
    cw1 = [int.from_bytes(d[:2], "little") for t, f, d in frames if f == 0x201 and t >= t_emcy]
    changed = [w for w in cw1 if w != 0x000F]
    assert changed[:1] == [0x0002], changed[:5]  # quick stop first ...
    assert 0x0000 in changed  # ... then disable voltage
    sw1 = [w & 0x6F for w in _statuswords(frames, 0x181, t_emcy)]
    qs = sw1.index(0x07)  # QUICK_STOP_ACTIVE
    assert any(w & 0x4F == 0x40 for w in sw1[qs:])  # then SWITCH_ON_DISABLED
    assert any(w & 0x4F == 0x08 for w in _statuswords(frames, 0x182, t_emcy))  # drive 2: FAULT
    trace = _trace(out)
    late = trace[trace[:, 0] >= 1.0 + 0.005]
    assert len(late) > 100 and not np.any(late[:, 6:8])  # both torques zero after the stop
    ctrl = _trace(out, "controller_trace.csv")
    print(f"\nEMCY at plant t = 1.000 s: controller's last law step at t = {ctrl[-1, 0]:.3f} s; "
          f"drive 1 controlwords after EMCY {[hex(w) for w in changed[:3]]}")
    assert ctrl[-1, 0] <= 1.0 + 0.003


def test_heartbeat_loss_faults_the_controller(isolated, tmp_path) -> None:
    """Drive 2's heartbeat stops, its PDOs go on: only the heartbeat consumer can notice.
    Heartbeat 200 ms (consumer 600 ms), a 1 s feedback timeout (the cap) and a 1 s drive
    watchdog keep
    this machine's stalls (up to ~0.4 s measured under load) from faulting the pair first."""
    on_a_realtime_host(lambda out: _heartbeat_loss(isolated, out), tmp_path)


def _heartbeat_loss(isolated, out: Path) -> None:
    _scenario(isolated, out, 3.0, 0.0, "--heartbeat-stop-at", "1.0", "--watchdog-ms", "1000",
              "--ctrl", "--heartbeat-ms", "200", "--feedback-timeout", "1000")
    c = json.loads((out / "controller_summary.json").read_text())
    assert c["final_state"] == "FAULT", c["events"]
    # a host that cannot keep real time stops the pair on a timing or motion limit first
    needs_realtime(c["fault"] not in HOST_FAULT_NAMES - {"FEEDBACK_STALE"},
                   f"the pair stopped on {c['fault']} before the heartbeat was lost")
    assert c["fault"] == "FEEDBACK_STALE", c["events"]
    lost = c["frames"]["heartbeat_lost"]
    assert lost["node2"] >= 1 and lost["node1"] == 0, lost
    frames = _frames(out / "bus.log")
    t_last = max(t for t, fid, _ in frames if fid == 0x702)
    cw = [(t, int.from_bytes(d[:2], "little")) for t, fid, d in frames if fid == 0x201]
    t_on = next(t for t, w in cw if w == 0x000F)
    t_off = next(t for t, w in cw if t > t_on and w != 0x000F)
    assert next(w for t, w in cw if t > t_on and w != 0x000F) == 0x0002  # quick stop
    print(f"\nheartbeat of node 2 last seen, quick stop {1e3 * (t_off - t_last):.0f} ms later "
          "(consumer time 600 ms)")
    assert t_off - t_last >= 0.6  # never before the consumer time


def test_operator_enable_estop_reset_enable(isolated, tmp_path) -> None:
    on_a_realtime_host(lambda _: _operator_enable_estop_reset_enable(isolated), tmp_path)


def _operator_enable_estop_reset_enable(isolated) -> None:
    r = isolated([PY, str(Path(__file__).with_name("scenario_cia402_operator.py"))],
                 timeout=240)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    print(f"\noperator scenario: {out}")
    # a host that cannot keep real time stops the pair on a timing limit (seen: PLANT_LAGGING
    # with 42 % of the controller's cycles missed) before the last ENABLE can act
    needs_realtime(out["reenable"]["done"] or out["controller_fault"] not in HOST_FAULT_NAMES,
                   f"the controller stopped on {out['controller_fault']}")
    assert out["ready"]["done"] and out["ready"]["controller_ready"]
    # READY: drives walked to SWITCHED_ON, no further
    assert 0x000F not in out["ready"]["controlwords"]
    assert out["enable"]["done"] and out["enable"]["controlwords"][-1] == 0x000F
    estop = out["estop"]
    after = [w for w in estop["controlwords"] if w != 0x000F]  # frames already in flight
    # quick stop, then off; the drives take the operator's ESTOP as their own quick-stop
    # input, so the master often sees QUICK_STOP_ACTIVE first and goes straight to off
    assert estop["done"] and after[-1] == 0x0000 and set(after) <= {0x0002, 0x0000}, estop
    assert "QUICK_STOP_ACTIVE" in estop["states"]
    assert 0x000F not in out["enable_in_estop"]["controlwords"]
    assert "OPERATION_ENABLED" not in out["enable_in_estop"]["states"]
    assert out["reset_ready"] and out["reenable"]["done"]
    assert out["reenable"]["controlwords"][-1] == 0x000F  # RESET -> READY walked them back


def test_the_drives_honour_the_operators_estop_on_their_own(isolated, tmp_path) -> None:
    """A master that ignores the operator keeps asking for OPERATION_ENABLED and 2 / -1 N m;
    `uwarm-hil operator estop` from another process stops both drives anyway (quick stop,
    then switch-on disabled, torque zero, latched), `operator reset` lets the master walk
    them back."""
    r = isolated([PY, str(Path(__file__).with_name("scenario_cia402_estop.py")),
                  str(tmp_path / "estop")], timeout=900)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    print(f"\nestop scenario: {out['estop']}")
    assert out["enabled"]["done"] and out["enabled"]["torque"] == [100, -50], out
    estop = out["estop"]
    assert estop["done"] and estop["cli"].startswith("sent estop"), out
    # the master never asks for a quick stop (disable voltage, 0, is its way back up from
    # QUICK_STOP_ACTIVE, after the drives stopped)
    assert 0x0002 not in estop["controlwords"] and 0x000F in estop["controlwords"]
    for states in estop["states"]:
        assert states == ["OPERATION_ENABLED", "QUICK_STOP_ACTIVE", "SWITCH_ON_DISABLED"]
    after = estop["after"]
    assert set(after["first"][:2]) <= {"QUICK_STOP_ACTIVE", "SWITCH_ON_DISABLED"}, after
    assert after["first"][2:] == [0, 0]
    assert after["reports"] > 100 and after["enabled_again"] == 0
    assert after["torques"] == [[0, 0]]
    assert out["reset"]["done"], out
    for states in out["reset"]["states"]:
        assert states[0] == "SWITCH_ON_DISABLED" and states[-1] == "OPERATION_ENABLED"
    assert out["plant"]["estops"] == 1 and out["plant"]["estopped"] is False


OPERATOR_VERDICTS = [  # what `uwarm-hil operator` prints in the DBC profile, step by step
    ("enable", 0, ["ENABLE accepted by the controller", "controller: ACTIVE, law sm_pidfc_exp"]),
    ("estop", 0, ["sent estop", "controller: ESTOP, law sm_pidfc_exp"]),
    ("enable", 1, ["ENABLE refused by the controller: STATE_FORBIDS",
                   "controller: ESTOP, law sm_pidfc_exp"]),
    ("reset", 0, ["RESET accepted by the controller", "RESET accepted by the plant",
                  "controller: READY, law sm_pidfc_exp"]),
    ("enable", 0, ["ENABLE accepted by the controller", "controller: ACTIVE, law sm_pidfc_exp"]),
]


def test_operator_cli_with_a_key_gets_its_verdicts_and_stops_the_drives(isolated,
                                                                        tmp_path) -> None:
    """`uwarm-hil operator enable|estop|enable|reset|enable --key-file` against a cia402
    pair: the controller's and the plant's challenges carry the verdicts, as in the DBC
    profile; the ESTOP leaves both drives stopped with zero torque until the RESET."""
    out = tmp_path / "cli"
    r = isolated([PY, str(Path(__file__).with_name("scenario_operator_cli.py")), str(out),
                  "cia402"], timeout=1800)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert res["ready"], res
    got = [(s["command"], s["rc"], s["lines"]) for s in res["steps"]]
    assert got == OPERATOR_VERDICTS, got
    t_estop, t_reset = res["steps"][1]["t"][0], res["steps"][3]["t"][0]
    frames = _frames(out / "bus.log")
    for fid in (0x181, 0x182):
        tpdo = [(int.from_bytes(d[:2], "little"), int.from_bytes(d[6:8], "little", signed=True))
                for t, f, d in frames if f == fid and t_estop <= t < t_reset]
        stopped = next(i for i, (w, _) in enumerate(tpdo) if w & 0x6F != 0x27)
        after = tpdo[stopped:]
        # QUICK_STOP_ACTIVE first, unless the master's disable voltage ended it before the
        # next TPDO (transition 12 by command) ...
        assert after[0][0] & 0x6F == 0x07 or after[0][0] & 0x4F == 0x40
        assert after[-1][0] & 0x4F == 0x40  # ... SWITCH_ON_DISABLED until the reset
        assert all(w & 0x6F != 0x27 for w, _ in after)  # never enabled again
        assert {tq for _, tq in after} == {0}  # torque actual zero
    plant = json.loads((out / "plant_summary.json").read_text())
    assert plant["estops"] == 1 and plant["operator_authenticated"]
    ctrl = json.loads((out / "controller_summary.json").read_text())
    assert ctrl["frames"]["operator_authenticated"] and ctrl["refusals"] == {
        "STATE_FORBIDS": 1}


def test_corruption_in_lockstep_is_cans_error_frame_and_retransmission(isolated,
                                                                        tmp_path) -> None:
    """A corrupted TPDO is what CAN makes of a bit error: every receiver's CRC check fails
    (an error frame) and the sender retransmits.  In lockstep the run is still the quantised
    closed loop, and the controller saw one error frame per corruption."""
    cfg = tmp_path / "corrupt.toml"
    cfg.write_text("[faults.bus]\ncorrupt_rate = 0.05\nseed = 3\n")
    out = tmp_path / "corrupt"
    _run(isolated, out, "--lockstep", "--no-realtime", "--plant-config", str(cfg),
         duration=1.0)
    plant = json.loads((out / "plant_summary.json").read_text())
    ctrl = json.loads((out / "controller_summary.json").read_text())
    corrupted = plant["faults_injected"]["corrupted"]
    assert "corrupt" in plant["faults_active"] and corrupted > 50  # ~0.05 of ~2200 TPDOs
    assert ctrl["frames"]["error_frames"] == corrupted
    assert ctrl["frames"]["rejected"]["NOT_DATA"] == corrupted
    assert ctrl["final_state"] == "READY" and ctrl["fault"] == "NONE"
    a = _trace(out)
    ref = _quantised_reference(len(a))
    assert np.abs(a[:, 2:4] - ref[:, 0:2]).max() < 2 * math.pi / COUNTS_PER_REV
    assert np.abs(a[:, 6:8] - ref[:, 4:6]).max() <= QUANTUM + 1e-9
    print(f"\ncia402 lockstep, corrupt_rate 0.05: {corrupted} TPDOs corrupted, as many error "
          "frames seen by the controller, tracking unchanged")


def test_frame_faults_on_the_drives_end_in_real_time(isolated, tmp_path) -> None:
    """drop, duplicate, corrupt, reorder and delay on the drives' PDOs in real time: every
    kind is injected and counted, the controller sees the corruptions as error frames, and
    the run ends with both drives disabled (on a loaded machine the pair may fault, which is
    the safe outcome; the lockstep test above checks the exact numbers)."""
    cfg = tmp_path / "faults.toml"
    cfg.write_text("[faults.bus]\ndrop_rate = 0.05\nduplicate_rate = 0.05\ncorrupt_rate = 0.05\n"
                   "reorder_rate = 0.05\ndelay_ms = 0.05\njitter_ms = 0.1\n")
    out = tmp_path / "faults"
    r = isolated([PY, "-m", "uwarm_hil.cli", "run", "--profile", "cia402", "-i",
                  "udp_multicast", "--duration", "3", "--out", str(out), "--quiet",
                  "--startup-timeout", "600", "--plant-config", str(cfg)], timeout=1200)
    # 1: the pair faulted (reason below); 3: the host could not keep it in real time
    assert r.returncode in (0, 1, 3), r.stdout + r.stderr
    plant = json.loads((out / "plant_summary.json").read_text())
    ctrl = json.loads((out / "controller_summary.json").read_text())
    assert plant["faults_active"] == ["drop", "delay", "duplicate", "corrupt", "reorder"]
    injected = plant["faults_injected"]
    for kind in ("tx_dropped", "rx_dropped", "duplicated", "corrupted", "reordered", "delayed"):
        assert injected[kind] > 0, injected
    # each corruption is one error frame; the controller may have stopped before the last
    # few (the replies to its closing SYNCs)
    assert 0 <= injected["corrupted"] - ctrl["frames"]["error_frames"] <= 4, (injected, ctrl[
        "frames"])
    # no drive left enabled (a lost last RPDO, or the plant stopped before the master's last
    # SYNC, leaves one in QUICK_STOP_ACTIVE: no torque either)
    assert set(plant["drive_states"]) <= {"SWITCH_ON_DISABLED", "QUICK_STOP_ACTIVE"}, plant
    assert ctrl["final_state"] in ("READY", "FAULT"), ctrl["events"]
    print(f"\ncia402 real time with frame faults: {injected}; controller "
          f"{ctrl['final_state']} ({ctrl['fault']}), feedback sets "
          f"{ctrl['frames']['encoder_accepted']}, lost {ctrl['frames']['encoder_lost']}, "
          f"partial {ctrl['frames']['partial_feedback']}")
