"""The controller's hardware interface: frames in, typed values out, and back.

``drain`` handles what arrived since the last cycle: ENCODER_FEEDBACK into ``feedback`` (with
its arrival time, from the kernel's receive timestamp where there is one), OPERATOR_COMMAND
into ``operator`` (stops latched, never queued), and every other frame counted: the plant's
status checked (E2E) and counted as other-node traffic, our own status and challenge frames
looped back counted as echoes (one on those IDs we did not send is rejected, NOT_OURS), the
rest rejected with a reason.  So every frame read lands in exactly one count.
E2E verdicts that must fault the controller (a run of CRC errors, a counter jump) are left in
``verdict``.  ``write_*`` turn typed values into frames.  ``controller.cyclic_io`` makes
these the contract's values (``read`` -> Inputs, ``write`` <- Outputs).  No other
controller module knows a frame ID, a signal or a counter.

The two cyclic streams are freshness-bound (their CRC covers the sender's epoch, published
in its challenge frame), so a recording replayed later fails.  Operator commands that can
move the arm are checked against this node's challenge nonce when a key is configured.  A
frame on our own TORQUE_COMMAND ID that we did not send, or a feedback stream that starts to
repeat and jump (two senders interleaving), is a BUS_CONFLICT verdict.

``frame_key`` (the secured CAN FD profile, ``--fd``): the two cyclic streams are CAN FD frames
that carry a freshness value (the sender's microsecond clock) and a truncated CMAC instead of
being epoch-bound, so a node without the key can neither forge nor replay them.  The secured
classic profile (``--secured-classic``): the feedback frame carries no MAC; it is held until
its ENCODER_AUTH frame arrives and the pair verifies, and only then is it ``feedback``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import can

from controller.cyclic_io import CyclicIO
from controller.operator_commands import OperatorCommands, OperatorQueue
from controller.sampling import SampleMaker, Sampling
from uwarm_common.codec import Codec, Receiver, Status, Transmitter
from uwarm_common.conflict import InterleaveWatch, OwnIdWatch
from uwarm_common.frames import (
    Challenge,
    ChallengeFrames,
    ControllerStatus,
    ControllerStatusFrames,
    FeedbackFrames,
    JointFeedback,
    OperatorFrames,
    TorqueCommand,
    TorqueFrames,
)
from uwarm_common.port import BusPort, is_protocol_data, message_for
from uwarm_common.protocol import (
    FaultReason,
    OpCommand,
    OpTarget,
)
from uwarm_common.runlog import FrameBytes, RecordLog, fill_frame_bytes
from uwarm_common.secoc import OperatorGate
from uwarm_common.secured import ClassicSecuredReceiver, authenticator_of, cyclic_receiver
from uwarm_common.timing import now_ns
from uwarm_common.verdict import VerdictFrames

_OK = Status.OK  # a module name: an enum member's lookup costs ~0.5 us here


class ControllerHardware(CyclicIO, OperatorCommands):
    phase_lockable = True  # the plant sends on its own clock: the controller can lock to it
    ready = True  # the plant needs no start-up walk before it can be enabled
    fault_stop = False  # the last Outputs' stop (enable off is this profile's stop)

    def __init__(self, bus: can.BusABC, codec: Codec, counter_max_delta: int,
                 crc_error_limit: int, clock: Callable[[], int] = now_ns,
                 key: bytes | None = None, frame_key: bytes | None = None, *,
                 sampling: Sampling, torque_log: RecordLog | None = None) -> None:
        """``sampling``: lockstep or real time, and how samples are judged
        (``SampleMaker``); ``torque_log``: every torque frame sent, byte-exact."""
        self.port = BusPort(bus, clock)
        self.lockstep = lockstep = sampling.lockstep
        self.clock = clock
        self.crc_error_limit = crc_error_limit
        self.feedback_frames = FeedbackFrames(codec)
        self.operator_frames = OperatorFrames(codec)
        self.torque_frames = TorqueFrames(codec, bound=True, key=frame_key)
        self.status_frames = ControllerStatusFrames(codec)
        self.challenge_frames = ChallengeFrames(codec, "CONTROLLER_CHALLENGE")
        self.plant_challenge_frames = ChallengeFrames(codec, "PLANT_CHALLENGE")
        # lockstep: frames come when the plant steps, not on a clock: no silence limit
        self.rx_feedback = cyclic_receiver(codec, "ENCODER_FEEDBACK", counter_max_delta,
                                           frame_key, sync_gap_ns=0 if lockstep else None)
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
        self.gate = OperatorGate(self.operator_frames.message, key, OpTarget.CONTROLLER, clock())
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
        # our own status and challenge frames: what comes back on them is our echo
        # (udp_multicast loops frames back) or someone else's (NOT_OURS)
        self.own_status_ids = frozenset(codec[n].frame_id for n in (
            "CONTROLLER_STATUS", "CONTROLLER_SURFACE", "CONTROLLER_TRACKING",
            "CONTROLLER_CHALLENGE", "CONTROLLER_VERDICT"))
        self.own_status = OwnIdWatch(64)  # 5 IDs, each up to 1 kHz (lockstep challenge)
        self.own_echo = 0  # our own frames looped back (torque, status, challenge)
        self.not_ours = 0  # frames on our status/challenge IDs we did not send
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
        self.unknown_id = 0
        self.not_data = 0
        self.foreign = 0  # frames on our own ID that we did not send
        self.torque = TorqueCommand()
        self.torque_sent = 0
        self.torque_log = torque_log
        self._tx_row = FrameBytes()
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
        self.handled = 0  # frames ``handle`` judged: each lands in exactly one count
        self._last_feedback: bytes | bytearray | None = None  # for ``rehearse``
        # what ``handle`` acts on; our own torque ID too, to see a second talker on it
        self._wanted = (self.feedback_id, self.operator_id, self.plant_challenge_id,
                        self.torque_id) + ((self.feedback_auth_id,)
                                           if self.feedback_auth_id >= 0 else ())
        self.port.receive_only(self._wanted)
        self.routes: dict[int, Callable[[can.Message], int]] = {}  # route(): XCP's IDs
        self.routed_accepted = self.routed_rejected = 0

    def route(self, frame_ids: tuple[int, ...], handler: Callable[[can.Message], int]
              ) -> Callable[[can.Message], bool]:
        """Frames on these IDs go to ``handler`` (returns 1 if it rejected the frame), not
        UNKNOWN_ID; returns the send for its answers (controller.xcp)."""
        for fid in frame_ids:
            self.routes[fid] = handler
        self.port.receive_only(self._wanted + tuple(self.routes))
        return self.port.send

    # ------------------------------------------------------------------ life
    def start(self, keep_alive: Callable[[], bool]) -> None:
        """Nothing to set up: the plant speaks as soon as it runs."""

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

    def discard_backlog(self) -> None:
        """Real time, right before the first cycle: what queued while we set up is not ours."""
        self.port.discard_backlog()

    def close(self) -> None:
        """Nothing beyond the zero-torque frames."""

    # ------------------------------------------------------------------ read
    def drain(self, now: int) -> int:
        """Handle every frame waiting; returns how many were rejected."""
        errors_before = self.port.receive_errors
        rejected = 0
        recv = self.port.recv
        msg = recv(0.0)
        while msg is not None:
            rejected += self.handle(msg)
            msg = recv(0.0)
        paired = self.rx_feedback_auth
        if paired is not None:  # feedback frames whose authenticator is overdue: refused
            rejected += paired.expire(now)
        return rejected + self.port.receive_errors - errors_before

    def read_one(self, timeout: float) -> bool:
        """Lockstep: at most one frame (waiting up to ``timeout``); True if it was feedback."""
        msg = self.port.recv(timeout)
        if msg is None:
            return False
        before = self.rx_feedback.accepted
        self.handle(msg)
        return self.rx_feedback.accepted != before

    def handle(self, msg: can.Message) -> int:
        self.handled += 1
        if not is_protocol_data(msg, self.fd_ids):
            if msg.is_error_frame:
                self.port.error_frames += 1
            self.not_data += 1
            return 1
        fid = msg.arbitration_id
        if fid == self.feedback_id:
            rx = self.rx_feedback
            # the frame's own arrival time: after a stall of ours the backlog's frames carry
            # the times they really came, so the receiver's silence check sees the truth
            arrival = self.port.arrival_ns(msg)
            if self.rx_feedback_auth is not None:  # judged with its authenticator frame
                return 0 if self.rx_feedback_auth.hold(msg.data, arrival) else 1
            self._last_feedback = msg.data  # the rehearsal decodes it again (a fresh object)
            return self._feedback_verdict(rx.accept(msg.data, arrival), arrival)
        if fid == self.feedback_auth_id and self.rx_feedback_auth is not None:
            paired = self.rx_feedback_auth
            status = paired.authenticate(msg.data, self.port.arrival_ns(msg))
            return self._feedback_verdict(status, paired.sample_ns)
        return self._handle_other(msg, fid)

    def _feedback_verdict(self, status: Status, arrival: int) -> int:
        """A feedback sample's verdict (secured classic: its pair's): OK, it is ``feedback``."""
        rx = self.rx_feedback
        if self.feedback_watch.observe(status):
            self.verdict = FaultReason.BUS_CONFLICT  # two senders interleaving
        if status == _OK:
            self.feedback_frames.unpack(rx.values, self.feedback)
            self.feedback.arrival_ns = arrival
            self.fresh = True
            self.crc_run = 0
            return 0
        if status == Status.BAD_CRC:
            self.crc_run += 1
            if self.crc_run >= self.crc_error_limit:
                self.verdict = FaultReason.CRC_ERRORS
        elif status == Status.COUNTER_JUMP:
            self.verdict = FaultReason.COUNTER_JUMP
        return 1

    def _handle_other(self, msg: can.Message, fid: int) -> int:
        if fid == self.operator_id:
            return self._judge_operator(msg.data)
        if fid == self.plant_challenge_id:
            rx = self.rx_plant_challenge
            if rx.accept(msg.data) != Status.OK:
                return 1
            self.plant_challenge_frames.unpack(rx.values, self.plant_challenge)
            self._sync_feedback(self.plant_challenge.epoch, self.port.arrival_ns(msg))
            return 0
        if fid == self.torque_id:
            if self.own_torque.seen(msg.data):  # not ours: a second talker on our ID
                self.foreign += 1
                self.verdict = FaultReason.BUS_CONFLICT
                return 1
            self.own_echo += 1  # our own echo (udp_multicast loops frames back)
            return 0
        if fid in self.own_status_ids:
            if self.own_status.seen(msg.data):
                self.not_ours += 1  # not ours; not acted on (the operator tool's concern)
                return 1
            self.own_echo += 1
            return 0
        routed = self.routes.get(fid)
        if routed is not None:
            rejected = routed(msg)
            self.routed_accepted += 1 - rejected
            self.routed_rejected += rejected
            return rejected
        other = self.rx_plant_other.get(fid)
        if other is not None:
            # the plant's status: not ours to act on (its bits come in the feedback), but
            # checked, so that a frame on this ID is counted as traffic or as rejected
            return 0 if other.accept(msg.data) == Status.OK else 1
        self.unknown_id += 1
        return 1

    def _judge_operator(self, data: bytes | bytearray) -> int:
        """One OPERATOR_COMMAND: the verdict frames answer the nonce it was judged under; an
        operator RESET releases a latched epoch change (the supervisor leaves FAULT)."""
        q = self.operator
        nonce, queued, displaced = self.gate.nonces.current, q.count, q.displaced
        rejected = self._operator(data)
        if self.gate.nonces.current != nonce:
            self.verdict_frames.answered = self.gate.answered  # the nonce it answered
        newest = q.event(q.count - 1) if q.count > queued or q.displaced > displaced else None
        if self.epoch_latched and newest is not None and \
                newest.command == OpCommand.RESET and not newest.refusal:
            self.epoch_latched = False
            if isinstance(self.rx_feedback, Receiver):
                self.rx_feedback.release_epoch()  # the plant's stream syncs afresh
        return rejected

    def _sync_feedback(self, epoch: int, arrival: int) -> None:
        """The plant's published epoch: syncs an unsynced stream; within the run, an epoch
        its stream cannot have reached (a restarted plant, or a forged challenge) is the
        EPOCH_CHANGED fault, latched (no feedback accepted) until an operator RESET."""
        rx = self.rx_feedback
        if not isinstance(rx, Receiver):
            return  # secured profile: the freshness is in the frame
        rx.synchronise(epoch, arrival)
        if rx.epoch_latched and not self.epoch_latched:
            self.epoch_latched = True
            self.verdict = FaultReason.EPOCH_CHANGED

    # ------------------------------------------------------------------ write
    def write_torque(self, tau1: float, tau2: float, enable: bool) -> None:
        cmd = self.torque
        cmd.tau1, cmd.tau2, cmd.enable = tau1, tau2, enable
        counter = self.feedback.counter
        cmd.echo_counter = counter if counter >= 0 else 0
        self._msg_torque.data[:] = self.torque_frames.pack(cmd)
        self.own_torque.sent(self._msg_torque.data)
        if self.torque_log is not None:  # before it can be on the bus
            self.torque_log.append(fill_frame_bytes(self._tx_row, self._msg_torque.data))
        self._send_torque()
        self.torque_sent += 1

    def write_challenge(self, refusal: int) -> None:
        """Nonce, last refusal and the torque stream's epoch (receivers sync on it)."""
        ch = self.challenge
        ch.nonce = self.gate.nonces.tick(self.clock())
        ch.refusal = refusal
        ch.epoch = self.torque_frames.tx.epoch
        self._msg_challenge.data[:] = self.challenge_frames.pack(ch)
        self.own_status.sent(self._msg_challenge.data)
        self._send_challenge()

    def write_status(self, st: ControllerStatus, refusal: int) -> None:
        st.rejected = self.rejected_total()  # our own count, as of now
        self.write_challenge(refusal)
        frames, own = self.status_frames, self.own_status.sent
        self._msg_status.data[:] = frames.pack_status(st)
        own(self._msg_status.data)
        self._send_status()
        self._msg_surface.data[:] = frames.pack_surface(st)
        own(self._msg_surface.data)
        self._send_surface()
        self._msg_tracking.data[:] = frames.pack_tracking(st)
        own(self._msg_tracking.data)
        self._send_tracking()
        self.write_verdict(st.state, st.fault, refusal)

    def write_verdict(self, state: int, fault: int, refusal: int) -> None:
        """CONTROLLER_VERDICT: state, fault and refusal, MAC'd to the last judged nonce."""
        vf = self.verdict_frames
        v = vf.values
        v[self.iv_state], v[self.iv_fault], v[self.iv_refusal] = state, fault, refusal
        self._msg_verdict.data[:] = vf.pack()
        self.own_status.sent(self._msg_verdict.data)
        self._send_verdict()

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
        rejected = {Status(i).name: n + auth_rejected[i] + self.rx_operator.rejected[i]
                    + self.rx_plant_challenge.rejected[i]
                    + sum(rx.rejected[i] for rx in self.rx_plant_other.values())
                    for i, n in enumerate(self.rx_feedback.rejected) if i}
        rejected["UNKNOWN_ID"] += self.unknown_id
        rejected["NOT_DATA"] += self.not_data
        rejected["RECEIVE_ERROR"] = self.port.receive_errors
        rejected["MAC_BUDGET"] = self.gate.over_budget
        rejected["FOREIGN_SENDER"] = self.foreign
        rejected["NOT_OURS"] = self.not_ours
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
