"""The stop order: controller first (DISABLE, SIGTERM, its zero-torque frames awaited on the
bus), then the plant."""

from __future__ import annotations

import argparse
import subprocess

import can

from uwarm_common.codec import Codec
from uwarm_common.protocol import OpCommand
from uwarm_common.secoc import load_key
from uwarm_hil.bus.monitor import LiveMonitor
from uwarm_hil.bus.operator import OperatorLink
from uwarm_hil.launch.processes import stop_process, wait_until
from uwarm_hil.launch.supervise import Outcome

ZERO_TORQUE_WAIT_S = 3.0


def operator_key(args: argparse.Namespace) -> bytes | None:
    """The controller's operator key, for the launcher's own commands (checked already)."""
    path = getattr(args, "limits", {}).get("operator_key", {}).get("controller")
    return load_key(path) if path else None


def stop_nodes(args: argparse.Namespace, bus: can.BusABC, codec: Codec, monitor: LiveMonitor,
               ctrl: subprocess.Popen[bytes] | None, plant: subprocess.Popen[bytes] | None,
               outcome: Outcome) -> None:
    """Controller first (its last frames are zero torque, awaited on the bus), then plant."""
    zero_before = monitor.zero_torque_frames
    if ctrl is not None:
        if ctrl.poll() is None and not args.lockstep:
            try:  # end of motion: drives off, then stop (with the controller's key, if any)
                OperatorLink(bus, codec, operator_key(args)).send(OpCommand.DISABLE)
            except can.CanError as exc:
                outcome.problems.append(f"could not send DISABLE: {exc}")
        was_running = ctrl.poll() is None
        stop_process(ctrl, outcome.problems, "controller")
        # (the DBC profile's TORQUE_COMMAND; CiA 402 drives get their controlword instead)
        if was_running and outcome.reached_active and args.profile == "dbc" and not wait_until(
                lambda: monitor.zero_torque_frames > zero_before, ZERO_TORQUE_WAIT_S):
            outcome.problems.append("the controller's final zero-torque frames were not seen "
                                    "on the bus")
    if plant is not None:
        stop_process(plant, outcome.problems, "plant")
