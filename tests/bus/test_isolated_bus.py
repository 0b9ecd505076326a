"""Two real processes on the isolated loopback bus (udp_multicast in a private netns)."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import cantools
import numpy as np
import pytest

from controller.config import ControllerConfig
from controller.laws import LawParams
from plant_emulator.physics.arm import PlantConfig
from uwarm_common.codec import DBC_PATH
from uwarm_hil.simulation.closed_loop import simulate

from .host_gate import HOST_FAULT_NAMES, needs_realtime, on_a_realtime_host, scenario_result

PY = sys.executable
pytestmark = pytest.mark.netns


def test_udp_multicast_refused_outside_an_isolated_namespace() -> None:
    from uwarm_common.bus import open_bus
    from uwarm_common.netns import NamespaceError, is_isolated

    if is_isolated():
        pytest.skip("this test process already runs in an isolated namespace")
    with pytest.raises(NamespaceError, match="not just 'lo'"):
        open_bus(interface="udp_multicast")


def test_two_processes_exchange_10000_frames_each_way(isolated) -> None:
    r = isolated([PY, "-m", "uwarm_hil.cli", "bustest", "-i", "udp_multicast", "--count",
                  "10000"])
    assert r.returncode == 0, r.stderr
    result = json.loads(r.stdout)
    ini, res = result["initiator"], result["responder"]
    print(f"\nisolated bus: replies {ini['replies']}/10000, timeouts {ini['timeouts']}, "
          f"one-way latency p50 {ini['one_way_latency_us']['p50']:.0f} us p99 "
          f"{ini['one_way_latency_us']['p99']:.0f} us")
    assert res["received"] + ini["timeouts"] >= 10000 - ini["timeouts"]
    assert ini["replies"] + ini["timeouts"] == 10000  # every frame accounted for
    assert ini["replies"] >= 9990  # loopback: losses are counted, and there are ~none
    assert ini["rejected"] == {} and res["rejected"] == {}
    assert res["lost_by_counter"] == 0 and ini["lost_by_counter"] == 0


def _lockstep_run(isolated, out: Path, duration: float = 2.0) -> Path:
    r = isolated([PY, "-m", "uwarm_hil.cli", "run", "--lockstep", "-i", "udp_multicast",
                  "--duration", str(duration), "--out", str(out), "--quiet", "--no-realtime"])
    assert r.returncode == 0, r.stdout + r.stderr
    return out


def _plant_trace(run: Path) -> np.ndarray:
    return np.loadtxt(run / "plant_trace.csv", delimiter=",", skiprows=1)


def test_lockstep_over_two_processes_is_repeatable_and_equals_the_simulation(
        isolated, tmp_path) -> None:
    a = _plant_trace(_lockstep_run(isolated, tmp_path / "a"))
    b = _plant_trace(_lockstep_run(isolated, tmp_path / "b"))
    assert a.shape == (2000, 13)
    assert np.array_equal(a[:, :8], b[:, :8])  # t .. torques, bit for bit
    ctrl = ControllerConfig(law=LawParams(law="sm_pidfc_exp"))
    sim = simulate(ctrl, PlantConfig(model="cylinder"), 2.0, measurement="encoder")
    assert np.array_equal(a[:, 2:6], sim.trace[:, 1:5])
    assert np.array_equal(a[:, 6:8], sim.trace[:, 7:9])
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert summary["ok"] and summary["tracking"]["percent_tracking_error"] < 2.0
    timing = np.loadtxt(tmp_path / "a" / "controller_timing.csv", delimiter=",", skiprows=1)
    assert len(timing) == summary["controller"]["cycles"]  # one row per cycle
    # the bus log alone rebuilds the run: the commanded torques are the applied ones, the
    # reported angles are the plant's within one encoder count, and a re-run of the law
    # on the recorded feedback gives the recorded torques (to the DBC's half LSB)
    from uwarm_hil.replay.log import first_responses, read_log, rerun, run_config

    rep = read_log(tmp_path / "a" / "bus.log")
    assert rep.rejected == {}
    cmd = first_responses(rep)
    cmd = cmd[cmd[:, 5] > 0.5][: len(a)]
    assert np.array_equal(cmd[:, 3:5], a[:, 6:8])
    fb = rep.feedback[rep.feedback[:, 6] == 0][: len(a)]  # frames after the handshake
    assert np.abs(fb[:, 4:6] - a[:, 2:4]).max() <= 2 * np.pi / rep.counts_per_rev
    again = rerun(rep, run_config(tmp_path / "a" / "bus.log"))[: len(a)]
    assert np.abs(again - a[:, 6:8]).max() <= 0.001 + 1e-9


def test_realtime_run_ends_with_zero_torque_and_cantools_reads_the_log(isolated,
                                                                      tmp_path) -> None:
    """Whatever the host does: the last torque frame is zero, the log reads, the exit code,
    ``ok`` and the cause line agree.  That the run completed ok needs real time."""
    on_a_realtime_host(lambda out: _realtime_run(isolated, out), tmp_path)


def _realtime_run(isolated, out: Path) -> None:
    r = isolated([PY, "-m", "uwarm_hil.cli", "run", "-i", "udp_multicast", "--duration", "1.5",
                  "--out", str(out), "--quiet"])
    summary = json.loads((out / "summary.json").read_text())
    assert (r.returncode == 0) == bool(summary["ok"]), r.stdout + r.stderr
    # the controller was stopped with SIGTERM after the run (or faulted): its last frames
    # are zero torque
    db = cantools.database.load_file(str(DBC_PATH))
    torque = db.get_message_by_name("TORQUE_COMMAND")
    lines = (out / "bus.log").read_text().splitlines()
    pattern = re.compile(rf" {torque.frame_id:03X}#([0-9A-Fa-f]*)")
    frames = [m.group(1) for ln in lines if (m := pattern.search(ln))]
    assert frames
    decoded = torque.decode(bytes.fromhex(frames[-1]))
    assert decoded["TorqueCmd_Enable"] == 0
    assert decoded["TorqueCmd_Joint1"] == 0 and decoded["TorqueCmd_Joint2"] == 0
    # `cantools decode` reads the candump log
    dec = subprocess.run([sys.executable, "-m", "cantools", "decode", str(DBC_PATH)],
                         input="\n".join(lines), capture_output=True, text=True)
    assert dec.returncode == 0
    assert "ENCODER_FEEDBACK(" in dec.stdout and "TORQUE_COMMAND(" in dec.stdout
    for name in ("tracking.png", "timing.png", "controller_timing.csv", "plant_trace.csv"):
        assert (out / name).stat().st_size > 0
    for key in ("wake_lateness", "exec", "update", "feedback_age"):
        assert summary["controller"]["timing_us"][key]["n"] > 0
    if r.returncode != 0:  # a run that did not complete names its cause, with its time
        assert "NOT OK: " in r.stdout, r.stdout
    needs_realtime(r.returncode == 0, r.stdout + r.stderr)
    assert summary["controller"]["final_state"] == "READY"
    needs_realtime(summary["plant"]["encoder_to_torque_latency_us"]["n"] > 500
                   and len(frames) > 1000, f"{len(frames)} torque frames in 1.5 s")


def test_kill_and_restart_either_node(isolated, tmp_path) -> None:
    """SIGKILL the controller: the plant's watchdog zeroes torque within 20 ms, and latches.
    SIGKILL the plant: the controller faults with zero torque.  Restart either: the new
    node's epoch is a change within the other's run, so recovery takes the operator's RESET
    (and, at the plant, a fresh ENABLE: enable 0 after the RESET, then 1); then ACTIVE."""
    on_a_realtime_host(lambda _: _kill_and_restart(isolated), tmp_path)


def _kill_and_restart(isolated) -> None:
    script = Path(__file__).with_name("scenario_kill.py")
    r = isolated([PY, str(script)], timeout=400)
    scenario_result(r)
    out = json.loads(r.stdout.strip().splitlines()[-1])
    print(f"\nkill scenario: {out}")
    # the plant's own log: after the dead controller's last torque frame it tripped after
    # its 20 ms watchdog, never before; after it by at most the period that checks it plus
    # the periods the plant itself was stalled for (counted in its log, printed above).  Bus
    # time (seen by a watcher the same stall stops) is printed and only sanity-checked.
    # Never before its 20 ms; how soon after needs real time (checked last): a plant
    # preempted for a period or two catches up (not counted as skipped), so its periods
    # outrun its clock (CI: 26 periods, 2 skipped)
    periods = out["plant_periods_until_watchdog"]
    assert periods >= 19
    assert 0.019 <= out["plant_watchdog_after_controller_kill_s"] < 1.0
    assert out["restarted_controller_ready"] and out["plant_watchdog_cleared"]
    assert out["plant_latched_after_enable_alone"]  # no revival without the RESET
    assert out["enable_attempts_after_reset"] >= 1
    # the controller's own log: it faulted when the feedback got older than its timeout
    # (20 periods), not before, and at most two cycles of its own after that.  Its 21 cycles
    # span 21 deadlines from the one that read the last frame, which may have arrived as
    # late as that cycle's read (a host stall then): the age is at least 21 periods less that
    assert out["controller_cycles_until_fault"] >= 20
    assert out["feedback_age_at_fault_us"] + out["last_feedback_read_late_us"] > 20_000
    assert out["controller_cycles_until_fault"] <= 22
    assert 0.019 <= out["controller_fault_after_plant_kill_s"] < 1.0
    assert out["fault_reason"] == 1  # FEEDBACK_STALE
    assert out["torque_after_plant_kill"] == {"tau1": 0.0, "tau2": 0.0, "enable": False}
    assert out["still_fault_after_plant_restart"]  # latched: no silent re-enable
    # after the RESET.  (The new plant's random epoch is seen as a change unless it happens
    # to fall in the window the old stream could have reached: ~0.5 % for a few seconds'
    # gap; printed, not asserted)
    assert out["enable_attempts_after_plant_restart"] >= 1
    assert out["exit_codes"] == [0, 0]
    # (last: every safety check above holds whatever the host did)
    needs_realtime(periods <= 22 + out["plant_periods_skipped_meanwhile"],
                   f"the watchdog tripped after {periods} plant periods "
                   f"({out['plant_periods_skipped_meanwhile']} skipped)")


def test_realtime_pair_survives_a_storm_from_a_third_node(isolated, tmp_path) -> None:
    on_a_realtime_host(lambda _: _storm(isolated), tmp_path)


def _storm(isolated) -> None:
    r = isolated([PY, str(Path(__file__).with_name("scenario_storm_rt.py"))], timeout=240)
    scenario_result(r)
    out = json.loads(r.stdout.strip().splitlines()[-1])
    c, p = out["controller"], out["plant"]
    assert out["injector"]["sent"] == 100_000
    rejected_c = sum(c["frames"]["rejected"].values())
    rejected_p = sum(p["rejected"].values())
    print(f"\nstorm of 100000 random frames: controller rejected {rejected_c}, plant "
          f"{rejected_p}; controller final {c['final_state']} ({c['fault']}), "
          f"missed {c['overruns_missed_cycles']} of {c['cycles']} cycles")
    assert rejected_c > 1000 and rejected_p > 1000
    # every frame counted, the status and challenge IDs' too: each node's counts add up to
    # the frames it read, and the classes only the storm sends on match it exactly
    storm = out["storm_by_class"]
    for role, frames, rejected in (("controller", c["frames"], c["frames"]["rejected"]),
                                   ("plant", p, p["rejected"])):
        counted = frames["accepted"] + sum(rejected.values()) - rejected["RECEIVE_ERROR"]
        print(f"{role}: storm {storm[role]}, handled {frames['handled']}, counted {counted}, "
              f"socket drops {frames['socket_drops']}")
        assert counted == frames["handled"]
        assert frames["socket_drops"] == 0  # lossless: the exact checks below hold
        assert rejected["UNKNOWN_ID"] == storm[role]["unknown"]
        assert rejected["NOT_OURS"] == storm[role]["own_status"]
        assert rejected["FOREIGN_SENDER"] == storm[role]["own_stream"]
        # on the IDs it checks the storm's frames meet the genuine ones: all but the rare
        # CRC-8 collision are rejected (E2E reasons)
        e2e = sum(rejected.values()) - rejected["UNKNOWN_ID"] - rejected["NOT_OURS"] \
            - rejected["FOREIGN_SENDER"] - rejected["RECEIVE_ERROR"]
        assert e2e >= 0.99 * storm[role]["checked"]
    trace = np.loadtxt(Path(out["dir"]) / "plant_trace.csv", delimiter=",", skiprows=1)
    assert np.abs(trace[:, 6:8]).max() <= 60.0  # never outside the DBC range
    # the loop kept running through the storm (its 25 s at 1 kHz: a rate, the host's)
    needs_realtime(c["cycles"] > 20_000, f"{c['cycles']} controller cycles")
    # zero spoofed torques applied, from the nodes' own byte-exact frame logs: every torque
    # frame the plant applied is one the controller sent (and no more often).  The storm's
    # frames on the pair's own IDs latch BUS_CONFLICT (zero torque) within milliseconds;
    # frames accepted after that never moved the arm and are only printed: a random frame
    # passes CRC-8 and the counter window about once in 1,500 8-byte frames on 0x100
    frames = out["torque_frames"]
    print(f"torque frames: {frames}")
    assert frames["accepted"] == p["torque_frames_accepted"]
    assert frames["applied"] >= 500  # the pair ran before the storm (500 frames seen)
    print(f"controller states before the storm: {out['states_before_storm']}")
    assert frames["applied_not_sent"] == 0


def test_hostile_frames_from_a_third_process_never_move_the_arm(isolated, tmp_path) -> None:
    """Issue 12's findings, from an attacker process on the isolated bus: malformed datagrams,
    replays older than a second, a spoofed torque stream, a spoofed encoder stream."""
    on_a_realtime_host(lambda _: _hostile(isolated), tmp_path)


def _hostile(isolated) -> None:
    r = isolated([PY, str(Path(__file__).with_name("scenario_attacks.py"))], timeout=400)
    scenario_result(r)
    out = json.loads(r.stdout.strip().splitlines()[-1])
    c, p = out["controller"], out["plant"]
    print(f"\nattacks: replay {out['replay']}, spoofed torque {out['spoof_torque']}, spoofed "
          f"encoder {out['spoof_encoder']}, periods with spoofed torque applied "
          f"{out['plant_periods_with_spoofed_torque']}")
    # 4. malformed datagrams: both nodes kept running, each one counted, exactly
    malformed = out["after_malformed"]
    assert malformed["alive"] == [True, True]
    # still ACTIVE: unless the host stopped the pair meanwhile (a timing or motion fault,
    # never one of a frame's: those would be the datagrams' doing)
    if malformed["state"] != "ACTIVE":
        assert malformed["fault"] in HOST_FAULT_NAMES, malformed
    needs_realtime(malformed["state"] == "ACTIVE", f"after the malformed datagrams: {malformed}")
    assert c["rejected"]["RECEIVE_ERROR"] == 20 and p["rejected"]["RECEIVE_ERROR"] == 20
    # 3. replays: no replayed frame accepted (the stream stops safely), the replayed
    # authenticated ENABLE refused as a stale nonce
    assert out["replay"]["feedback_frames"] == 200 and out["replay"]["operator_frames"] >= 1
    assert out["replay"]["state_after"] == "FAULT"
    assert out["replay"]["controller_rejected_delta"] >= 195  # CRC-8 collisions: ~1 in 4,000
    assert any("refused ENABLE: STALE_NONCE" in e["event"] for e in out["controller_events"])
    # 2. a second talker on TORQUE_COMMAND: the controller sees frames on its own ID, faults
    # BUS_CONFLICT and says so at once; the plant latches zero torque
    assert out["spoof_torque"]["state_before"] == "ACTIVE"
    assert out["spoof_torque"]["fault"] == "BUS_CONFLICT"
    assert out["spoof_torque"]["plant_fault_bit"]
    assert out["plant_periods_with_spoofed_torque"] <= 3  # the ms before the news arrived
    assert c["rejected"]["FOREIGN_SENDER"] == out["spoof_torque"]["frames_sent"]
    # ... and on ENCODER_FEEDBACK: the plant sees every frame on its own ID it did not send
    # (latched, fault bit); the controller stops on whichever it notices first: the
    # interleaving (BUS_CONFLICT), the plant's fault bit, or, when the attacker's estimate of
    # the stream is off, a run of CRC errors or a counter jump, or, when it also forged the
    # plant's challenge, the changed epoch (EPOCH_CHANGED), or, when its angles were taken
    # for the arm's, the motion guard (TRACKING_LIMIT, SATURATION_LIMIT).  Zero torque in
    # every case.
    assert out["spoof_encoder"]["state"] == "FAULT"
    assert out["spoof_encoder"]["fault"] in ("BUS_CONFLICT", "PLANT_FAULT", "CRC_ERRORS",
                                             "COUNTER_JUMP", "EPOCH_CHANGED",
                                             "TRACKING_LIMIT", "SATURATION_LIMIT")
    assert p["rejected"]["FOREIGN_SENDER"] >= (out["replay"]["feedback_frames"]
                                               + out["spoof_encoder"]["frames_sent"])
    assert p["bus_conflicts_latched"] >= 2
    assert out["exit_codes"] == [0, 0]


def _fd_key(tmp_path: Path) -> Path:
    key = tmp_path / "fd.key"
    key.write_bytes(bytes(range(16)))
    key.chmod(0o600)
    return key


def test_secured_fd_pair_in_lockstep_equals_the_simulation(isolated, tmp_path) -> None:
    """--fd: the 1 kHz frames are 16-byte CAN FD frames with freshness and MAC; the loop is
    the same loop, bit for bit."""
    out = tmp_path / "fd"
    r = isolated([PY, "-m", "uwarm_hil.cli", "run", "--lockstep", "-i", "udp_multicast",
                  "--fd", "--fd-key-file", str(_fd_key(tmp_path)), "--duration", "2",
                  "--out", str(out), "--quiet", "--no-realtime", "--no-report"])
    assert r.returncode == 0, r.stdout + r.stderr
    assert "report: skipped (--no-report" in r.stdout  # and no plots: matplotlib not needed
    assert not list(out.glob("*.png")) and not (out / "report.html").exists()
    a = _plant_trace(out)
    sim = simulate(ControllerConfig(law=LawParams(law="sm_pidfc_exp")),
                   PlantConfig(model="cylinder"), 2.0, measurement="encoder")
    assert a.shape == (2000, 13)
    assert np.array_equal(a[:, 2:6], sim.trace[:, 1:5])
    assert np.array_equal(a[:, 6:8], sim.trace[:, 7:9])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ok"]
    assert json.loads((out / "controller_summary.json").read_text())["secured_fd"]
    assert summary["tracking"]["percent_tracking_error"] < 2.0
    plant = json.loads((out / "plant_summary.json").read_text())
    assert plant["secured_cyclic_frames"] and sum(plant["rejected"].values()) == 0
    # on the bus: FD frames (candump's '##'), 16 bytes, on both cyclic IDs
    log = (out / "bus.log").read_text()
    assert re.search(r" 100##1[0-9A-F]{32} ", log) and re.search(r" 101##1[0-9A-F]{32} ", log)
    # what --no-report left out, `uwarm-hil report` makes from the run folder
    r = subprocess.run([PY, "-m", "uwarm_hil.cli", "report", str(out)], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert {p.name for p in out.glob("*.png")} >= {"tracking.png", "timing.png", "busload.png"}
    assert (out / "report.html").exists()


def test_secured_fd_spoofer_without_the_key_cannot_feed_the_watchdog(isolated,
                                                                       tmp_path) -> None:
    """The classic profile's documented gap (a spoofed stream keeps a dead controller's
    plant fed) is closed by --fd: forged, replayed and classic torque frames from a third
    process, with the controller SIGKILLed, are each refused, and the plant's watchdog trips
    on time and holds."""
    on_a_realtime_host(lambda _: _fd_spoof(isolated), tmp_path)


def _fd_spoof(isolated) -> None:
    r = isolated([PY, str(Path(__file__).with_name("scenario_fd_spoof.py"))], timeout=300)
    scenario_result(r)
    out = json.loads(r.stdout.strip().splitlines()[-1])
    sent, p, log = out["sent"], out["plant"], out["plant_log"]
    print(f"\nfd spoof: sent {sent}, plant rejected BAD_MAC {p['rejected']['BAD_MAC']} "
          f"REPLAYED {p['rejected']['REPLAYED']} NOT_DATA {p['rejected']['NOT_DATA']}, "
          f"watchdog after {log['plant_periods_until_watchdog']} plant periods, tracking "
          f"{out['controller_tracking']}")
    # the pair tracked before the kill (the controller's own log)
    needs_realtime(out["controller_tracking"]["cycles"] > 500
                   and out["controller_tracking"]["rms_mrad"] < 10.0,
                   f"tracking before the kill {out['controller_tracking']}")
    # every spoofed frame is refused, each kind with its own reason (genuine frames that
    # reached a stalled plant more than 1 s late are REPLAYED too: printed)
    assert p["secured_cyclic_frames"]
    assert p["rejected"]["BAD_MAC"] == sent["forged"] > 500
    assert p["rejected"]["NOT_DATA"] == sent["classic"]
    assert p["rejected"]["REPLAYED"] >= sent["replayed"]
    print(f"REPLAYED beyond the replays: {p['rejected']['REPLAYED'] - sent['replayed']}")
    # byte-exact, from the nodes' own logs: every frame the plant accepted is one the
    # controller sent (each logged before it went on the bus)
    frames = out["torque_frames"]
    assert frames["accepted"] == p["torque_frames_accepted"] > 0
    needs_realtime(frames["accepted"] > 500, f"{frames['accepted']} torque frames accepted")
    assert frames["accepted_not_sent"] == 0 and frames["applied_not_sent"] == 0
    # the plant's own log: the watchdog tripped after the kill, 20 plant periods (its 20 ms)
    # after the last genuine frame, and held through the >= 500 ms of spoofing after it
    assert log["trip_after_kill"]
    # (never before its 20 ms; after it by at most the checking period plus the periods the
    # plant itself was stalled for, as in the kill test)
    assert 19 <= log["plant_periods_until_watchdog"] <= 22 + log["plant_periods_skipped_meanwhile"]
    # >= 500 ms of spoofing; the plant does not simulate its own stalls of 5 ms or more, so
    # under host steal fewer periods than milliseconds pass (447 seen at 17 % steal)
    needs_realtime(log["periods_tripped_at_end"] >= 400,
                   f"{log['periods_tripped_at_end']} plant periods tripped while spoofed")
    assert log["periods_with_spoofed_torque"] == 0
    assert p["watchdog_trips"] >= 1 and out["watchdog_bit_at_end"]
    assert "watchdog_bit_cleared_while_spoofing" not in out
    assert out["plant_exit"] == 0


def test_secured_classic_pair_in_lockstep_completes_with_every_frame_accepted(
        isolated, tmp_path) -> None:
    """--secured-classic: 8-byte TORQUE_COMMAND frames with a 4-bit truncated freshness and
    a 24-bit CMAC (11-bit torques); the loop runs, tracks and refuses nothing."""
    out = tmp_path / "classic-secoc"
    r = isolated([PY, "-m", "uwarm_hil.cli", "run", "--lockstep", "-i", "udp_multicast",
                  "--secured-classic", "--frame-key-file", str(_fd_key(tmp_path)),
                  "--duration", "2", "--out", str(out), "--quiet", "--no-realtime",
                  "--no-report"])
    assert r.returncode == 0, r.stdout + r.stderr
    assert "frames: secured classic" in r.stdout + r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ok"]
    assert summary["tracking"]["percent_tracking_error"] < 2.0
    plant = json.loads((out / "plant_summary.json").read_text())
    assert plant["secured_cyclic_frames"] and sum(plant["rejected"].values()) == 0
    assert plant["torque_frames_accepted"] >= 2000
    # every feedback sample the controller stepped on came with its verified ENCODER_AUTH
    ctrl = json.loads((out / "controller_summary.json").read_text())["frames"]
    assert ctrl["encoder_accepted"] == ctrl["encoder_auth_accepted"] >= 2000
    assert plant["encoder_auth_sent"] >= ctrl["encoder_auth_accepted"]
    assert sum(ctrl["rejected"].values()) == 0 and ctrl["encoder_unauthenticated"] == 0
    log = (out / "bus.log").read_text()
    assert re.search(r" 100#[0-9A-F]{16} ", log)  # classic frames, 8 bytes
    assert re.search(r" 102#[0-9A-F]{12} ", log)  # ENCODER_AUTH, 6 bytes


def test_secured_classic_spoofer_without_the_key_cannot_feed_the_watchdog(isolated,
                                                                           tmp_path) -> None:
    """The spoof after the controller's SIGKILL on a classic bus: forged frames that continue
    the stream (valid epoch-bound CRC, the plant's next freshness, a MAC from another key),
    replays of the genuine stream and unsecured classic-layout frames: 0 applied."""
    on_a_realtime_host(lambda _: _classic_spoof(isolated), tmp_path)


def _classic_spoof(isolated) -> None:
    r = isolated([PY, str(Path(__file__).with_name("scenario_fd_spoof.py")),
                  "--secured-classic"], timeout=300)
    scenario_result(r)
    out = json.loads(r.stdout.strip().splitlines()[-1])
    sent, p, log = out["sent"], out["plant"], out["plant_log"]
    print(f"\nclassic spoof: sent {sent}, plant rejected {p['rejected']}, watchdog after "
          f"{log['plant_periods_until_watchdog']} plant periods, tracking "
          f"{out['controller_tracking']}, {log}")
    # the pair ran ACTIVE (what of the killed controller's log survived its SIGKILL: its
    # buffered tail is lost, 318..1000 cycles measured)
    needs_realtime(out["controller_tracking"]["cycles"] > 200,
                   f"{out['controller_tracking']['cycles']} law steps before the kill")
    assert p["secured_cyclic_frames"]
    # every forged frame is a candidate the MAC refuses; every spoofed frame is refused
    assert p["rejected"]["BAD_MAC"] >= sent["forged"] > 500
    assert sum(p["rejected"].values()) >= sum(sent.values())
    frames = out["torque_frames"]
    assert frames["accepted"] == p["torque_frames_accepted"] > 0
    needs_realtime(frames["accepted"] > 500, f"{frames['accepted']} torque frames accepted")
    assert frames["accepted_not_sent"] == 0 and frames["applied_not_sent"] == 0
    assert log["trip_after_kill"]
    assert 19 <= log["plant_periods_until_watchdog"] <= 22 + log["plant_periods_skipped_meanwhile"]
    # >= 500 ms of spoofing; the plant does not simulate its own stalls of 5 ms or more, so
    # under host steal fewer periods than milliseconds pass (447 seen at 17 % steal)
    needs_realtime(log["periods_tripped_at_end"] >= 400,
                   f"{log['periods_tripped_at_end']} plant periods tripped while spoofed")
    assert log["periods_with_spoofed_torque"] == 0
    assert p["watchdog_trips"] >= 1 and out["watchdog_bit_at_end"]
    assert "watchdog_bit_cleared_while_spoofing" not in out
    assert out["plant_exit"] == 0
