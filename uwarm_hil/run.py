"""``uwarm-hil run``: plant, controller and a bus logger on one bus, then a run folder.

The bus is what python-can's flags/env/~/.canrc say; with none given, ``vcan0`` when it
exists, else the isolated loopback bus (this command re-executes itself inside a fresh
private network namespace).  The launcher is the bus's OPERATOR node and its logger: it
writes ``bus.log`` (candump format) and shows a live status line from the status frames.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import can
import numpy as np

from controller.laws import LAWS
from plant_emulator.dynamics import MODELS
from uwarm_common.bus import (
    add_bus_arguments,
    bus_flags,
    config_from_namespace,
    open_bus,
    resolve_config,
    vcan_exists,
)
from uwarm_common.codec import Codec, Receiver, Status, load_codec
from uwarm_common.netns import ENV_MARK, NamespaceError, is_isolated, isolated_command
from uwarm_common.protocol import OpCommand, State
from uwarm_common.runlog import PARTIAL_SUFFIX, recover_partial
from uwarm_common.timing import write_json_atomic
from uwarm_hil.metrics import tracking_metrics
from uwarm_hil.operator import OperatorLink

BUS_FLAGS = ("interface", "channel", "bitrate")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run the HIL pair (plant + controller) and log everything",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_bus_arguments(p)
    p.add_argument("--duration", type=float, default=10.0, help="seconds of motion (10)")
    p.add_argument("--law", choices=LAWS, default="sm_pidfc_exp")
    p.add_argument("--model", choices=MODELS, default="cylinder", help="plant arm model")
    p.add_argument("--lockstep", action="store_true",
                   help="plant advances per torque frame: repeatable, faster than real time")
    p.add_argument("--no-phase-lock", action="store_true",
                   help="controller deadlines free-running instead of locked to feedback")
    p.add_argument("--no-realtime", action="store_true", help="no SCHED_FIFO/mlockall")
    p.add_argument("--feedback-timeout", type=int, default=50, metavar="PERIODS",
                   help="controller feedback timeout for the demo (50; the controller's own "
                        "default, 3, is for a real-time host: shared VMs stall for 20+ ms)")
    p.add_argument("--watchdog-ms", type=float, default=50.0,
                   help="plant torque watchdog for the demo (50; the plant's default is 20)")
    p.add_argument("--model-error", type=float, metavar="FRACTION",
                   help="controller's nominal model off by +-FRACTION")
    p.add_argument("--profile", choices=("dbc", "cia402"), default="dbc",
                   help="bus profile: the project's DBC, or CANopen CiA 402 drives (the "
                        "controller as master, the plant as two drives)")
    p.add_argument("--drop-rate", type=float, help="plant-side frame loss (probability)")
    p.add_argument("--current", type=float, metavar="M_PER_S", help="ocean current")
    p.add_argument("--controller-config", help="controller TOML")
    p.add_argument("--plant-config", help="plant TOML")
    p.add_argument("--out", help="run folder (default runs/<time>-<law>-<mode>)")
    p.add_argument("--quiet", action="store_true", help="no live status line")
    p.set_defaults(func=main)


class LiveMonitor(can.Listener):
    """Counts frames per ID and keeps the latest controller status for the status line."""

    def __init__(self, codec: Codec) -> None:
        self.counts: dict[int, int] = {}
        self.rx = {n: Receiver(codec[n], 14) for n in ("CONTROLLER_STATUS",
                                                      "CONTROLLER_TRACKING", "PLANT_STATUS")}
        self.by_id = {codec[n].frame_id: r for n, r in self.rx.items()}
        self.state = "-"
        self.overruns = 0
        self.e_sq = 0.0
        self.e_n = 0
        self.sim_time = 0.0
        self.lock = threading.Lock()

    def on_message_received(self, msg: can.Message) -> None:
        with self.lock:
            self.counts[msg.arbitration_id] = self.counts.get(msg.arbitration_id, 0) + 1
            rx = self.by_id.get(msg.arbitration_id)
            if rx is None or rx.accept(msg.data) != Status.OK:
                return
            c, v = rx.codec, rx.values
            if c.name == "CONTROLLER_STATUS":
                self.state = State(int(v[c.index("CtrlStatus_State")])).name
                self.overruns = int(v[c.index("CtrlStatus_Overruns")])
            elif c.name == "CONTROLLER_TRACKING" and self.state == "ACTIVE":
                e1, e2 = v[c.index("CtrlTracking_E1")], v[c.index("CtrlTracking_E2")]
                self.e_sq += e1 * e1 + e2 * e2
                self.e_n += 1
            elif c.name == "PLANT_STATUS":
                self.sim_time = v[c.index("PlantStatus_SimTime")]

    def line(self, elapsed: float, codec: Codec) -> str:
        with self.lock:
            cycles = self.counts.get(codec["TORQUE_COMMAND"].frame_id, 0)
            rms = (self.e_sq / self.e_n) ** 0.5 if self.e_n else float("nan")
            return (f"\r  {elapsed:6.1f} s  plant t {self.sim_time:6.2f} s  torque frames "
                    f"{cycles:7d}  overruns {self.overruns:4d}  {self.state:6s}  "
                    f"e_rms {rms * 1e3:7.3f} mrad ")


def choose_bus(args: argparse.Namespace) -> dict[str, Any] | None:
    """The bus config to use here, or None when we must re-run inside a namespace."""
    explicit = config_from_namespace(args)
    try:
        return resolve_config(explicit)
    except can.CanInterfaceNotImplementedError:
        pass  # nothing configured anywhere: pick one
    if vcan_exists("vcan0"):
        return resolve_config({"interface": "socketcan", "channel": "vcan0"})
    if is_isolated():
        return resolve_config({"interface": "udp_multicast"})
    return None


def main(args: argparse.Namespace) -> int:
    try:
        bus_cfg = choose_bus(args)
    except NamespaceError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if bus_cfg is None:
        if os.environ.get(ENV_MARK):
            print("error: inside the isolated namespace but it is not isolated", file=sys.stderr)
            return 2
        argv = [sys.executable, "-m", "uwarm_hil.cli", *sys.argv[1:], "-i", "udp_multicast"]
        print("no CAN bus configured and no vcan0: running on the isolated loopback bus "
              "(private network namespace)", file=sys.stderr)
        try:
            return subprocess.call(isolated_command(argv))
        except NamespaceError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    return launch(args, bus_cfg)


def launch(args: argparse.Namespace, bus_cfg: dict[str, Any]) -> int:
    mode = "lockstep" if args.lockstep else "realtime"
    stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    run_dir = Path(args.out or f"runs/{stamp}-{args.law}-{mode}").resolve()
    run_dir.mkdir(parents=True, exist_ok=True)
    codec = load_codec()
    flags = bus_flags(bus_cfg)
    common = flags + ["--run-dir", str(run_dir)] + (["--no-realtime"] if args.no_realtime else [])
    ctrl_cmd = [sys.executable, "-m", "controller.cli", *common, "--law", args.law,
                "--enable-on-start", "--feedback-timeout", str(args.feedback_timeout)]
    plant_cmd = [sys.executable, "-m", "plant_emulator.cli", *common, "--model", args.model,
                 "--watchdog-ms", str(args.watchdog_ms)]
    if args.lockstep:  # the plant ends the run; in real time the launcher does
        ctrl_cmd.append("--lockstep")
        plant_cmd += ["--lockstep", "--duration", str(args.duration)]
    if args.no_phase_lock:
        ctrl_cmd.append("--no-phase-lock")
    if args.profile != "dbc":
        ctrl_cmd += ["--profile", args.profile]
        plant_cmd += ["--profile", args.profile]
    if args.model_error:
        ctrl_cmd += ["--model-error", str(args.model_error)]
    if args.drop_rate is not None:
        plant_cmd += ["--drop-rate", str(args.drop_rate)]
    if args.current is not None:
        plant_cmd += ["--current", str(args.current)]
    if args.controller_config:
        ctrl_cmd += ["--config", args.controller_config]
    if args.plant_config:
        plant_cmd += ["--config", args.plant_config]
    print(f"run folder: {run_dir}\nbus: {bus_cfg.get('interface')} {bus_cfg.get('channel')}  "
          f"mode: {mode}  law: {args.law}  plant: {args.model}", file=sys.stderr)

    bus = open_bus(bus_cfg)
    monitor = LiveMonitor(codec)
    writer = can.Logger(str(run_dir / "bus.log"))
    notifier = can.Notifier(bus, [writer, monitor], timeout=0.05)
    stopping = {"flag": False}

    def _stop(*_: object) -> None:
        stopping["flag"] = True

    old = {s: signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)}
    t0 = time.monotonic()
    with open(run_dir / "controller.log", "w") as clog, open(run_dir / "plant.log", "w") as plog:
        ctrl = subprocess.Popen(ctrl_cmd, stdout=clog, stderr=subprocess.STDOUT)
        _wait_for(lambda: monitor.counts.get(codec["CONTROLLER_STATUS"].frame_id, 0) > 0,
                  ctrl, 30.0)
        plant = subprocess.Popen(plant_cmd, stdout=plog, stderr=subprocess.STDOUT)
        operator = OperatorLink(bus, codec)
        active_since: float | None = None
        tty = sys.stderr.isatty()
        next_line = 0.0
        try:
            while plant.poll() is None and ctrl.poll() is None and not stopping["flag"]:
                now = time.monotonic()
                if active_since is None and monitor.state == "ACTIVE":
                    active_since = now
                if not args.lockstep and active_since is not None \
                        and now - active_since >= args.duration:
                    operator.send(OpCommand.DISABLE)  # end of motion: drives off, then stop
                    time.sleep(0.05)
                    break
                if not args.quiet and now >= next_line:
                    # a live line on a terminal; one line every 2 s into a file or pipe
                    line = monitor.line(now - t0, codec)
                    sys.stderr.write(line if tty else line.lstrip("\r") + "\n")
                    sys.stderr.flush()
                    next_line = now + (0.25 if tty else 2.0)
                time.sleep(0.02 if active_since is None else 0.25)
            if args.lockstep and not stopping["flag"]:
                plant.wait(timeout=max(60.0, 10 * args.duration))
        finally:
            for proc in (ctrl, plant):  # controller first: its last frames are zero torque
                if proc.poll() is None:
                    proc.send_signal(signal.SIGTERM)
                try:
                    proc.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
            time.sleep(0.2)  # let the last zero-torque frames reach the logger
            notifier.stop()
            writer.stop()
            bus.shutdown()
            for s, h in old.items():
                signal.signal(s, h)
    if not args.quiet:
        sys.stderr.write(monitor.line(time.monotonic() - t0, codec) + "\n")
    summary = summarize(run_dir, monitor, codec, bus_cfg, args, ctrl.returncode,
                        plant.returncode)
    print_summary(summary)
    from uwarm_hil.report import render

    print(f"report: {render(run_dir)}")
    return 0 if summary["ok"] else 1


def _wait_for(predicate: Any, proc: subprocess.Popen[bytes], timeout: float) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end and proc.poll() is None and not predicate():
        time.sleep(0.02)


def _load_csv(path: Path) -> tuple[list[str], np.ndarray]:
    with path.open() as fh:
        header = fh.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return header, data


def summarize(run_dir: Path, monitor: LiveMonitor, codec: Codec, bus_cfg: dict[str, Any],
              args: argparse.Namespace, ctrl_rc: int | None, plant_rc: int | None
              ) -> dict[str, Any]:
    from uwarm_hil.plots import timing_figure, tracking_figures

    for partial in sorted(run_dir.glob(f"*{PARTIAL_SUFFIX}")):  # a node died before saving
        recovered = recover_partial(partial)
        print(f"recovered {recovered.name} from a killed node's log" if recovered else
              f"{partial.name}: a killed node left no readable rows", file=sys.stderr)
    ctrl = _read_json(run_dir / "controller_summary.json")
    plant = _read_json(run_dir / "plant_summary.json")
    names = {i: c.name for i, c in codec.by_id.items()}
    if args.profile == "cia402":  # 0x201.. are RPDOs there, not the DBC's status frames
        from uwarm_common.cia402_pdo import PDO_DBC_PATH
        from uwarm_common.plain_codec import load_plain_codec

        pdo = load_plain_codec(PDO_DBC_PATH)
        names = {i: n for i, n in names.items() if i not in (0x201, 0x202, 0x203)}
        names |= {i: c.name for i, c in pdo.by_id.items()}
    summary: dict[str, Any] = {
        "ok": bool(ctrl) and bool(plant) and ctrl_rc == 0 and plant_rc == 0,
        "run_dir": str(run_dir),
        "mode": "lockstep" if args.lockstep else "realtime",
        "law": args.law,
        "plant_model": args.model,
        "bus": {k: bus_cfg.get(k) for k in BUS_FLAGS},
        "faults_active": (plant or {}).get("faults_active", []),
        "faults_injected": (plant or {}).get("faults_injected", {}),
        "model_error": args.model_error or 0.0,
        "exit_codes": {"controller": ctrl_rc, "plant": plant_rc},
        "profile": args.profile,
        "frames_on_bus": {names.get(i, hex(i)): n for i, n in sorted(monitor.counts.items())},
    }
    if ctrl:
        summary["controller"] = {k: ctrl[k] for k in ("cycles", "overruns_missed_cycles",
                                                      "final_state", "fault", "realtime",
                                                      "cpu_percent_of_one_core",
                                                      "frames", "lyapunov", "timing_us")}
    if plant:
        summary["plant"] = {k: plant[k] for k in ("steps", "sim_time_s",
                                                  "encoder_to_torque_latency_us",
                                                  "torque_frames_accepted", "torque_frames_lost",
                                                  "rejected", "watchdog_trips", "realtime",
                                                  "cpu_percent_of_one_core")}
    trace_path = run_dir / "controller_trace.csv"
    if trace_path.exists():
        header, tr = _load_csv(trace_path)
        if tr.size and len(tr) > 10:
            c = {name: i for i, name in enumerate(header)}
            t = tr[:, c["t"]]
            q = tr[:, [c["q1"], c["q2"]]]
            qref = tr[:, [c["q1d"], c["q2d"]]]
            tau = tr[:, [c["tau1"], c["tau2"]]]
            period = 1.0 / float(ctrl.get("rate_hz", 1000.0)) if ctrl else 1e-3
            summary["tracking"] = tracking_metrics(t, q, qref, tau, period)
            kf = tr[:, [c["kfuzz1"], c["kfuzz2"]]] if args.law != "smc" else None
            tracking_figures(run_dir, f"HIL {args.law}", t, q, qref, tau, kf,
                             tr[:, [c["s1"], c["s2"]]])
    timing_path = run_dir / "controller_timing.csv"
    if timing_path.exists():
        header, tm = _load_csv(timing_path)
        if tm.size:
            c = {name: i for i, name in enumerate(header)}
            lat = None
            if (run_dir / "plant_trace.csv").exists():
                ph, pt = _load_csv(run_dir / "plant_trace.csv")
                lat = pt[:, ph.index("latency_us")] if pt.size else None
            timing_figure(run_dir, tm[:, c["lateness_us"]], tm[:, c["period_us"]], lat,
                          tm[:, c["missed"]])
    write_json_atomic(run_dir / "summary.json", summary)
    return summary


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return dict(json.loads(path.read_text()))
    except (OSError, ValueError):
        return {}


def _fmt(stats: dict[str, Any] | None, key: str) -> str:
    if not stats or key not in stats:
        return "-"
    return f"{stats[key]:.1f}"


def print_summary(s: dict[str, Any]) -> None:
    c = s.get("controller", {})
    p = s.get("plant", {})
    t = c.get("timing_us", {})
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
    fr = c.get("frames", {})
    rej = sum(fr.get("rejected", {}).values()) if fr else "-"
    print(f"frames: encoder accepted {fr.get('encoder_accepted', '-')}, lost "
          f"{fr.get('encoder_lost', '-')}, rejected {rej}; torque accepted by plant "
          f"{p.get('torque_frames_accepted', '-')}; plant watchdog trips "
          f"{p.get('watchdog_trips', '-')} (one is expected at the end: the controller stops "
          "first)")
    cpu_c = c.get("cpu_percent_of_one_core", "-")
    cpu_p = p.get("cpu_percent_of_one_core", "-")
    print(f"real-time: controller {c.get('realtime', {})}; CPU: controller {cpu_c} %, plant "
          f"{cpu_p} % of one core")
    print(f"run folder: {s['run_dir']}  (summary.json, bus.log, *.csv, *.png)")
