"""Both nodes in one process on python-can's ``virtual`` bus, lockstep, one thread.

The real node code (codec, state machines, handshake) end to end, as fast as the two nodes
compute: their lockstep polls are interleaved, so no thread hand-off costs a period.
"""

from __future__ import annotations

import time
import uuid
from dataclasses import replace

from controller.config import ControllerConfig
from controller.node import ControllerNode
from plant_emulator.hardware.dbc import DbcPlantIO
from plant_emulator.lockstep import LockstepFace
from plant_emulator.node import PlantNode, PlantNodeConfig
from uwarm_common.bus import open_bus
from uwarm_common.codec import load_codec
from uwarm_common.protocol import State
from uwarm_common.timing import RealtimeConfig

NO_RT = RealtimeConfig(enabled=False)


def latched(pnode: PlantNode, cnode: ControllerNode) -> bool:
    """The plant's torque stream is latched on a changed epoch (it takes no frame until an
    operator RESET) and the controller is stopped: a lockstep pair never advances again.
    (A second talker alone zeroes the torque, but the plant still steps.)"""
    io = pnode.io
    return isinstance(io, DbcPlantIO) and io.hw.epoch_changed \
        and cnode.sup.state in (State.FAULT, State.ESTOP)


def run_lockstep_virtual(ctrl: ControllerConfig, plant: PlantNodeConfig, duration: float,
                         timeout: float = 300.0) -> tuple[ControllerNode, PlantNode]:
    channel = f"uwarm-{uuid.uuid4().hex[:8]}"
    codec = load_codec(ctrl.dbc or None)
    ctrl = replace(ctrl, lockstep=True, enable_on_start=True, realtime=NO_RT)
    plant = replace(plant, lockstep=True, duration_s=duration, realtime=NO_RT)
    cbus = open_bus(interface="virtual", channel=channel)
    pbus = open_bus(interface="virtual", channel=channel)
    cnode = ControllerNode(ctrl, cbus, codec)
    pnode = PlantNode(plant, pbus, codec)
    plant_task = LockstepFace(pnode)
    try:
        # one thread, the two lockstep loops interleaved: no thread hand-offs per period
        plant_task.begin()
        cnode.begin()
        deadline = time.monotonic() + timeout
        while pnode.runner.lockstep_poll(plant_task, 0.0):
            cnode.runner.lockstep_poll(cnode, 0.0)
            if latched(pnode, cnode):
                break  # stopped safe: nothing advances until an operator RESET
            if time.monotonic() > deadline:
                raise TimeoutError("lockstep run did not finish")
        cnode.shutdown_output()
    finally:
        cbus.shutdown()
        pbus.shutdown()
    return cnode, pnode
