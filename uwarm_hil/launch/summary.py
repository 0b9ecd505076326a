"""The run folder's ``summary.json`` and the final table: ``ok`` is true only for a run that
reached ACTIVE, ran its duration, ended without FAULT/ESTOP and left every log complete;
otherwise ``problems`` names each reason."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from uwarm_common.bus import NAMED_FLAGS
from uwarm_common.runlog import PARTIAL_SUFFIX, recover_partial, write_json
from uwarm_hil.bus.monitor import LiveMonitor
from uwarm_hil.launch.cause import explain, host_after, host_timing
from uwarm_hil.reporting.run_figures import load_csv, run_figures
from uwarm_hil.simulation.metrics import STEADY_AFTER_S, tracking_metrics

BUS_KEYS = tuple(k for k, _ in NAMED_FLAGS)


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return dict(json.loads(path.read_text()))
    except (OSError, ValueError):
        return {}


def recover_partials(run_dir: Path, problems: list[str]) -> None:
    """A node killed before saving leaves its growing log file: rebuild what can be."""
    for partial in sorted(run_dir.glob(f"*{PARTIAL_SUFFIX}")):
        name = partial.name.replace(PARTIAL_SUFFIX, "")
        recovered = recover_partial(partial)
        if recovered is None:
            problems.append(f"{name}: log lost (a node was killed while creating it)")
            continue
        print(f"recovered {recovered.name} from a killed node's log", file=sys.stderr)
        problems.append(f"{name}: a node did not save its log (recovered from {partial.name})")


def safety_events(ctrl: dict[str, Any], plant: dict[str, Any]) -> list[str]:
    """What happened that an ``ok`` must not hide: stalls, re-seeds, watchdog trips."""
    events = []
    stalls = ctrl.get("stalls") or {}
    if stalls.get("count"):
        worst = stalls["longest"][0]
        events.append(f"controller stalled {stalls['count']} times (longest {worst['ms']:g} ms "
                      f"at t = {worst['at_s']:g} s)")
    if ctrl.get("resumes_after_gap"):
        events.append(f"law re-seeded after a gap {ctrl['resumes_after_gap']} times (torque "
                      "ramped)")
    kept = plant.get("realtime_kept") or {}
    if kept.get("lag_events"):
        events.append(f"plant stalled {kept['lag_events']} times ({kept['not_simulated_s']:g} s "
                      "not simulated)")
    late = kept.get("late_frames") or {}
    if late.get("count"):
        events.append(f"plant's feedback {late['count']} times a period or more late (caught-up "
                      f"stalls of the emulator, longest {late['longest'][0]['ms']:g} ms)")
    trips = int(plant.get("watchdog_trips") or 0) - 1  # one is expected: the controller stops
    if trips > 0:
        events.append(f"plant watchdog tripped {trips} times during the run")
    return events


def frame_names(codec: Any, profile: str) -> dict[int, str]:
    """Frame ID -> message name; in the CiA 402 profile the PDOs' names first (0x201 and
    0x202 are the drives' RPDO1s there, not CONTROLLER_SURFACE and PLANT_STATUS)."""
    names = {i: m.name for i, m in codec.by_id.items()}
    if profile == "cia402":
        from uwarm_common.cia402_pdo import PDO_DBC_PATH
        from uwarm_common.plain_codec import load_plain_codec

        names |= {i: m.name for i, m in load_plain_codec(PDO_DBC_PATH).by_id.items()}
    return names


def summarize(run_dir: Path, args: argparse.Namespace, bus_cfg: dict[str, Any],
              monitor: LiveMonitor, bus_log: dict[str, Any], outcome: Any,
              ctrl_rc: int | None, plant_rc: int | None) -> dict[str, Any]:
    problems: list[str] = list(outcome.problems)
    if outcome.signal_name:
        problems.insert(0, f"stopped by {outcome.signal_name}")
    recover_partials(run_dir, problems)
    ctrl = _read_json(run_dir / "controller_summary.json")
    plant = _read_json(run_dir / "plant_summary.json")
    names = frame_names(monitor.codec, getattr(args, "profile", "dbc"))
    _node_problems(problems, args, outcome, ctrl, plant, ctrl_rc, plant_rc)
    host = host_after(getattr(args, "host_before", None))
    steal = (host.get("steal_during_run") or {}).get("percent", 0.0)
    cause, host_to_blame = explain(ctrl, plant, steal if isinstance(steal, float) else 0.0)
    if cause:
        problems.insert(0, cause)
    if not bus_log["complete"]:
        problems.append(f"bus log incomplete: {bus_log['lost']} frames lost "
                        f"(socket drops {bus_log['socket_drops']}, receive errors "
                        f"{bus_log['receive_errors']}, write errors {bus_log['write_errors']})")
    summary: dict[str, Any] = {
        "ok": not problems,
        "problems": problems,
        "cause": cause,
        # the host could not keep the run in real time (exit 3), not a controller failure
        "host_could_not_keep_real_time": bool(problems) and host_to_blame,
        "safety_events": safety_events(ctrl, plant),
        "host_timing": host_timing(ctrl, plant, getattr(args, "bare_loop", None)),
        "host": host,  # uwarm-hil doctor's facts, and the steal during the run
        "run_dir": str(run_dir),
        "mode": "lockstep" if args.lockstep else "realtime",
        "profile": getattr(args, "profile", "dbc"),
        "law": args.law,
        "plant_model": args.model,
        "duration_s": args.duration,
        "active_s": round(outcome.active_s, 3),
        "bus": {k: bus_cfg.get(k) for k in ("interface", "channel", "bitrate")} |
               {k: bus_cfg[k] for k in (*BUS_KEYS, "fd") if bus_cfg.get(k) is not None},
        "safety_limits": {  # what the nodes ran with (their own summaries), not the flags
            "feedback_timeout_periods": ctrl.get("config", {}).get(
                "feedback_timeout_periods", getattr(args, "limits", {}).get(
                    "feedback_timeout_periods")),
            "watchdog_ms": plant.get("config", {}).get(
                "watchdog_ms", getattr(args, "limits", {}).get("watchdog_ms")),
            "node_defaults": {"feedback_timeout_periods": 3, "watchdog_ms": 20.0}},
        # the operator key each node checked commands with (None: unauthenticated)
        "operator_key": getattr(args, "limits", {}).get("operator_key"),
        "faults_active": plant.get("faults_active", []),
        "faults_injected": plant.get("faults_injected", {}),
        "nominal_error": args.nominal_error or 0.0,  # the controller's belief (--nominal-error)
        "model_error": args.nominal_error or 0.0,  # its old name, kept for readers of old runs
        "exit_codes": {"controller": ctrl_rc, "plant": plant_rc},
        "frames_on_bus": {names.get(i, hex(i)): n for i, n in sorted(monitor.counts.items())},
        "bus_log": bus_log | {"format": args.log_format, "max_bytes": args.log_max_bytes},
    }
    if ctrl:
        summary["controller"] = {k: ctrl.get(k) for k in (
            "cycles", "overruns_missed_cycles", "final_state", "fault", "realtime",
            "cpu_percent_of_one_core", "frames", "lyapunov", "timing_us")}
    if plant:
        summary["plant"] = {k: plant.get(k) for k in (
            "steps", "sim_time_s", "encoder_to_torque_latency_us", "torque_frames_accepted",
            "torque_frames_lost", "rejected", "watchdog_trips", "realtime",
            "cpu_percent_of_one_core")}
    _tracking(run_dir, args, ctrl, summary, outcome.signal_name)
    write_json(run_dir / "summary.json", summary)
    return summary


def _node_problems(problems: list[str], args: argparse.Namespace, outcome: Any,
                   ctrl: dict[str, Any], plant: dict[str, Any], ctrl_rc: int | None,
                   plant_rc: int | None) -> None:
    """What the run and the nodes' own summaries say went wrong, into ``problems``."""
    if not outcome.reached_active and not any("ACTIVE" in p for p in problems):
        problems.append("the controller never reached ACTIVE")
    if outcome.reached_active and not outcome.duration_done and not outcome.signal_name \
            and not problems:
        problems.append("the run did not last its duration")
    for name, data, rc in (("controller", ctrl, ctrl_rc), ("plant", plant, plant_rc)):
        if not data:
            problems.append(f"no {name}_summary.json (see {name}.log)")
        if rc not in (0, None):
            problems.append(f"{name} exit code {rc}")
        if data.get("log_rows_dropped"):
            problems.append(f"{name} log dropped {data['log_rows_dropped']} rows")
        for error in data.get("save_errors", []):  # e.g. a CSV the full disk refused
            problems.append(f"{name}: {error}")
        if data.get("log_error"):  # e.g. a full disk: the node stopped, zero torque first
            problems.append(f"{name} stopped: {data['log_error']}")
    if ctrl.get("final_state") in ("FAULT", "ESTOP") and not args.lockstep:
        problems.append(f"controller ended in {ctrl['final_state']} ({ctrl.get('fault')})")


def _tracking(run_dir: Path, args: argparse.Namespace, ctrl: dict[str, Any],
              summary: dict[str, Any], outcome_signal: str | None = None) -> None:
    trace_path = run_dir / "controller_trace.csv"
    if trace_path.exists():
        header, tr = load_csv(trace_path)
        if tr.size and len(tr) > 10:
            c = {name: i for i, name in enumerate(header)}
            period = 1.0 / float(ctrl.get("rate_hz", 1000.0)) if ctrl else 1e-3
            summary["tracking"] = tracking_metrics(
                tr[:, c["t"]], tr[:, [c["q1"], c["q2"]]], tr[:, [c["q1d"], c["q2d"]]],
                tr[:, [c["tau1"], c["tau2"]]], period)
    # --no-report: no plots either; nor after a Ctrl-C or SIGTERM (the user wants the prompt
    # back: the plots took 35 s of the 40 s between a Ctrl-C and the prompt under load)
    if not getattr(args, "no_report", False) and not outcome_signal:
        run_figures(run_dir, args.law, bool(args.lockstep))


def _fmt(stats: dict[str, Any] | None, key: str) -> str:
    if not stats or key not in stats:
        return "-"
    return f"{stats[key]:.1f}"


def print_summary(s: dict[str, Any]) -> None:
    c = s.get("controller", {})
    p = s.get("plant", {})
    t = c.get("timing_us") or {}
    rows = [("wake lateness", t.get("wake_lateness")), ("period", t.get("period")),
            ("exec (read+update+write)", t.get("exec")), ("law update", t.get("update")),
            ("feedback age", t.get("feedback_age")),
            ("encoder->torque latency", p.get("encoder_to_torque_latency_us"))]
    print(f"\n{'timing [us]':28s} {'p50':>8s} {'p90':>8s} {'p99':>8s} {'p99.9':>8s} {'max':>9s}")
    for name, st in rows:
        print(f"{name:28s} " + " ".join(f"{_fmt(st, k):>8s}" for k in
                                        ("p50", "p90", "p99", "p99.9")) + f" {_fmt(st, 'max'):>9s}")
    tr = s.get("tracking", {})
    print(f"\ncycles {c.get('cycles', '-')}   missed {c.get('overruns_missed_cycles', '-')}   "
          f"final state {c.get('final_state', '-')}   fault {c.get('fault', '-')}")
    if tr:
        print(f"tracking error {tr['percent_tracking_error']:.3f} % (RMS e / RMS reference "
              f"motion)   max |e| {max(tr['max_error_rad']) * 1e3:.2f} mrad   torque TV "
              f"{tr['chattering_tv_nm_per_s']:.1f} N m/s")
        steady_e, steady_tv = tr.get("max_error_steady_rad"), tr.get(
            "chattering_tv_steady_nm_per_s")
        if steady_e is not None and steady_tv is not None:
            print(f"after {STEADY_AFTER_S:g} s (the start transient excluded): max |e| "
                  f"{max(steady_e) * 1e3:.2f} mrad   torque TV {steady_tv:.1f} N m/s")
    fr = c.get("frames") or {}
    rej = sum(fr.get("rejected", {}).values()) if fr else "-"
    print(f"frames: encoder accepted {fr.get('encoder_accepted', '-')}, lost "
          f"{fr.get('encoder_lost', '-')}, rejected {rej}; torque accepted by plant "
          f"{p.get('torque_frames_accepted', '-')}; plant watchdog trips "
          f"{p.get('watchdog_trips', '-')} (one is expected at the end: the controller stops "
          "first)")
    overflow = {role: d for role, d in (("controller", fr.get("socket_drops")),
                                        ("plant", p.get("socket_drops"))) if d}
    if overflow:  # frames the kernel dropped before a node could read them
        print("socket overflow (frames the kernel dropped before the node read them): "
              + ", ".join(f"{role} {n}" for role, n in overflow.items()))
    bl = s["bus_log"]
    drops = "n/a" if bl["socket_drops"] is None else bl["socket_drops"]
    print(f"bus log: {bl['frames_logged']} frames, lost {bl['lost']} (socket drops {drops}), "
          f"receive buffer {bl['receive_buffer_bytes']} B, recorder {bl['thread_priority']}")
    lim = s["safety_limits"]
    print(f"safety limits used: feedback timeout {lim['feedback_timeout_periods']} periods, "
          f"plant watchdog {lim['watchdog_ms']} ms (node defaults: 3 periods, 20 ms)")
    print(f"real-time: controller {c.get('realtime', {})}; CPU: controller "
          f"{c.get('cpu_percent_of_one_core', '-')} %, plant "
          f"{p.get('cpu_percent_of_one_core', '-')} % of one core")
    bare = (s.get("host_timing") or {}).get("bare_loop") or {}
    if "p99_us" in bare:
        ratio = (s["host_timing"].get("wake_p99_over_bare_p99"))
        print(f"bare SCHED_FIFO loop beside the run (the host's floor): wake lateness p50 "
              f"{bare['p50_us']:g} us, p99 {bare['p99_us']:g} us, max {bare['max_us']:g} us; "
              f"the controller's p99 is {ratio if ratio is not None else '-'}x that")
    steal = ((s.get("host") or {}).get("steal_during_run") or {}).get("percent")
    if steal is not None:
        print(f"host: the hypervisor took {steal:g} % of the CPU time during the run "
              "(`uwarm-hil doctor` measures what a run can expect)")
    plots = ", *.png" if any(Path(s["run_dir"]).glob("*.png")) else ""
    print(f"run folder: {s['run_dir']}  (summary.json, bus log, *.csv{plots})")
    if s["ok"]:
        events = s.get("safety_events") or []
        print("ok" + (f" (with safety events: {'; '.join(events)})" if events else ""))
    else:
        print("NOT OK: " + "; ".join(s["problems"]))
