"""An in-process lockstep pair (virtual CAN) with the controller's XCP slave attached, and
an XCP master on a third bus handle: every frame crosses python-can, one thread, no clock."""

from __future__ import annotations

import uuid
from dataclasses import replace
from pathlib import Path

import can
import numpy as np

from controller.config import ControllerConfig
from controller.node import ControllerNode
from controller.xcp.link import DEFAULT_IDS, attach
from plant_emulator.lockstep import LockstepFace
from plant_emulator.node import PlantNode, PlantNodeConfig
from tests.xcp.master import Master
from tests.xcp.slave_fixture import KEY
from uwarm_common.bus import open_bus
from uwarm_common.codec import load_codec
from uwarm_hil.simulation.inprocess import NO_RT

CODEC = load_codec()
RX, TX = DEFAULT_IDS
NEVER_RESEND_MS = 1e6  # the config's upper limit: 1000 s


class Pair:
    def __init__(self, run_dir: Path, xcp: bool = True, enable: bool = True,
                 cfg: ControllerConfig | None = None, record: bool = False) -> None:
        """``record``: every frame of the bus, in the order it carried them, in
        ``run_dir/bus.log`` (as the isolated bus's recorder writes it)."""
        self.channel = channel = uuid.uuid4().hex
        ctrl = replace(cfg or ControllerConfig(), lockstep=True, enable_on_start=enable,
                       realtime=NO_RT)
        # one thread steps both nodes over virtual CAN: no frame is ever lost, so the plant's
        # lockstep re-send (after 1 s without its reply) could only answer a stall of the
        # host, and the re-sent frame is a cycle more, which the run compared with would not
        # have (test_pyxcp failed so, at load 10-20, torques differing before the change)
        plant = PlantNodeConfig(lockstep=True, duration_s=60.0, realtime=NO_RT,
                                lockstep_resend_ms=NEVER_RESEND_MS)
        run_dir.mkdir(parents=True, exist_ok=True)
        self.ctrl = ControllerNode(ctrl, open_bus(interface="virtual", channel=channel), CODEC,
                                   run_dir=run_dir)
        self.plant = PlantNode(plant, open_bus(interface="virtual", channel=channel), CODEC,
                               run_dir=run_dir)
        self.link = attach(self.ctrl, CODEC, DEFAULT_IDS, run_dir) if xcp else None
        if self.link is not None:
            self.link.slave.key = KEY  # the operator key (a key file in the real node)
        self.bus = open_bus(interface="virtual", channel=channel)
        # a handle of its own sees every other handle's frames (the master's too) in the
        # order they were sent: the bus's order, on one thread
        self.recorder = open_bus(interface="virtual", channel=channel) if record else None
        self.log = can.Logger(str(run_dir / "bus.log")) if record else None
        self.face = LockstepFace(self.plant)
        self.face.begin()
        self.ctrl.begin()
        self.dtos: list[tuple[int, bytes]] = []  # (controller cycles when seen, DTO)
        self.master = Master(self.transact)

    def step(self) -> None:
        self.plant.runner.lockstep_poll(self.face, 0.0)
        self.ctrl.runner.lockstep_poll(self.ctrl, 0.0)
        self._collect()

    def run_to(self, cycles: int) -> None:
        while self.ctrl.runner.cycles < cycles:
            self.step()

    def run_to_reference_time(self, t: float) -> None:
        """Until the next cycle that steps the law is the one at reference time ``t`` (the
        cycle index of a run depends on its start-up, its reference time does not)."""
        target = round(t / self.ctrl.period)
        while self.ctrl.core.ref_cycles < target:
            self.step()

    def _collect(self) -> list[bytes]:
        if self.recorder is not None and self.log is not None:
            frame = self.recorder.recv(0.0)
            while frame is not None:
                self.log(frame)
                frame = self.recorder.recv(0.0)
        cto = []
        msg = self.bus.recv(0.0)
        while msg is not None:
            if msg.arbitration_id == TX:
                data = bytes(msg.data)
                if data[0] >= 0xFC:
                    cto.append(data)
                else:
                    self.dtos.append((self.ctrl.runner.cycles, data))
            msg = self.bus.recv(0.0)
        return cto

    def transact(self, packet: bytes) -> list[bytes]:
        """Send one command; step the pair until the slave has handled it."""
        assert self.link is not None
        done = self.link.slave.commands + 1
        self.bus.send(can.Message(arbitration_id=RX, data=packet, is_extended_id=False))
        answers: list[bytes] = []
        for _ in range(100):
            self.step_collecting(answers)
            if self.link.slave.commands >= done:
                break
        self.step_collecting(answers)  # the frames it sent are read now
        return answers

    def step_collecting(self, answers: list[bytes]) -> None:
        self.plant.runner.lockstep_poll(self.face, 0.0)
        self.ctrl.runner.lockstep_poll(self.ctrl, 0.0)
        answers += self._collect()

    def close(self) -> None:
        self.ctrl.shutdown_output()
        self.ctrl.save(self.ctrl.trace.path.parent if self.ctrl.trace.path else ".")
        self._collect()  # the shutdown's frames
        if self.recorder is not None and self.log is not None:
            self.log.stop()
            self.recorder.shutdown()
        self.bus.shutdown()
        self.ctrl.bus.shutdown()
        self.plant.bus.shutdown()


def assert_same_torques(ta: np.ndarray, other: Path, t_change: float) -> None:
    """Row for row by reference time; and the change acted at ``t_change``."""
    tb = np.genfromtxt(other / "controller_trace.csv", delimiter=",", names=True)
    common = np.intersect1d(ta["t"], tb["t"])
    assert common.size > 100 and common.max() > t_change + 0.1
    a = ta[np.isin(ta["t"], common)]
    b = tb[np.isin(tb["t"], common)]
    differ = np.flatnonzero((a["tau1"] != b["tau1"]) | (a["tau2"] != b["tau2"]))
    assert differ.size == 0, f"first differing t {a['t'][differ[0]]}, change at {t_change}"
