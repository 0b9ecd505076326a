"""The CiA 402 drives' bring-up side: each joint a CANopen node (the ``canopen`` library's
``LocalNode`` with the project's EDS) for NMT, the SDO server (the master configures the
drive through it), the heartbeat producer and EMCY.  The library runs without a notifier
thread: the cyclic path (``cia402_link``) hands it every frame that is not SYNC, PDO or the
operator's (``notify``).

PDOs are served only in NMT OPERATIONAL and only with the mapping of ``cia402_pdo``: on the
switch to OPERATIONAL each drive checks what the master wrote into its 0x14xx/0x16xx/0x18xx/
0x1Axx entries and its mode, and refuses (fault + EMCY 0x8200) a layout it cannot serve.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
import canopen

from plant_emulator.drives.cia402 import EmulatedDrive
from uwarm_common import cia402, cia402_pdo
from uwarm_common.cia402_pdo import NODE_IDS

EMCY_PDO_CONFIG = 0x8200  # protocol error: a PDO layout this drive cannot serve
NMT_OPERATIONAL = "OPERATIONAL"


def _od(node: canopen.LocalNode, index: int, sub: int | None = None) -> int:
    obj: Any = node.sdo[index]
    return int(obj.raw if sub is None else obj[sub].raw)


class Cia402Drives:
    def __init__(self, bus: can.BusABC, eds: str | Path) -> None:
        self.network = canopen.Network(bus)  # fed by ``notify``; no notifier thread
        self.nodes: list[canopen.LocalNode] = []
        self.drives: list[EmulatedDrive] = []
        for nid in NODE_IDS:
            node = self.network.create_node(nid, str(eds))
            self.nodes.append(node)
            node.add_write_callback(self._make_on_write(len(self.drives)))
            self.drives.append(EmulatedDrive(_od(node, cia402.RATED_TORQUE),
                                             _od(node, cia402.MAX_TORQUE),
                                             _od(node, cia402.QUICK_STOP_OPTION)))
        self.counts_per_rev = _od(self.nodes[0], cia402.ENCODER_RESOLUTION, 1) \
            // max(1, _od(self.nodes[0], cia402.ENCODER_RESOLUTION, 2))
        self.library_ids = {0} | {cia402_pdo.SDO_RX_BASE + nid for nid in NODE_IDS}
        self.own_ids = {base + nid for nid in NODE_IDS for base in (
            cia402_pdo.EMCY_BASE, cia402_pdo.HEARTBEAT_BASE, cia402_pdo.SDO_TX_BASE)}
        self.operational = [False, False]
        self.refused = ["", ""]  # why a drive refused its configuration
        self.library_frames = 0
        self.emcy_sent = 0

    def _make_on_write(self, joint: int) -> Callable[..., None]:
        def on_write(index: int, subindex: int, od: Any, data: bytes) -> None:
            drive = self.drives[joint]
            if index == cia402.MODES_OF_OPERATION:
                drive.mode = int.from_bytes(data, "little", signed=True)
                self.nodes[joint].data_store.setdefault(cia402.MODES_OF_OPERATION_DISPLAY,
                                                       {})[0] = bytes(data)
            elif index == cia402.QUICK_STOP_OPTION:
                drive.quick_stop_option = int.from_bytes(data, "little", signed=True)
            elif index == cia402.RATED_TORQUE:
                drive.rated_mnm = int.from_bytes(data, "little")
            elif index == cia402.MAX_TORQUE:
                drive.max_permille = int.from_bytes(data, "little")
        return on_write

    # ------------------------------------------------------------------ life
    def boot(self) -> None:
        """Power-up: boot-up message, then PRE-OPERATIONAL with the heartbeat (0x1017)."""
        for nid, node in zip(NODE_IDS, self.nodes, strict=True):
            self.network.send_message(cia402_pdo.HEARTBEAT_BASE + nid, bytes([0]))
            node.nmt.state = "PRE-OPERATIONAL"

    def stop_heartbeat(self, joint: int) -> None:
        """Fault injection: this drive's heartbeat producer falls silent, PDOs go on."""
        self.nodes[joint].nmt.stop_heartbeat()

    def shutdown(self) -> None:
        for node in self.nodes:
            node.nmt.stop_heartbeat()

    # ------------------------------------------------------------------ the library's frames
    def notify(self, fid: int, data: bytearray, timestamp: float) -> list[int]:
        """NMT or SDO for the library; the joints that entered OPERATIONAL with it."""
        self.library_frames += 1
        self.network.notify(fid, data, timestamp)
        entered = []
        for j, node in enumerate(self.nodes):
            operational = node.nmt.state == NMT_OPERATIONAL
            if operational and not self.operational[j]:
                self.refused[j] = self._configuration_error(node, NODE_IDS[j])
                if self.refused[j]:
                    self.fault(j, EMCY_PDO_CONFIG)
                entered.append(j)
            self.operational[j] = operational
        return entered

    def _configuration_error(self, node: canopen.LocalNode, nid: int) -> str:
        """'' when the PDO layout is the one this emulator serves, else why not."""
        for pdo in cia402_pdo.PDOS:
            cob = _od(node, pdo.comm_index, 1)
            if cob & 0x8000_0000:
                return f"{pdo.name} disabled (0x{pdo.comm_index:04X}:1 = 0x{cob:08X})"
            if cob & 0x7FF != pdo.cob_base + nid:
                return f"{pdo.name} COB-ID 0x{cob & 0x7FF:03X}, expected " \
                       f"0x{pdo.cob_base + nid:03X}"
            if _od(node, pdo.comm_index, 2) != pdo.transmission:
                return f"{pdo.name} transmission type {_od(node, pdo.comm_index, 2)}, " \
                       f"expected {pdo.transmission}"
            if _od(node, pdo.map_index, 0) != len(pdo.entries):
                return f"{pdo.name} maps {_od(node, pdo.map_index, 0)} objects"
            for i, e in enumerate(pdo.entries, start=1):
                if _od(node, pdo.map_index, i) != cia402_pdo.mapping_value(e):
                    return f"{pdo.name} entry {i} is not 0x{cia402_pdo.mapping_value(e):08X}"
        if _od(node, 0x1019) not in (0, cia402_pdo.SYNC_OVERFLOW):
            return f"SYNC overflow {_od(node, 0x1019)}"
        return ""

    def fault(self, joint: int, code: int) -> None:
        """The drive's fault reaction, announced by EMCY (once per latched fault)."""
        if self.drives[joint].fault(code):
            self.emcy_sent += 1
            self.nodes[joint].emcy.send(code, 0x01)  # error register: generic error

    def show_statusword(self, joint: int, word: int) -> None:
        """0x6041 as an SDO upload reads it (the TPDO carries the same word)."""
        self.nodes[joint].data_store.setdefault(cia402.STATUSWORD, {})[0] = \
            word.to_bytes(2, "little")

    def summary(self) -> dict[str, Any]:
        return {"library_frames": self.library_frames,
                "emcy_sent": self.emcy_sent,
                "drive_states": [d.state.name for d in self.drives],
                "drive_faults": [f"0x{d.fault_code:04X}" for d in self.drives],
                "configuration_refused": self.refused,
                "nmt": [n.nmt.state for n in self.nodes]}
