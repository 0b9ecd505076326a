"""The CiA 402 profile's frames: the PDO codecs, the operator gate, the status frames, counts.

What ``controller.cia402_hardware`` (the cyclic PDO + SYNC path) sends and receives with,
built once: the plain codecs of TPDO1/TPDO2/RPDO1/SYNC compiled from
``dbc/uwarm_cia402_pdo.dbc``, the IDs it acts on, hands to the ``canopen`` library or knows
as its own, the operator gate (E2E, MAC and nonce when keyed), the preallocated frames and
their senders; the status frames (CONTROLLER_STATUS with CONTROLLER_CHALLENGE and
CONTROLLER_VERDICT, so ``uwarm-hil operator`` gets its verdict) and the frame counts.
"""

from __future__ import annotations

from typing import Any

import can
import canopen

from controller.contract import OperatorCommands
from uwarm_common import cia402_pdo
from uwarm_common.cia402 import DriveState
from uwarm_common.cia402_pdo import NODE_IDS, RPDO1, SYNC_ID, TPDO1, TPDO2, message_name
from uwarm_common.codec import Codec, Status
from uwarm_common.plain_codec import PlainCodec
from uwarm_common.port import BusPort, message_for
from uwarm_common.protocol import OpTarget
from uwarm_common.secoc import OperatorGate
from uwarm_common.streams import (
    Challenge,
    ChallengeFrames,
    ControllerStatus,
    ControllerStatusFrames,
    OperatorFrames,
)
from uwarm_common.verdict import VerdictFrames


class Cia402Link(OperatorCommands):
    # set by the profile's other parts (controller.cia402_hardware, cia402_bringup)
    port: BusPort
    network: canopen.Network
    state: list[DriveState | None]
    trusts_lagging: list[bool]
    heartbeat_lost: list[int]
    emcy: list[dict[str, Any]]
    drive_faults: list[dict[str, Any]]
    setup: dict[str, Any]

    def __init__(self, codec: Codec, pdo_codec: PlainCodec, key: bytes | None) -> None:
        self.operator_frames = OperatorFrames(codec)
        self.status_frames = ControllerStatusFrames(codec)
        self.gate = OperatorGate(self.operator_frames.message, key, OpTarget.CONTROLLER,
                                 self.clock())
        self.rx_operator = self.gate.rx
        self.operator_id = self.operator_frames.message.frame_id
        self.challenge_frames = ChallengeFrames(codec, "CONTROLLER_CHALLENGE")
        self.challenge = Challenge()
        self.rx_tpdo1 = [pdo_codec[message_name(TPDO1, j)] for j in (1, 2)]
        self.rx_tpdo2 = [pdo_codec[message_name(TPDO2, j)] for j in (1, 2)]
        self.tx_rpdo = [pdo_codec[message_name(RPDO1, j)] for j in (1, 2)]
        self.tx_sync = pdo_codec["SYNC"]
        self.tpdo1_ids = {c.frame_id: j for j, c in enumerate(self.rx_tpdo1)}
        self.tpdo2_ids = {c.frame_id: j for j, c in enumerate(self.rx_tpdo2)}
        self.library_ids = {base + nid for nid in NODE_IDS
                            for base in (cia402_pdo.EMCY_BASE, cia402_pdo.HEARTBEAT_BASE,
                                         cia402_pdo.SDO_TX_BASE)}
        self.own_ids = {SYNC_ID, 0, self.status_frames.status.codec.frame_id,
                        self.challenge_frames.message.frame_id,
                        codec["PLANT_CHALLENGE"].frame_id, codec["CONTROLLER_VERDICT"].frame_id,
                        codec["PLANT_VERDICT"].frame_id} | {
            c.frame_id for c in self.tx_rpdo} | {cia402_pdo.SDO_RX_BASE + n for n in NODE_IDS}
        self.not_followed = 0
        self.syncs_sent = 0
        self.stalls_forgiven = 0  # feedback sets read late because of our own stall
        self.torque_sent = 0
        self.feedback_sets = 0
        self.partial_sets = 0
        self.rejected = [0] * len(Status)
        self.unknown_id = 0
        self.not_data = 0
        self.library_frames = 0
        self.lagging_sets = 0
        self.velocity_actual = [0, 0]
        self._v2 = [0.0]
        self._msg_rpdo = [message_for(c.frame_id, c.length) for c in self.tx_rpdo]
        self._msg_sync = message_for(SYNC_ID, 1)
        self._msg_status = message_for(self.status_frames.status.codec.frame_id, 8)
        self._msg_challenge = message_for(self.challenge_frames.message.frame_id, 8)
        # CONTROLLER_VERDICT (0x206: RPDO1 of a node 6 this profile does not have)
        self.verdict_frames = VerdictFrames(codec, "CONTROLLER_VERDICT", key)
        self._msg_verdict = message_for(self.verdict_frames.codec.frame_id, 8)
        # the 1 kHz frames: each sends its preallocated frame as it is at the call (a
        # template on udp_multicast instead of python-can's pack per frame)
        self._send_rpdo = [self.port.sender(m) for m in self._msg_rpdo]
        self._send_sync = self.port.sender(self._msg_sync)
        self.port.receive_only({*self.tpdo1_ids, *self.tpdo2_ids, *self.library_ids,
                                self.operator_id})  # what ``handle`` acts on

    def _handle_other(self, msg: can.Message, fid: int) -> int:
        """Any frame but a TPDO1: TPDO2 (velocity), the library's, operator, our own."""
        joint = self.tpdo2_ids.get(fid)
        if joint is not None:
            if self.rx_tpdo2[joint].decode(msg.data, self._v2) != Status.OK:
                self.rejected[Status.BAD_DLC] += 1
                return 1
            self.velocity_actual[joint] = int(self._v2[0])
            return 0
        if fid in self.library_ids:
            self.library_frames += 1
            self.network.notify(fid, msg.data, msg.timestamp)
            return 0
        if fid == self.operator_id:
            nonce = self.gate.nonces.current
            rejected = self._operator(msg.data)
            if self.gate.nonces.current != nonce:
                self.verdict_frames.answered = self.gate.answered  # the nonce it answered
            return rejected
        if fid in self.own_ids:
            return 0
        self.unknown_id += 1
        return 1


    def write_challenge(self, refusal: int) -> None:
        """Lockstep, every cycle in the DBC profile (its torque stream's epoch must reach a
        plant that lost it): no bound stream here, so the challenge goes with the status."""

    def write_status(self, st: ControllerStatus, refusal: int = 0) -> None:
        st.rejected = self.rejected_total()  # our own count, as of now
        # CONTROLLER_STATUS and CONTROLLER_CHALLENGE (0x204, RPDO1 of a node 4 this profile
        # does not have); SURFACE/TRACKING/PLANT_STATUS would sit on RPDO1 of nodes 1..3
        ch = self.challenge
        ch.nonce = self.gate.nonces.tick(self.clock())
        ch.refusal = refusal
        self._msg_challenge.data[:] = self.challenge_frames.pack(ch)
        self.port.send(self._msg_challenge)
        self._msg_status.data[:] = self.status_frames.pack_status(st)
        self.port.send(self._msg_status)
        vf = self.verdict_frames
        for field, value in (("State", st.state), ("FaultReason", st.fault),
                             ("LastRefusal", refusal)):
            vf.values[vf.index(field)] = value
        self._msg_verdict.data[:] = vf.pack()
        self.port.send(self._msg_verdict)

    # ------------------------------------------------------------------ accounting
    def rejected_total(self) -> int:
        return (sum(self.rejected) + sum(self.rx_operator.rejected) + self.unknown_id
                + self.not_data + self.port.receive_errors + self.gate.over_budget)

    def frames_summary(self) -> dict[str, Any]:
        rejected = {Status(i).name: n + self.rx_operator.rejected[i]
                    for i, n in enumerate(self.rejected) if i}
        rejected["UNKNOWN_ID"] += self.unknown_id
        rejected["NOT_DATA"] += self.not_data
        rejected["RECEIVE_ERROR"] = self.port.receive_errors
        rejected["MAC_BUDGET"] = self.gate.over_budget
        return {
            "profile": "cia402",
            "encoder_accepted": self.feedback_sets,
            "encoder_lost": max(0, self.syncs_sent - self.feedback_sets - 1),
            "partial_feedback": self.partial_sets,
            "operator_accepted": self.rx_operator.accepted,
            "operator_displaced": self.operator.displaced,
            "operator_stops": self.operator.stops,
            "operator_authenticated": self.gate.authenticated,
            "rejected": rejected,
            "torque_sent": self.torque_sent,
            "syncs_sent": self.syncs_sent,
            "master_stalls": self.stalls_forgiven,
            "emulator_lagging_sets": self.lagging_sets,
            "lagging_bit_trusted": self.trusts_lagging,
            "library_frames": self.library_frames,
            "heartbeat_lost": dict(zip((f"node{n}" for n in NODE_IDS), self.heartbeat_lost,
                                       strict=True)),
            "emcy": self.emcy,
            "drive_faults": self.drive_faults,
            "enable_not_followed": self.not_followed,
            "drive_states": [s.name if s is not None else None for s in self.state],
            "drives": self.setup,
            "send_errors": self.port.send_errors,
            "error_frames": self.port.error_frames,
            "last_bus_error": self.port.last_error,
            "kernel_filters": self.port.kernel_filters,
        }
