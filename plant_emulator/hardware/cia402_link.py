"""The CiA 402 profile's cyclic frames: SYNC, RPDO, TPDO at 1 kHz, the operator's command,
and the plant's challenge and verdict frames (the drives' bring-up, NMT, SDO, heartbeat and
EMCY, is ``cia402_bringup``'s).

The 1 kHz traffic never goes through the ``canopen`` library's per-message callbacks: ``read``
decodes it with the plain codec compiled from ``dbc/uwarm_cia402_pdo.dbc`` and hands every
other frame to the library (``Cia402Drives.notify``).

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

from plant_emulator.hardware.cia402_bringup import Cia402Drives
from plant_emulator.hardware.faults import BusFaultInjector, BusFaults, SendSchedule
from uwarm_common import cia402
from uwarm_common.cia402_pdo import RPDO1, SYNC_ID, TPDO1, TPDO2, message_name
from uwarm_common.codec import Codec, Status, load_codec
from uwarm_common.operator_link import OperatorLink
from uwarm_common.plain_codec import PlainCodec, PlainMessageCodec
from uwarm_common.port import BusPort, is_classic_data, message_for
from uwarm_common.protocol import OpCommand, OpTarget
from uwarm_common.secoc import OperatorInbox
from uwarm_common.streams import OperatorFrames
from uwarm_common.timing import now_ns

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
        dbc = dbc or load_codec()
        operator = OperatorFrames(dbc).message
        self.gate = OperatorInbox(operator, key, OpTarget.PLANT, clock())
        self.link = OperatorLink(dbc, "PLANT", key, self.gate)
        self.operator_id = operator.frame_id
        self.estopped = False
        self.estops = 0
        self.injector = BusFaultInjector(faults or BusFaults())
        self.bringup = Cia402Drives(bus, eds)
        self.drives = self.bringup.drives
        self.operational = self.bringup.operational
        self.counts_per_rev = self.bringup.counts_per_rev
        self.rx_rpdo = [codec[message_name(RPDO1, j)] for j in (1, 2)]
        self.tx_tpdo1 = [codec[message_name(TPDO1, j)] for j in (1, 2)]
        self.tx_tpdo2 = [codec[message_name(TPDO2, j)] for j in (1, 2)]
        self.rpdo_ids = {c.frame_id: j for j, c in enumerate(self.rx_rpdo)}
        self.own_ids = {c.frame_id for c in self.tx_tpdo1 + self.tx_tpdo2} \
            | self.bringup.own_ids
        self.foreign_ids = frozenset(dbc[n].frame_id for n in (
            "CONTROLLER_STATUS", "CONTROLLER_CHALLENGE", "PLANT_CHALLENGE", "CONTROLLER_VERDICT",
            "PLANT_VERDICT"))
        self.library_ids = self.bringup.library_ids
        self._rx = [0.0, 0.0]  # decoded (controlword, target torque) of one RPDO
        self.latched = [False, False]
        self.controlword = [0, 0]
        self.target = [0, 0]
        self.sync_counter = 0
        self.syncs = 0
        self.rpdo_ns = [0, 0]
        self.rpdo_accepted = 0
        self.rejected = [0] * len(Status)
        self.unknown_id = 0
        self.not_data = 0
        self.tpdos = TpdoSender(self.port, self.injector, self.bringup, self.tx_tpdo1,
                                self.tx_tpdo2, lockstep, clock)
        self.port.receive_only({*self.rpdo_ids, SYNC_ID, self.operator_id,
                                *self.library_ids})  # what ``handle`` acts on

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
        if fid in self.library_ids:  # NMT, SDO: the library's
            for j in self.bringup.notify(fid, msg.data, msg.timestamp):
                self.latched[j] = False  # entered OPERATIONAL: no RPDO of before counts
            return OTHER
        if fid in self.own_ids or fid in self.foreign_ids:
            return OTHER  # our own echo (udp_multicast loops frames back), others' traffic
        self.unknown_id += 1
        return REJECTED

    def _operator(self, data: bytes | bytearray) -> int:
        verdict = self.link.judge(data, self.clock())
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

    # ------------------------------------------------------------------ write
    def write_challenge(self) -> None:
        """PLANT_CHALLENGE: the nonce an authenticated RESET answers and the last refusal
        (no bound stream in this profile: epoch 0); then PLANT_VERDICT."""
        link = self.link
        refusal = int(self.gate.last_refusal)
        self.port.send(link.challenge_frame(self.clock(), refusal, 0))
        vf = link.verdict_frames
        for field, value in (("Estopped", self.estopped), ("WatchdogLatched", any(
                d.watchdog_latched for d in self.drives)), ("LastRefusal", refusal)):
            vf.values[vf.index(field)] = value
        self.port.send(link.verdict_frame())

    # ------------------------------------------------------------------ accounting
    def rejected_total(self) -> int:
        return (sum(self.rejected) + sum(self.gate.rx.rejected) + self.unknown_id
                + self.not_data + self.port.receive_errors + self.gate.over_budget)

    def frames_summary(self) -> dict[str, Any]:
        b = self.bringup.summary()
        return {"profile": "cia402",
                "syncs": self.syncs,
                "rpdo_accepted": self.rpdo_accepted,
                **{k: b[k] for k in ("library_frames", "emcy_sent", "drive_states",
                                     "drive_faults", "configuration_refused", "nmt")},
                "estops": self.estops,
                "operator_authenticated": self.gate.authenticated,
                "operator_refusals": self.gate.refusals,
                "tpdo1_dropped": self.tpdos.tpdo1_dropped,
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


class TpdoSender:
    """The drives' synchronous TPDOs, sent through the fault injector."""

    def __init__(self, port: BusPort, injector: BusFaultInjector, bringup: Cia402Drives,
                 tx_tpdo1: list[PlainMessageCodec], tx_tpdo2: list[PlainMessageCodec],
                 lockstep: bool, clock: Callable[[], int]) -> None:
        self.port, self.injector, self.bringup = port, injector, bringup
        self.tx_tpdo1, self.tx_tpdo2 = tx_tpdo1, tx_tpdo2
        self.schedule = SendSchedule[can.Message](port.send, clock, lockstep)
        self.tpdo1_dropped = 0  # TPDO1 frames the injector kept from the controller
        self._tpdo1 = [message_for(c.frame_id, c.length) for c in tx_tpdo1]
        self._tpdo2 = [message_for(c.frame_id, c.length) for c in tx_tpdo2]
        # SocketCAN's error frame for a CRC error: class CAN_ERR_PROT, location CRC sequence
        self._error_frame = can.Message(arbitration_id=0x008, is_extended_id=False,
                                        is_error_frame=True, data=bytes((0, 0, 0, 0x08, 0, 0,
                                                                         0, 0)))
        self._v1 = [0.0] * 3
        self._v2 = [0.0]

    def write(self, syncs: int, counts: tuple[int, int], velocity: tuple[float, float],
              lagging: bool = False) -> None:
        """The synchronous TPDOs for this SYNC: TPDO1 every SYNC, TPDO2 every 10th.
        ``lagging``: the emulator did not simulate a stall of its own since the last ones
        (statusword bit 14, manufacturer-specific: ``cia402.SW_EMULATOR_LAGGING``)."""
        emit = self._emit
        drives, operational = self.bringup.drives, self.bringup.operational
        every2 = TPDO2.transmission
        for j, drive in enumerate(drives):
            if not operational[j]:
                continue
            word = drive.statusword() | (cia402.SW_EMULATOR_LAGGING if lagging else 0)
            self.bringup.show_statusword(j, word)
            v = self._v1
            v[0], v[1], v[2] = word, counts[j], drive.applied_permille()
            msg = self._tpdo1[j]
            self.tx_tpdo1[j].encode(v, msg.data)
            if not emit(msg):
                self.tpdo1_dropped += 1
            if syncs % every2 == 0:
                self._v2[0] = velocity[j] if math.isfinite(velocity[j]) else 0.0
                msg2 = self._tpdo2[j]
                self.tx_tpdo2[j].encode(self._v2, msg2.data)
                emit(msg2)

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
