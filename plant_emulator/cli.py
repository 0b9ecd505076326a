"""``uwarm-plant``: the emulated underwater arm on a CAN bus."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import can

from plant_emulator.hardware.cia402 import Cia402Options
from plant_emulator.node import PlantNode, PlantNodeConfig
from uwarm_common.arm_model import MODELS
from uwarm_common.cia402_pdo import EDS_PATH
from uwarm_common.cli_support import (
    CURRENT_M_S,
    MAX_WATCHDOG_MS,
    NODE_DURATION,
    NOISE_COUNTS,
    PROBABILITY,
    SUBSTEPS,
    WATCHDOG_MS,
    add_profile_argument,
    check_limit,
    node_frame_key,
    node_parser,
    run_node,
    with_role_flags,
)
from uwarm_common.codec import Codec
from uwarm_common.config import ConfigError, build, load_toml


def build_parser() -> argparse.ArgumentParser:
    p = node_parser("uwarm-plant", "Plant emulator: integrates the underwater arm, sends "
                    "ENCODER_FEEDBACK, applies TORQUE_COMMAND.",
                    "stop after this many simulated seconds")
    p.add_argument("--model", choices=MODELS, help="arm model structure")
    p.add_argument("--watchdog-ms", type=WATCHDOG_MS, help="torque watchdog [ms] (default 20)")
    p.add_argument("--substeps", type=SUBSTEPS, help="RK4 steps per period (default 5)")
    p.add_argument("--drop-rate", type=PROBABILITY, help="inject frame loss (probability)")
    p.add_argument("--current", type=CURRENT_M_S, metavar="M_PER_S", help="constant ocean current")
    add_profile_argument(p, "two CANopen CiA 402 drives (node IDs 1, 2)")
    p.add_argument("--eds", help="cia402: the drives' EDS (default eds/uwarm_cia402_joint.eds)")
    p.add_argument("--drive-fault-at", type=float, metavar="SECONDS",
                   help="cia402, inject: drive 2 faults (EMCY 0x5000) at this simulated time")
    p.add_argument("--heartbeat-stop-at", type=float, metavar="SECONDS",
                   help="cia402, inject: drive 2's heartbeat stops at this simulated time")
    p.add_argument("--encoder-noise", type=NOISE_COUNTS, metavar="COUNTS",
                   help="encoder noise (std)")
    p.add_argument("--log-room-s", type=NODE_DURATION, metavar="SECONDS",
                   help="make room in the logs for this many seconds of periods before the "
                        "loop (no log grows inside a run that long; it still ends when "
                        "stopped; default: --duration)")
    return p


def configure(args: argparse.Namespace) -> PlantNodeConfig:
    if args.profile == "cia402" and args.eds and not Path(args.eds).is_file():
        raise ConfigError(f"EDS not found: {args.eds}")  # before the bus is opened
    cfg = PlantNodeConfig()
    if args.config:
        cfg = build(PlantNodeConfig, load_toml(args.config), source=args.config)
    plant = cfg.plant
    if args.model:
        plant = replace(plant, model=args.model)
    if args.substeps is not None:
        plant = replace(plant, substeps=args.substeps)
    if args.current is not None:
        plant = replace(plant, current=replace(plant.current, speed=args.current))
    if args.encoder_noise is not None:
        plant = replace(plant, encoder_noise_counts=args.encoder_noise)
    changes: dict[str, object] = {"plant": plant}
    faults = cfg.faults
    if args.drop_rate is not None:
        faults = replace(faults, bus=replace(faults.bus, drop_rate=args.drop_rate))
    changes["faults"] = faults
    if args.watchdog_ms is not None:
        changes["watchdog_ms"] = args.watchdog_ms
    if args.log_room_s is not None:
        changes["log_room_s"] = args.log_room_s
    cfg = with_role_flags(cfg, args, changes)
    check_limit("watchdog_ms", cfg.watchdog_ms, 0.0, MAX_WATCHDOG_MS, "ms")
    if args.profile == "cia402" and cfg.lockstep:
        check_cia402_lockstep_faults(cfg)
    return cfg


def check_cia402_lockstep_faults(cfg: PlantNodeConfig) -> None:
    """CiA 402 lockstep steps on the SYNC that follows an RPDO to each drive, and TPDOs carry
    no counter: a lost PDO would stall the exchange, a duplicated one be taken for the next
    answer.  Those two are for real time; delay and reorder are real-time faults in both
    profiles (no-ops in lockstep), corruption works in both."""
    b = cfg.faults.bus
    lossy = [name for name, v in (("drop_rate", b.drop_rate),
                                  ("duplicate_rate", b.duplicate_rate)) if v]
    if lossy:
        raise ConfigError(f"{' and '.join(lossy)} with --profile cia402 --lockstep: the CiA 402 "
                          "lockstep needs a bus that neither loses nor duplicates frames; "
                          "run these faults in real time")


def make_node(args: argparse.Namespace, cfg: PlantNodeConfig, codec: Codec,
              bus: can.BusABC) -> PlantNode:
    if args.profile == "dbc":
        return PlantNode(cfg, bus, codec, run_dir=args.run_dir, frame_key=node_frame_key(args))
    options = Cia402Options(eds=args.eds or str(EDS_PATH),
                            drive_fault_at_s=-1.0 if args.drive_fault_at is None
                            else args.drive_fault_at,
                            heartbeat_stop_at_s=-1.0 if args.heartbeat_stop_at is None
                            else args.heartbeat_stop_at)
    return PlantNode(cfg, bus, codec, run_dir=args.run_dir, cia402=options)


def main(argv: list[str] | None = None) -> int:
    node = run_node(build_parser(), argv, configure, make_node)
    s = node.summary()
    print(json.dumps({"steps": s["steps"], "latency_p99_us":
                      s["encoder_to_torque_latency_us"].get("p99"),
                      "watchdog_trips": s["watchdog_trips"]}), file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
