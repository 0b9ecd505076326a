"""What the bus scenarios share (each runs as a script inside an isolated namespace)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can

from uwarm_common.sockets import grow_receive_buffer, socket_of
from uwarm_hil.launch.processes import terminate

BUS = ["-i", "udp_multicast"]

HOST_EXIT = 75  # host_gate.HOST_EXIT: the host did not let this scenario run in real time
# the faults a host that cannot keep real time makes a pair stop with (FaultReason values):
# FEEDBACK_STALE, OVERRUN, TRACKING_LIMIT, SATURATION_LIMIT, PLANT_WATCHDOG, PLANT_LAGGING
HOST_FAULTS = frozenset({1, 8, 9, 10, 11, 12})


def host_exit(why: str) -> None:
    """A step that needs real time could not be made: exit HOST_EXIT.  The test retries or
    skips only if its own measurements show the host broke real time; else it fails."""
    print(f"needs real time: {why}", file=sys.stderr)
    sys.exit(HOST_EXIT)


def roomy_receive_buffer(bus: can.BusABC) -> None:
    """The logger must not lose frames when this machine is loaded: a 8 MB socket buffer."""
    grow_receive_buffer(socket_of(bus), 8 << 20)


def keyed_scenario(out: Path) -> tuple[dict[str, str], can.BusABC]:
    """``out`` made, a fresh operator key in it, the environment that hands it to every node
    and tool ($UWARM_KEY_FILE), and this scenario's own bus (a roomy buffer)."""
    from uwarm_common.bus import open_bus

    out.mkdir(parents=True, exist_ok=True)
    _, env = operator_key_env(out)
    bus = open_bus(interface="udp_multicast")
    roomy_receive_buffer(bus)
    return env, bus


def pump_until(pump: Callable[[], None], predicate: Callable[[], bool], what: str,
               patience_s: float) -> None:
    """Read the bus (``pump``) until ``predicate`` holds; a scenario failure after
    ``patience_s``."""
    end = time.monotonic() + patience_s
    while not predicate():
        if time.monotonic() > end:
            raise SystemExit(f"timed out waiting for: {what}")
        pump()


def stop_processes(*procs: subprocess.Popen[Any]) -> None:
    """In order: SIGTERM each node still running and wait for it (20 s, then SIGKILL)."""
    for proc in procs:
        terminate(proc, 20.0)


# ------------------------------------------------ a keyed lockstep pair, recorded (XCP, operator)
def operator_key_file(out: Path) -> tuple[bytes, Path]:
    """A fresh operator key, and the file in ``out`` (mode 600) that holds it."""
    key = os.urandom(16)
    path = out / "operator.key"
    path.write_bytes(key)
    path.chmod(0o600)
    return key, path


def operator_key_env(out: Path) -> tuple[bytes, dict[str, str]]:
    """A fresh operator key in ``out``, and the environment that gives it to the nodes and
    tools started with it ($UWARM_KEY_FILE)."""
    key, path = operator_key_file(out)
    return key, dict(os.environ, UWARM_KEY_FILE=str(path))


class Recording:
    """The isolated bus recorded to ``out``/bus.log, and fed to ``listeners``, until closed."""

    def __init__(self, out: Path, *listeners: can.Listener) -> None:
        from uwarm_common.bus import open_bus

        self.bus = open_bus(interface="udp_multicast")
        roomy_receive_buffer(self.bus)
        self.writer = can.Logger(str(out / "bus.log"))
        self.notifier = can.Notifier(self.bus, [self.writer, *listeners], timeout=0.05)

    def close(self) -> None:
        self.notifier.stop()
        self.writer.stop()
        self.bus.shutdown()


def lockstep_pair(common: list[str], env: dict[str, str], *controller_flags: str) -> tuple[
        subprocess.Popen[str], subprocess.Popen[str]]:
    """The controller (its stderr kept) and the plant, in lockstep with limits wider than a
    loaded machine's stalls (these scenarios are about commands, not timing)."""
    ctrl = subprocess.Popen([sys.executable, "-m", "controller.cli", *common, *controller_flags,
                             "--feedback-timeout", "1000"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    plant = subprocess.Popen([sys.executable, "-m", "plant_emulator.cli", *common,
                              "--watchdog-ms", "1000"], env=env, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL, text=True)
    return ctrl, plant


def wait_until(predicate: Callable[[], bool], seconds: float) -> bool:
    """Poll ``predicate`` (another thread makes it true) for up to ``seconds``."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.02)
    return predicate()
