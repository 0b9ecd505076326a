"""Both nodes in one process on python-can's ``virtual`` bus (threads), lockstep.

The quickest way to run the real node code end to end; tests and benchmarks use it.
"""

from __future__ import annotations

import threading
import uuid
from dataclasses import replace

from controller.config import ControllerConfig
from controller.node import ControllerNode
from plant_emulator.node import PlantNode, PlantNodeConfig
from uwarm_common.bus import open_bus
from uwarm_common.codec import load_codec
from uwarm_common.timing import RealtimeConfig

NO_RT = RealtimeConfig(enabled=False)


def run_lockstep_virtual(ctrl: ControllerConfig, plant: PlantNodeConfig, duration: float,
                         timeout: float = 300.0) -> tuple[ControllerNode, PlantNode]:
    channel = f"uwarm-{uuid.uuid4().hex[:8]}"
    codec = load_codec(ctrl.dbc or None)
    ctrl = replace(ctrl, lockstep=True, enable_on_start=True, realtime=NO_RT)
    plant = replace(plant, lockstep=True, duration_s=duration, realtime=NO_RT)
    cbus = open_bus(interface="virtual", channel=channel)
    pbus = open_bus(interface="virtual", channel=channel)
    cnode = ControllerNode(ctrl, cbus, codec, capacity=int(duration * ctrl.rate_hz) + 2000)
    pnode = PlantNode(plant, pbus, codec, capacity=int(duration * plant.plant.rate_hz) + 2000)
    errors: list[BaseException] = []

    def guarded(fn):
        def run() -> None:
            try:
                fn()
            except BaseException as exc:  # noqa: BLE001 - re-raised in the caller
                errors.append(exc)
        return run

    ct = threading.Thread(target=guarded(cnode.run), daemon=True)
    pt = threading.Thread(target=guarded(pnode.run), daemon=True)
    ct.start()
    pt.start()
    pt.join(timeout)
    cnode.stop()
    ct.join(10)
    cbus.shutdown()
    pbus.shutdown()
    if errors:
        raise errors[0]
    if pt.is_alive():
        raise TimeoutError("lockstep run did not finish")
    return cnode, pnode
