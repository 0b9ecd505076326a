"""``uwarm-controller``: the fixed-rate SM-PIDFC controller node on a CAN bus."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import can

from controller.cia402_hardware import Cia402ControllerHardware, default_object_dictionaries
from controller.config import ControllerConfig, load_controller_config, with_nominal_error
from controller.contract import Sampling
from controller.laws import LAWS
from controller.node import ControllerNode
from uwarm_common.cia402_pdo import PDO_DBC_PATH
from uwarm_common.cli_support import (
    FEEDBACK_PERIODS,
    MAX_FEEDBACK_TIMEOUT_PERIODS,
    RATE_HZ,
    add_nominal_error,
    add_profile_argument,
    check_limit,
    node_frame_key,
    node_parser,
    number,
    run_node,
    with_role_flags,
)
from uwarm_common.codec import Codec
from uwarm_common.config import ConfigError
from uwarm_common.plain_codec import load_plain_codec
from uwarm_common.secoc import operator_key


def build_parser() -> argparse.ArgumentParser:
    p = node_parser("uwarm-controller", "Fixed-rate sliding-mode controller of the underwater "
                    "arm: reads ENCODER_FEEDBACK, writes TORQUE_COMMAND.",
                    "stop after this many seconds of cycles")
    p.add_argument("--law", choices=LAWS, help="control law (overrides the config)")
    p.add_argument("--rate", type=RATE_HZ, help="control rate [Hz] (default 1000)")
    p.add_argument("--enable-on-start", action="store_true",
                   help="go ACTIVE on the first healthy feedback (else wait for ENABLE)")
    p.add_argument("--no-phase-lock", action="store_true",
                   help="free-running deadlines (default: wake-ups phase-locked to feedback "
                        "arrival, CANopen SYNC-consumer style)")
    p.add_argument("--feedback-timeout", type=FEEDBACK_PERIODS, metavar="PERIODS",
                   help="feedback older than this many periods faults the controller (3)")
    add_profile_argument(p, "CANopen CiA 402 drives (node IDs 1, 2) in cyclic synchronous "
                            "torque mode")
    p.add_argument("--eds", action="append", metavar="EDS_OR_DCF",
                   help="cia402: the drives' EDS/DCF (once for both, or once per node in "
                        "node-ID order; default: the emulator's eds/uwarm_cia402_joint.eds)")
    p.add_argument("--heartbeat-ms", type=int, default=100,
                   help="cia402: heartbeat time written to the drives (100); a drive silent "
                        "for 3 times this (lockstep: 2 s at least) faults the controller")
    p.add_argument("--boot-timeout", type=number(0.0, 3600.0, low_open=True, unit="s"),
                   default=30.0, metavar="S",
                   help="cia402: how long to wait for both drives' first heartbeat (30 s; "
                        "`uwarm-hil run` gives its --startup-timeout: it starts the drives "
                        "after the controller)")
    p.add_argument("--xcp", action="store_true",
                   help="serve XCP on CAN (measure and calibrate this controller; "
                        "`uwarm-hil a2l` prints its A2L; calibration needs --key-file)")
    p.add_argument("--xcp-ids", type=xcp_ids, default=None, metavar="RX,TX",
                   help="XCP's CAN IDs, master->slave and slave->master (0x7E0,0x7E1); "
                        "refused if the DBC uses one")
    add_nominal_error(p)
    return p


def xcp_ids(text: str) -> tuple[int, int]:
    try:
        rx, tx = (int(part, 0) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected two IDs, e.g. 0x7E0,0x7E1") from None
    return rx, tx


def check_profile(args: argparse.Namespace) -> None:
    """The cia402 flags, checked before the bus is opened."""
    if (args.xcp or args.xcp_ids) and args.profile != "dbc":
        raise ConfigError("--xcp: only with the dbc profile (not --profile cia402)")
    if args.profile != "cia402":
        return
    if not 10 <= args.heartbeat_ms <= 10000:
        raise ConfigError(f"--heartbeat-ms {args.heartbeat_ms}: expected 10..10000")
    for od in default_object_dictionaries(args.eds):
        if not Path(od).is_file():
            raise ConfigError(f"EDS/DCF not found: {od}")


def configure(args: argparse.Namespace) -> ControllerConfig:
    check_profile(args)
    cfg = load_controller_config(args.config)
    changes: dict[str, object] = {}
    if args.law:
        changes["law"] = replace(cfg.law, law=args.law)
    if args.rate is not None:
        changes["rate_hz"] = args.rate
    if args.enable_on_start:
        changes["enable_on_start"] = True
    if args.no_phase_lock or args.profile == "cia402":
        changes["phase_lock"] = False  # cia402: we are the SYNC producer
    if args.feedback_timeout is not None:
        changes["feedback_timeout_periods"] = args.feedback_timeout
    if args.nominal_error is not None:
        changes["nominal"] = with_nominal_error(cfg.nominal, args.nominal_error)
    cfg = with_role_flags(cfg, args, changes)
    check_limit("feedback_timeout_periods", cfg.feedback_timeout_periods, 1,
                MAX_FEEDBACK_TIMEOUT_PERIODS, "periods", low_open=False)
    return cfg


LOCKSTEP_HEARTBEAT_TIMEOUT_MS = 2000
# lockstep polls for a frame 50 ms at a time: a check counts at most that plus 0.1 s of
# silence (the DBC profile's lockstep feedback rule), so only time spent waiting counts
LOCKSTEP_STALL_CAP_NS = 150_000_000


def make_node(args: argparse.Namespace, cfg: ControllerConfig, codec: Codec,
              bus: can.BusABC) -> ControllerNode:
    hardware = None
    if args.profile == "cia402":
        ods = default_object_dictionaries(args.eds)
        pdo = load_plain_codec(PDO_DBC_PATH)
        period_ns = round(1e9 / cfg.rate_hz)
        # lockstep: wall-clock stalls of a shared machine must not change a repeatable run;
        # like the DBC profile's 1 s feedback timeout there, only a gone drive faults
        heartbeat_timeout = max(3 * args.heartbeat_ms, LOCKSTEP_HEARTBEAT_TIMEOUT_MS) \
            if cfg.lockstep else 3 * args.heartbeat_ms

        def hardware() -> Cia402ControllerHardware:
            return Cia402ControllerHardware(bus, codec, pdo, ods, period_ns, args.heartbeat_ms,
                                            heartbeat_timeout, boot_timeout_s=args.boot_timeout,
                                            key=operator_key(cfg.key_file),
                                            stall_cap_ns=LOCKSTEP_STALL_CAP_NS
                                            if cfg.lockstep else 0,
                                            sampling=Sampling.of(cfg))
    node = ControllerNode(cfg, bus, codec, run_dir=args.run_dir, hardware=hardware,
                          frame_key=node_frame_key(args))
    if args.xcp or args.xcp_ids:
        from controller.xcp.link import DEFAULT_IDS, attach

        attach(node, codec, args.xcp_ids or DEFAULT_IDS, args.run_dir)
    return node


def main(argv: list[str] | None = None) -> int:
    node = run_node(build_parser(), argv, configure, make_node)
    if node.setup_error:
        print(f"error: {node.setup_error}", file=sys.stderr)
        return 1
    s = node.summary()
    late = s["timing_us"]["wake_lateness"]
    print(json.dumps({"cycles": s["cycles"], "missed": s["overruns_missed_cycles"],
                      "lateness_p99_us": late.get("p99"), "state": s["final_state"],
                      "fault": s["fault"]}), file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
