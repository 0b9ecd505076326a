"""``uwarm-controller``: the fixed-rate SM-PIDFC controller node on a CAN bus."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace

from controller.config import ControllerConfig, load_controller_config, with_model_error
from controller.laws import LAWS
from controller.node import ControllerNode
from uwarm_common.cli_support import (
    FEEDBACK_PERIODS,
    FRACTION,
    MAX_FEEDBACK_TIMEOUT_PERIODS,
    RATE_HZ,
    add_role_arguments,
    check_limit,
    parser_with_bus,
    role_overrides,
    serve,
)


def build_parser() -> argparse.ArgumentParser:
    p = parser_with_bus("uwarm-controller", "Fixed-rate sliding-mode controller of the "
                        "underwater arm: reads ENCODER_FEEDBACK, writes TORQUE_COMMAND.")
    add_role_arguments(p, "stop after this many seconds of cycles")
    p.add_argument("--law", choices=LAWS, help="control law (overrides the config)")
    p.add_argument("--rate", type=RATE_HZ, help="control rate [Hz] (default 1000)")
    p.add_argument("--enable-on-start", action="store_true",
                   help="go ACTIVE on the first healthy feedback (else wait for ENABLE)")
    p.add_argument("--no-phase-lock", action="store_true",
                   help="free-running deadlines (default: wake-ups phase-locked to feedback "
                        "arrival, CANopen SYNC-consumer style)")
    p.add_argument("--feedback-timeout", type=FEEDBACK_PERIODS, metavar="PERIODS",
                   help="feedback older than this many periods faults the controller (3)")
    p.add_argument("--model-error", type=FRACTION, metavar="FRACTION",
                   help="offset the nominal model by +-FRACTION (e.g. 0.3: masses and drag "
                        "+30 %%, added mass and friction -30 %%)")
    return p


def configure(args: argparse.Namespace) -> ControllerConfig:
    cfg = load_controller_config(args.config)
    changes = role_overrides(args)
    if args.law:
        changes["law"] = replace(cfg.law, law=args.law)
    if args.rate is not None:
        changes["rate_hz"] = args.rate
    if args.enable_on_start:
        changes["enable_on_start"] = True
    if args.no_phase_lock:
        changes["phase_lock"] = False
    if args.feedback_timeout is not None:
        changes["feedback_timeout_periods"] = args.feedback_timeout
    if args.model_error is not None:
        changes["nominal"] = with_model_error(cfg.nominal, args.model_error)
    cfg = replace(cfg, **changes)  # type: ignore[arg-type]
    check_limit("feedback_timeout_periods", cfg.feedback_timeout_periods, 1,
                MAX_FEEDBACK_TIMEOUT_PERIODS, "periods", low_open=False)
    return cfg


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    node = serve(args, lambda: configure(args),
                 lambda cfg, codec, bus: ControllerNode(cfg, bus, codec,
                                                      run_dir=args.run_dir))
    s = node.summary()
    late = s["timing_us"]["wake_lateness"]
    print(json.dumps({"cycles": s["cycles"], "missed": s["overruns_missed_cycles"],
                      "lateness_p99_us": late.get("p99"), "state": s["final_state"],
                      "fault": s["fault"]}), file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
