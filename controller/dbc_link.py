"""The DBC profile's link to the bus: its frames, receivers, transmitters and operator gate.

Written once for both DBC profiles (classic CAN, and secured CAN FD with ``frame_key``):
the frame codecs, the E2E receivers of the two cyclic streams (bound to the sender's epoch,
or MAC'd and fresh in the secured profile; the secured classic profile's feedback waits
for its ENCODER_AUTH frame), the operator gate (E2E, MAC and nonce when keyed), the watches
for a second talker, the preallocated frames and their senders, and the counts: every frame
read lands in exactly one of them (``frames_summary``).  ``controller.hardware`` runs the
cycle on it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import can

from controller.contract import OperatorQueue, SampleMaker, Sampling
from uwarm_common.codec import Codec, Receiver, Status, Transmitter
from uwarm_common.frames import stream_sender
from uwarm_common.port import BusPort, InterleaveWatch, LinkCounts, OwnIdWatch, message_for
from uwarm_common.protocol import FaultReason, OpTarget
from uwarm_common.runlog import FrameBytes, RecordLog
from uwarm_common.secoc import OperatorGate
from uwarm_common.secured import ClassicSecuredReceiver, authenticator_of, cyclic_receiver
from uwarm_common.streams import (
    Challenge,
    ChallengeFrames,
    ControllerStatusFrames,
    FeedbackFrames,
    JointFeedback,
    OperatorFrames,
    TorqueCommand,
    TorqueFrames,
)
from uwarm_common.timing import now_ns
from uwarm_common.verdict import VerdictFrames

# our own status and challenge frames: what comes back on them is our echo (udp_multicast
# loops frames back) or someone else's (NOT_OURS)
OWN_STATUS = ("CONTROLLER_STATUS", "CONTROLLER_SURFACE", "CONTROLLER_TRACKING",
              "CONTROLLER_CHALLENGE", "CONTROLLER_VERDICT")


class DbcLink(LinkCounts):
    def __init__(self, bus: can.BusABC, codec: Codec, counter_max_delta: int,
                 crc_error_limit: int, clock: Callable[[], int] = now_ns,
                 key: bytes | None = None, frame_key: bytes | None = None, *,
                 sampling: Sampling, torque_log: RecordLog | None = None) -> None:
        """``sampling``: lockstep or real time, and how samples are judged
        (``SampleMaker``); ``torque_log``: every torque frame sent, byte-exact."""
        self.port = BusPort(bus, clock)
        self.lockstep = sampling.lockstep
        self.clock = clock
        self.crc_error_limit = crc_error_limit
        self._streams(codec, counter_max_delta, frame_key, key)
        self.counts_per_rev = codec.encoder_counts_per_rev("ENCODER_FEEDBACK",
                                                           "Encoder_Joint1")
        fb = self.feedback_frames.message
        self.counter_modulus = 1 << fb.signals[fb.counter_index].length
        self.sampler = SampleMaker(sampling, self.counter_modulus)
        self.feedback = JointFeedback()
        self.fresh = False  # a new feedback frame arrived since the last ``read``
        self.operator = OperatorQueue()
        self.verdict = FaultReason.NONE  # for the supervisor; cleared by it
        self.crc_run = 0
        self.count_frames()
        self.torque = TorqueCommand()
        self.torque_sent = 0
        self.torque_log = torque_log
        self._tx_row = FrameBytes()
        self._frames_to_send(codec, key)
        self._last_feedback: bytes | bytearray | None = None  # for ``rehearse``
        # what ``handle`` acts on; our own torque ID too, to see a second talker on it
        self._wanted = (self.feedback_id, self.operator_id, self.plant_challenge_id,
                        self.torque_id) + ((self.feedback_auth_id,)
                                           if self.feedback_auth_id >= 0 else ())
        self.port.receive_only(self._wanted)
        self.routes: dict[int, Callable[[can.Message], int]] = {}  # route(): XCP's IDs
        self.routed_accepted = self.routed_rejected = 0

    def _streams(self, codec: Codec, counter_max_delta: int, frame_key: bytes | None,
                 key: bytes | None) -> None:
        """The frames, their receivers, the operator gate, the second-talker watches."""
        self.feedback_frames = FeedbackFrames(codec)
        self.operator_frames = OperatorFrames(codec)
        self.torque_frames = TorqueFrames(codec, stream_sender(codec, "TORQUE_COMMAND", True,
                                                             frame_key))
        self.status_frames = ControllerStatusFrames(codec)
        self.challenge_frames = ChallengeFrames(codec, "CONTROLLER_CHALLENGE")
        self.plant_challenge_frames = ChallengeFrames(codec, "PLANT_CHALLENGE")
        # lockstep: frames come when the plant steps, not on a clock: no silence limit
        self.rx_feedback = cyclic_receiver(codec, "ENCODER_FEEDBACK", counter_max_delta,
                                           frame_key, sync_gap_ns=0 if self.lockstep else None)
        if isinstance(self.rx_feedback, Receiver):  # bound classic stream: the run's epoch
            self.rx_feedback.latch_epoch_change = True
        # secured classic: a feedback frame waits for its ENCODER_AUTH frame, used only then
        rx = self.rx_feedback
        self.rx_feedback_auth = rx if isinstance(rx, ClassicSecuredReceiver) \
            and rx.authenticator is not None else None
        auth = authenticator_of(codec, "ENCODER_FEEDBACK")
        self.feedback_auth_id = auth.frame_id if self.rx_feedback_auth is not None \
            and auth is not None else -1
        self.epoch_latched = False  # the plant's epoch changed: EPOCH_CHANGED until RESET
        self.secured = frame_key is not None
        self.gate = OperatorGate(self.operator_frames.message, key, OpTarget.CONTROLLER,
                                 self.clock())
        self.rx_operator = self.gate.rx
        self.rx_plant_challenge = Receiver(self.plant_challenge_frames.message, None)
        # the plant's status and verdict: counted (checked), not acted on
        self.rx_plant_other = {codec[n].frame_id: Receiver(codec[n], None)
                               for n in ("PLANT_STATUS", "PLANT_VERDICT")}
        self.challenge = Challenge()
        self.plant_challenge = Challenge()
        self.own_torque = OwnIdWatch()
        self.feedback_watch = InterleaveWatch()
        self.feedback_id = self.feedback_frames.message.frame_id
        self.operator_id = self.operator_frames.message.frame_id
        self.torque_id = self.torque_frames.message.frame_id
        self.fd_ids = frozenset(m.frame_id for m in (self.feedback_frames.message,
                                                      self.torque_frames.message) if m.is_fd)
        self.plant_challenge_id = self.plant_challenge_frames.message.frame_id
        self.own_status_ids = frozenset(codec[n].frame_id for n in OWN_STATUS)
        self.own_status = OwnIdWatch(64)  # 5 IDs, each up to 1 kHz (lockstep challenge)

    def _frames_to_send(self, codec: Codec, key: bytes | None) -> None:
        """The preallocated frames we send, each with its sender."""
        tq = self.torque_frames.message
        self._msg_torque = message_for(tq.frame_id, tq.length, tq.is_fd)
        self._msg_status = message_for(self.status_frames.status.codec.frame_id, 8)
        self._msg_surface = message_for(self.status_frames.surface.codec.frame_id, 8)
        self._msg_tracking = message_for(self.status_frames.tracking.codec.frame_id, 8)
        self._msg_challenge = message_for(self.challenge_frames.message.frame_id, 8)
        self.verdict_frames = VerdictFrames(codec, "CONTROLLER_VERDICT", key)
        self.iv_state, self.iv_fault, self.iv_refusal = (self.verdict_frames.index(f) for f in (
            "State", "FaultReason", "LastRefusal"))
        self._msg_verdict = message_for(self.verdict_frames.codec.frame_id, 8)
        # each sends its preallocated frame as it is at the call (a template on udp_multicast)
        sender = self.port.sender
        self._send_torque, self._send_status, self._send_surface, self._send_tracking, \
            self._send_challenge, self._send_verdict = (sender(m) for m in (
                self._msg_torque, self._msg_status, self._msg_surface, self._msg_tracking,
                self._msg_challenge, self._msg_verdict))

    def rehearse(self) -> None:
        """In the spin tail before a deadline (the node's rehearsal): the feedback decode,
        the torque encode and the socket's receive once, on copies of their own, nothing
        sent, taken or changed; the cycle then finds their code and data in the caches
        (a cycle's read took ~20 % less so, measured in real-time runs here)."""
        if self._last_feedback is not None and isinstance(self.rx_feedback, Receiver):
            self.rx_feedback.rehearse(self._last_feedback)
        tx = self.torque_frames.tx
        if isinstance(tx, Transmitter):
            tx.rehearse()
        self.port.rehearse()

    def route(self, frame_ids: tuple[int, ...], handler: Callable[[can.Message], int]
              ) -> Callable[[can.Message], bool]:
        """Frames on these IDs go to ``handler`` (returns 1 if it rejected the frame), not
        UNKNOWN_ID; returns the send for its answers (controller.xcp)."""
        for fid in frame_ids:
            self.routes[fid] = handler
        self.port.receive_only(self._wanted + tuple(self.routes))
        return self.port.send

    # ------------------------------------------------------------------ accounting
    def rejected_total(self) -> int:
        paired = self.rx_feedback_auth
        auth = sum(paired.auth_rejected) if paired is not None else 0
        return (sum(self.rx_feedback.rejected) + auth + sum(self.rx_operator.rejected)
                + sum(self.rx_plant_challenge.rejected)
                + sum(sum(rx.rejected) for rx in self.rx_plant_other.values())
                + self.unknown_id + self.not_data + self.port.receive_errors
                + self.gate.over_budget + self.foreign + self.not_ours + self.routed_rejected)

    def accepted_total(self) -> int:
        """Frames judged and not rejected: acted on, or counted as traffic."""
        paired = self.rx_feedback_auth
        auth = paired.auth_accepted if paired is not None else 0
        return (self.rx_feedback.accepted + auth + self.rx_operator.accepted
                + self.rx_plant_challenge.accepted + self._other_accepted()
                + self.own_echo + self.routed_accepted)

    def _other_accepted(self) -> int:
        return sum(rx.accepted for rx in self.rx_plant_other.values())

    def frames_summary(self) -> dict[str, Any]:
        paired = self.rx_feedback_auth
        if paired is not None:
            paired.expire(None)  # the end: a frame still without its authenticator is refused
        auth_rejected = paired.auth_rejected if paired is not None else [0] * len(Status)
        rejected = self.rejected_by_reason(
            (self.rx_feedback.rejected, auth_rejected, self.rx_operator.rejected,
             self.rx_plant_challenge.rejected,
             *(rx.rejected for rx in self.rx_plant_other.values())), self.gate.over_budget)
        rejected["ROUTED_REFUSED"] = self.routed_rejected  # e.g. XCP's queue full
        return {
            "encoder_accepted": self.rx_feedback.accepted,
            "encoder_lost": self.rx_feedback.lost,
            "encoder_auth_accepted": paired.auth_accepted if paired is not None else 0,
            "encoder_auth_rejected": sum(auth_rejected),
            "encoder_unauthenticated": self.rx_feedback.rejected[Status.UNAUTHENTICATED],
            "operator_accepted": self.rx_operator.accepted,
            "operator_rejected": sum(self.rx_operator.rejected),  # E2E, also in ``rejected``
            "operator_displaced": self.operator.displaced,
            "operator_stops": self.operator.stops,
            "plant_challenge_accepted": self.rx_plant_challenge.accepted,
            "other_node_traffic": self._other_accepted(),
            "own_echo": self.own_echo,
            "handled": self.handled,  # = accepted + rejected - RECEIVE_ERROR (not handled)
            "accepted": self.accepted_total(),
            "rejected": rejected,
            "torque_sent": self.torque_sent,
            "send_errors": self.port.send_errors,
            "error_frames": self.port.error_frames,
            "discarded_before_start": self.port.discarded_before_start,
            "socket_drops": self.port.socket_drops(),
            "kernel_filters": self.port.kernel_filters,
            "last_bus_error": self.port.last_error,
            "bus_conflict_windows": self.feedback_watch.tripped,
            "epoch_changes": self.rx_feedback.epoch_changes
            if isinstance(self.rx_feedback, Receiver) else 0,
            "epoch_latched": self.epoch_latched,
            "operator_authenticated": self.gate.authenticated,
            "secured_cyclic_frames": self.secured,
        }
