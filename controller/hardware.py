"""The controller's hardware interface: frames in, typed values out, and back.

``drain`` handles what arrived since the last cycle: ENCODER_FEEDBACK into ``feedback`` (with
its arrival time, from the kernel's receive timestamp where there is one), OPERATOR_COMMAND
into ``operator`` (stops latched, never queued), and every other frame counted: the plant's
status checked (E2E) and counted as other-node traffic, our own status and challenge frames
looped back counted as echoes (one on those IDs we did not send is rejected, NOT_OURS), the
rest rejected with a reason.  So every frame read lands in exactly one count.
E2E verdicts that must fault the controller (a run of CRC errors, a counter jump) are left in
``verdict``.  ``write_*`` turn typed values into frames.  ``controller.contract`` makes
these the contract's values (``read`` -> Inputs, ``write`` <- Outputs).  No other
controller module knows a frame ID, a signal or a counter.

The two cyclic streams are freshness-bound (their CRC covers the sender's epoch, published
in its challenge frame), so a recording replayed later fails.  Operator commands that can
move the arm are checked against this node's challenge nonce when a key is configured.  A
frame on our own TORQUE_COMMAND ID that we did not send, or a feedback stream that starts to
repeat and jump (two senders interleaving), is a BUS_CONFLICT verdict.

The bus link (frames, receivers, transmitters, the operator gate, the counts) is
``controller.dbc_link``'s, one for both DBC profiles; this class runs the cycle on it.

``frame_key`` (the secured CAN FD profile, ``--fd``): the two cyclic streams are CAN FD frames
that carry a freshness value (the sender's microsecond clock) and a truncated CMAC instead of
being epoch-bound, so a node without the key can neither forge nor replay them.  The secured
classic profile (``--secured-classic``): the feedback frame carries no MAC; it is held until
its ENCODER_AUTH frame arrives and the pair verifies, and only then is it ``feedback``.
"""

from __future__ import annotations

from collections.abc import Callable

import can

from controller.contract import CyclicIO, OperatorCommands
from controller.dbc_link import DbcLink
from uwarm_common.codec import Receiver, Status
from uwarm_common.port import is_protocol_data
from uwarm_common.protocol import FaultReason, OpCommand
from uwarm_common.runlog import fill_frame_bytes
from uwarm_common.streams import ControllerStatus

_OK = Status.OK  # a module name: an enum member's lookup costs ~0.5 us here


class ControllerHardware(DbcLink, CyclicIO, OperatorCommands):
    phase_lockable = True  # the plant sends on its own clock: the controller can lock to it
    ready = True  # the plant needs no start-up walk before it can be enabled
    fault_stop = False  # the last Outputs' stop (enable off is this profile's stop)

    # ------------------------------------------------------------------ life
    def start(self, keep_alive: Callable[[], bool]) -> None:
        """Nothing to set up: the plant speaks as soon as it runs."""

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
            self.not_data_frame(msg)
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
