"""The plant's hardware interface for the CiA 402 profile: two emulated drives on the bus.

Each joint is a CANopen node (the ``canopen`` library's ``LocalNode`` with the project's EDS):
the library does NMT, the SDO server (the master configures the drive through it), the
heartbeat producer and EMCY.  The 1 kHz traffic (SYNC, RPDO, TPDO) never goes through the
library's per-message callbacks: ``read`` decodes it with the plain codec compiled from
``dbc/uwarm_cia402_pdo.dbc`` and hands every other frame to the library (``Network.notify``),
so the library runs without a notifier thread of its own.

PDOs are served only in NMT OPERATIONAL and only with the mapping of ``cia402_pdo``: on the
switch to OPERATIONAL each drive checks what the master wrote into its 0x14xx/0x16xx/0x18xx/
0x1Axx entries and its mode, and refuses (fault + EMCY 0x8200) a layout it cannot serve.

The operator's OPERATOR_COMMAND reaches the drives too, as in the DBC profile's plant: ESTOP
is every drive's quick-stop input (latched), RESET releases it (checked against the plant's
nonce, published in PLANT_CHALLENGE, when a key is configured).  The bus fault injector of
``faults`` sits on the drives' end: received RPDOs may be lost, sent TPDOs lost, corrupted,
duplicated, delayed or held back behind the next (real time only for the last two); a
corrupted one is what CAN makes of a bit error: an error frame, then the frame again.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
import canopen

from plant_emulator.cia402_drive import EMCY_COMMAND_WATCHDOG, EmulatedDrive
from plant_emulator.faults import BusFaultInjector, BusFaults, SendSchedule
from uwarm_common import cia402, cia402_pdo
from uwarm_common.cia402_pdo import NODE_IDS, RPDO1, SYNC_ID, TPDO1, TPDO2, message_name
from uwarm_common.codec import Codec, Status, load_codec
from uwarm_common.frames import Challenge, ChallengeFrames, OperatorFrames
from uwarm_common.plain_codec import PlainCodec
from uwarm_common.port import BusPort, is_classic_data, message_for
from uwarm_common.protocol import OpCommand, OpTarget
from uwarm_common.secoc import OperatorInbox
from uwarm_common.timing import now_ns
from uwarm_common.verdict import VerdictFrames

EMCY_PDO_CONFIG = 0x8200  # protocol error: a PDO layout this drive cannot serve
NMT_OPERATIONAL = "OPERATIONAL"
SYNC, RPDO, OTHER, REJECTED, DROPPED = 0, 1, 2, 3, 4  # handle()'s codes


class Cia402PlantHardware:
    def __init__(self, bus: can.BusABC, codec: PlainCodec, eds: str | Path,
                 dbc: Codec | None = None, key: bytes | None = None,
                 faults: BusFaults | None = None, lockstep: bool = False,
                 clock: Callable[[], int] = now_ns) -> None:
        """``dbc``: the project's DBC, for the operator's command and the controller's
        status and challenge frames (known traffic); ``key``: the operator key for RESET."""
        self.port = BusPort(bus, clock)
        self.clock = clock
        self.lockstep = lockstep
        dbc = dbc or load_codec()
        operator = OperatorFrames(dbc)
        self.operator_frames = operator
        self.gate = OperatorInbox(operator.message, key, OpTarget.PLANT, clock())
        self.operator_id = operator.message.frame_id
        self.challenge_frames = ChallengeFrames(dbc, "PLANT_CHALLENGE")
        self.challenge = Challenge()
        self.estopped = False
        self.estops = 0
        self.injector = BusFaultInjector(faults or BusFaults())
        self.schedule = SendSchedule[can.Message](self.port.send, clock, lockstep)
        self.tpdo1_dropped = 0  # TPDO1 frames the injector kept from the controller
        self.network = canopen.Network(bus)  # fed by read(); no notifier thread
        self.nodes: list[canopen.LocalNode] = []
        self.drives: list[EmulatedDrive] = []
        for nid in NODE_IDS:
            node = self.network.create_node(nid, str(eds))
            self.nodes.append(node)
            node.add_write_callback(self._make_on_write(len(self.drives)))
            self.drives.append(EmulatedDrive(self._od(node, cia402.RATED_TORQUE),
                                             self._od(node, cia402.MAX_TORQUE),
                                             self._od(node, cia402.QUICK_STOP_OPTION)))
        self.counts_per_rev = self._od(self.nodes[0], cia402.ENCODER_RESOLUTION, 1) \
            // max(1, self._od(self.nodes[0], cia402.ENCODER_RESOLUTION, 2))
        self.rx_rpdo = [codec[message_name(RPDO1, j)] for j in (1, 2)]
        self.tx_tpdo1 = [codec[message_name(TPDO1, j)] for j in (1, 2)]
        self.tx_tpdo2 = [codec[message_name(TPDO2, j)] for j in (1, 2)]
        self.sync = codec["SYNC"]
        self.rpdo_ids = {c.frame_id: j for j, c in enumerate(self.rx_rpdo)}
        self.own_ids = {c.frame_id for c in self.tx_tpdo1 + self.tx_tpdo2} | {
            base + nid for nid in NODE_IDS for base in (cia402_pdo.EMCY_BASE,
                                                         cia402_pdo.HEARTBEAT_BASE,
                                                         cia402_pdo.SDO_TX_BASE)}
        self.foreign_ids = frozenset(dbc[n].frame_id for n in (
            "CONTROLLER_STATUS", "CONTROLLER_CHALLENGE", "PLANT_CHALLENGE", "CONTROLLER_VERDICT",
            "PLANT_VERDICT"))
        self.library_ids = {0} | {cia402_pdo.SDO_RX_BASE + nid for nid in NODE_IDS}
        self._rx = [0.0, 0.0]  # decoded (controlword, target torque) of one RPDO
        self.latched = [False, False]
        self.controlword = [0, 0]
        self.target = [0, 0]
        self.sync_counter = 0
        self.syncs = 0
        self.operational = [False, False]
        self.refused = ["", ""]  # why a drive refused its configuration
        self.rpdo_ns = [0, 0]
        self.rpdo_accepted = 0
        self.rejected = [0] * len(Status)
        self.unknown_id = 0
        self.not_data = 0
        self.library_frames = 0
        self.emcy_sent = 0
        self._tpdo1 = [message_for(c.frame_id, c.length) for c in self.tx_tpdo1]
        self._tpdo2 = [message_for(c.frame_id, c.length) for c in self.tx_tpdo2]
        self._msg_challenge = message_for(self.challenge_frames.message.frame_id, 8)
        # PLANT_VERDICT (0x207: RPDO1 of a node 7 this profile does not have)
        self.verdict_frames = VerdictFrames(dbc, "PLANT_VERDICT", key)
        self._msg_verdict = message_for(self.verdict_frames.codec.frame_id, 8)
        # SocketCAN's error frame for a CRC error: class CAN_ERR_PROT, location CRC sequence
        self._error_frame = can.Message(arbitration_id=0x008, is_extended_id=False,
                                        is_error_frame=True, data=bytes((0, 0, 0, 0x08, 0, 0,
                                                                         0, 0)))
        self._v1 = [0.0] * 3
        self._v2 = [0.0]
        self.port.receive_only({*self.rpdo_ids, SYNC_ID, self.operator_id,
                                *self.library_ids})  # what ``handle`` acts on

    @staticmethod
    def _od(node: canopen.LocalNode, index: int, sub: int | None = None) -> int:
        obj: Any = node.sdo[index]
        return int(obj.raw if sub is None else obj[sub].raw)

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

    # ------------------------------------------------------------------ read
    def read(self, on_sync: Callable[[int], None]) -> int:
        """Handle every frame waiting; ``on_sync(counter)`` for each SYNC.  Returns how many
        frames were rejected."""
        rejected = 0
        recv = self.port.recv
        msg = recv(0.0)
        while msg is not None:
            code = self.handle(msg)
            if code == SYNC:
                on_sync(self.sync_counter)
            elif code == REJECTED:
                rejected += 1
            msg = recv(0.0)
        return rejected

    def read_one(self, timeout: float) -> int:
        """Lockstep: at most one frame; its handle() code (OTHER when nothing came)."""
        msg = self.port.recv(timeout)
        return OTHER if msg is None else self.handle(msg)

    def handle(self, msg: can.Message) -> int:
        if not is_classic_data(msg):
            if msg.is_error_frame:
                self.port.error_frames += 1
            self.not_data += 1
            return REJECTED
        fid = msg.arbitration_id
        joint = self.rpdo_ids.get(fid)
        if joint is not None:
            if not self.operational[joint]:
                return OTHER  # PDOs are not served outside OPERATIONAL
            if self.injector.active and self.injector.drop_rx():
                return DROPPED  # lost on the (emulated) bus: 0x6071 keeps its last value
            status = self.rx_rpdo[joint].decode(msg.data, self._rx)
            if status != Status.OK:
                self.rejected[status] += 1
                return REJECTED
            self.controlword[joint] = int(self._rx[0])
            self.target[joint] = int(self._rx[1])
            self.latched[joint] = True
            self.rpdo_ns[joint] = self.port.arrival_ns(msg)
            self.drives[joint].commanded(self.rpdo_ns[joint])
            self.rpdo_accepted += 1
            return RPDO
        if fid == SYNC_ID:
            self.syncs += 1
            data = msg.data
            self.sync_counter = data[0] if len(data) == 1 else 0
            return SYNC
        if fid == self.operator_id:
            return self._operator(msg.data)
        if fid in self.library_ids:
            self.library_frames += 1
            self.network.notify(fid, msg.data, msg.timestamp)  # NMT, SDO: the library's
            self._check_nmt()
            return OTHER
        if fid in self.own_ids or fid in self.foreign_ids:
            return OTHER  # our own echo (udp_multicast loops frames back), others' traffic
        self.unknown_id += 1
        return REJECTED

    def _operator(self, data: bytes | bytearray) -> int:
        nonce = self.gate.nonces.current
        verdict = self.gate.judge(data, self.clock())
        if self.gate.nonces.current != nonce:
            self.verdict_frames.answered = self.gate.answered  # the nonce it answered
        if verdict is None:
            return REJECTED
        if not verdict.accepted:
            return OTHER  # refused (published in PLANT_CHALLENGE), or for the controller
        if verdict.command == OpCommand.ESTOP:
            self.estop()
        elif verdict.command == OpCommand.RESET:
            self.estopped = False
            for drive in self.drives:
                drive.release()
        return OTHER

    def estop(self) -> None:
        """Every drive's quick-stop input, latched until RESET."""
        if not self.estopped:
            self.estops += 1
        self.estopped = True
        for drive in self.drives:
            drive.estop()

    def _check_nmt(self) -> None:
        for j, node in enumerate(self.nodes):
            operational = node.nmt.state == NMT_OPERATIONAL
            if operational and not self.operational[j]:
                self.refused[j] = self._configuration_error(node, NODE_IDS[j])
                if self.refused[j]:
                    self.fault(j, EMCY_PDO_CONFIG)
                self.latched[j] = False
            self.operational[j] = operational

    def _configuration_error(self, node: canopen.LocalNode, nid: int) -> str:
        """'' when the PDO layout is the one this emulator serves, else why not."""
        for pdo in cia402_pdo.PDOS:
            cob = self._od(node, pdo.comm_index, 1)
            if cob & 0x8000_0000:
                return f"{pdo.name} disabled (0x{pdo.comm_index:04X}:1 = 0x{cob:08X})"
            if cob & 0x7FF != pdo.cob_base + nid:
                return f"{pdo.name} COB-ID 0x{cob & 0x7FF:03X}, expected " \
                       f"0x{pdo.cob_base + nid:03X}"
            if self._od(node, pdo.comm_index, 2) != pdo.transmission:
                return f"{pdo.name} transmission type {self._od(node, pdo.comm_index, 2)}, " \
                       f"expected {pdo.transmission}"
            if self._od(node, pdo.map_index, 0) != len(pdo.entries):
                return f"{pdo.name} maps {self._od(node, pdo.map_index, 0)} objects"
            for i, e in enumerate(pdo.entries, start=1):
                if self._od(node, pdo.map_index, i) != cia402_pdo.mapping_value(e):
                    return f"{pdo.name} entry {i} is not 0x{cia402_pdo.mapping_value(e):08X}"
        if self._od(node, 0x1019) not in (0, cia402_pdo.SYNC_OVERFLOW):
            return f"SYNC overflow {self._od(node, 0x1019)}"
        return ""

    # ------------------------------------------------------------------ the drives
    def apply_sync(self) -> None:
        """SYNC: every drive applies what was latched since the previous SYNC."""
        for j, drive in enumerate(self.drives):
            drive.on_sync(self.latched[j], self.controlword[j], self.target[j])
            self.latched[j] = False

    def both_latched(self) -> bool:
        return self.latched[0] and self.latched[1]

    def torques(self) -> tuple[float, float]:
        return self.drives[0].torque_nm(), self.drives[1].torque_nm()

    def fault(self, joint: int, code: int) -> None:
        if self.drives[joint].fault(code):
            self.emcy_sent += 1
            self.nodes[joint].emcy.send(code, 0x01)  # error register: generic error

    def check_watchdog(self, now: int, watchdog_ns: int) -> None:
        """No RPDO for ``watchdog_ns`` in OPERATION_ENABLED, in time the emulator ran: the
        master is gone (0x8250)."""
        for j, drive in enumerate(self.drives):
            if drive.watchdog_expired(now, watchdog_ns):
                self.fault(j, EMCY_COMMAND_WATCHDOG)

    def stalled(self, start_ns: int, end_ns: int) -> None:
        """The emulator itself did not run in this interval: no drive's watchdog counts it."""
        for drive in self.drives:
            drive.stalled(start_ns, end_ns)

    # ------------------------------------------------------------------ write
    def write_tpdos(self, counts: tuple[int, int], velocity: tuple[float, float],
                    lagging: bool = False) -> None:
        """The synchronous TPDOs for this SYNC: TPDO1 every SYNC, TPDO2 every 10th.
        ``lagging``: the emulator did not simulate a stall of its own since the last ones
        (statusword bit 14, manufacturer-specific: ``cia402.SW_EMULATOR_LAGGING``)."""
        emit = self._emit
        every2 = TPDO2.transmission
        for j, drive in enumerate(self.drives):
            if not self.operational[j]:
                continue
            word = drive.statusword() | (cia402.SW_EMULATOR_LAGGING if lagging else 0)
            self.nodes[j].data_store.setdefault(cia402.STATUSWORD, {})[0] = \
                word.to_bytes(2, "little")
            v = self._v1
            v[0], v[1], v[2] = word, counts[j], drive.applied_permille()
            msg = self._tpdo1[j]
            self.tx_tpdo1[j].encode(v, msg.data)
            if not emit(msg):
                self.tpdo1_dropped += 1
            if self.syncs % every2 == 0:
                self._v2[0] = velocity[j] if math.isfinite(velocity[j]) else 0.0
                msg2 = self._tpdo2[j]
                self.tx_tpdo2[j].encode(self._v2, msg2.data)
                emit(msg2)

    def write_challenge(self) -> None:
        """PLANT_CHALLENGE: the nonce an authenticated RESET answers and the last refusal
        (no bound stream in this profile: epoch 0)."""
        ch = self.challenge
        ch.nonce = self.gate.nonces.tick(self.clock())
        ch.refusal = int(self.gate.last_refusal)
        self._msg_challenge.data[:] = self.challenge_frames.pack(ch)
        self.port.send(self._msg_challenge)
        vf = self.verdict_frames
        for field, value in (("Estopped", self.estopped), ("WatchdogLatched", any(
                d.watchdog_latched for d in self.drives)), ("LastRefusal", ch.refusal)):
            vf.values[vf.index(field)] = value
        self._msg_verdict.data[:] = vf.pack()
        self.port.send(self._msg_verdict)

    def _emit(self, msg: can.Message) -> bool:
        """Send through the injector; False when the frame is lost (dropped)."""
        if not self.injector.active:
            return self.port.send(msg)
        data = bytearray(msg.data)
        corrupted = self.injector.counts["corrupted"]
        copies, delay, hold = self.injector.plan_tx(data)
        if copies == 0:
            return False
        if self.injector.counts["corrupted"] != corrupted:
            # a bit error on the wire: CAN's own CRC catches it at every receiver (an error
            # frame) and the sender retransmits; PDOs carry no CRC above CAN's
            self.port.send(self._error_frame)
            data = bytearray(msg.data)
        frame = can.Message(arbitration_id=msg.arbitration_id, data=data, is_extended_id=False)
        self.schedule.send(frame, copies, delay, hold)
        return True

    def release_delayed(self, now: int) -> None:
        self.schedule.release(now)

    # ------------------------------------------------------------------ accounting
    def rejected_total(self) -> int:
        return (sum(self.rejected) + sum(self.gate.rx.rejected) + self.unknown_id
                + self.not_data + self.port.receive_errors + self.gate.over_budget)

    def frames_summary(self) -> dict[str, Any]:
        return {"profile": "cia402",
                "syncs": self.syncs,
                "rpdo_accepted": self.rpdo_accepted,
                "library_frames": self.library_frames,
                "emcy_sent": self.emcy_sent,
                "drive_states": [d.state.name for d in self.drives],
                "drive_faults": [f"0x{d.fault_code:04X}" for d in self.drives],
                "configuration_refused": self.refused,
                "nmt": [n.nmt.state for n in self.nodes],
                "estops": self.estops,
                "operator_authenticated": self.gate.authenticated,
                "operator_refusals": self.gate.refusals,
                "tpdo1_dropped": self.tpdo1_dropped,
                "send_errors": self.port.send_errors,
                "error_frames": self.port.error_frames,
                "last_bus_error": self.port.last_error,
                "kernel_filters": self.port.kernel_filters}

    def rejected_summary(self) -> dict[str, int]:
        out = {Status(i).name: n + self.gate.rx.rejected[i]
               for i, n in enumerate(self.rejected) if i}
        out["UNKNOWN_ID"] += self.unknown_id
        out["NOT_DATA"] += self.not_data
        out["RECEIVE_ERROR"] = self.port.receive_errors
        out["MAC_BUDGET"] = self.gate.over_budget
        return out
