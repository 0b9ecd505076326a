"""The plant's hardware interface: the drive end of the bus, with the fault injector on it.

``read`` drains what arrived: each valid TORQUE_COMMAND goes to ``on_torque`` as a typed
value (with its arrival time from the kernel's receive timestamp where there is one),
OPERATOR_COMMAND e-stop/reset to ``on_operator`` at once (no queue: a stop can never wait
for room, nor be pushed out); every other frame is counted: the controller's status frames
checked (E2E) and counted as other-node traffic, our own status and challenge frames looped
back counted as echoes (one on those IDs we did not send is rejected, NOT_OURS), the rest
rejected with a reason.  So every frame read lands in exactly one count.

``write_feedback`` sends ENCODER_FEEDBACK through the injector (drop, corrupt, duplicate,
delay, reorder) and remembers when each alive counter went out, so the echo in the torque
frame gives the encoder -> torque latency on one clock.

Both cyclic streams are freshness-bound (the CRC covers the sender's epoch, published in its
challenge frame); the plant's e-stop RESET is checked against its challenge nonce when a key
is configured.  A frame on our own ENCODER_FEEDBACK ID that we did not send, or a torque
stream with interleaved counters, sets ``conflict`` (the node latches zero torque).

``frame_key`` (the secured CAN FD profile, ``--fd``): the cyclic streams are CAN FD frames with
a freshness value and a truncated CMAC; a torque frame that does not verify never reaches
the drive, so a sender without the key cannot feed the watchdog even when the controller is
gone.  The secured classic profile (``--secured-classic``): each feedback frame is followed
by its ENCODER_AUTH frame (the MAC that does not fit in the feedback's 8 bytes).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import can

from plant_emulator.faults import BusFaultInjector, BusFaults, SendSchedule
from uwarm_common.codec import Codec, Receiver, Status
from uwarm_common.conflict import InterleaveWatch, OwnIdWatch
from uwarm_common.frames import (
    Challenge,
    ChallengeFrames,
    FeedbackFrames,
    JointFeedback,
    OperatorEvent,
    OperatorFrames,
    PlantStatus,
    PlantStatusFrames,
    TorqueCommand,
    TorqueFrames,
)
from uwarm_common.port import BusPort, is_protocol_data, message_for
from uwarm_common.protocol import FaultReason, OpTarget, State
from uwarm_common.secoc import OperatorInbox
from uwarm_common.secured import ClassicSecuredTransmitter, authenticator_of, cyclic_receiver
from uwarm_common.timing import now_ns
from uwarm_common.verdict import VerdictFrames

LOST_ON_BUS = -2  # read_one: a torque frame the injector dropped before the drive saw it
NOTHING = -1
REJECTED, DROPPED, OPERATOR, KNOWN = -1, -2, -3, -4  # _handle's codes (>= 0: torque)


class PlantHardware:
    def __init__(self, bus: can.BusABC, codec: Codec, counter_max_delta: int,
                 faults: BusFaults, lockstep: bool, clock: Callable[[], int] = now_ns,
                 key: bytes | None = None, frame_key: bytes | None = None) -> None:
        self.port = BusPort(bus, clock)
        self.clock = clock
        self.lockstep = lockstep
        self.torque_frames = TorqueFrames(codec)
        self.operator_frames = OperatorFrames(codec)
        self.feedback_frames = FeedbackFrames(codec, bound=True, key=frame_key)
        self.status_frames = PlantStatusFrames(codec)
        self.challenge_frames = ChallengeFrames(codec, "PLANT_CHALLENGE")
        self.controller_challenge_frames = ChallengeFrames(codec, "CONTROLLER_CHALLENGE")
        # lockstep: frames come when the controller answers, not on a clock: no silence limit
        self.rx_torque = cyclic_receiver(codec, "TORQUE_COMMAND", counter_max_delta,
                                         frame_key, sync_gap_ns=0 if lockstep else None)
        if isinstance(self.rx_torque, Receiver):  # bound classic stream: the run's epoch
            self.rx_torque.latch_epoch_change = True
        self.epoch_changed = False  # latched with ``conflict`` until the operator's RESET
        self.secured = frame_key is not None
        self.gate = OperatorInbox(self.operator_frames.message, key, OpTarget.PLANT, clock())
        self.rx_operator = self.gate.rx
        self.rx_controller_challenge = Receiver(self.controller_challenge_frames.message, None)
        status = codec["CONTROLLER_STATUS"]
        self.rx_controller_status = Receiver(status, None)
        self.controller_status_id = status.frame_id
        self.i_ctrl_state, self.i_ctrl_fault = status.indices("CtrlStatus_State",
                                                              "CtrlStatus_FaultReason")
        self.challenge = Challenge()
        self.controller_challenge = Challenge()
        self.own_feedback = OwnIdWatch(64)  # delayed/reordered injections go out late
        self.torque_watch = InterleaveWatch()
        self.conflict = False  # a second talker was seen: the node latches zero torque
        self.foreign = 0
        self.torque_id = self.torque_frames.message.frame_id
        self.operator_id = self.operator_frames.message.frame_id
        self.feedback_id = self.feedback_frames.message.frame_id
        self.fd_ids = frozenset(m.frame_id for m in (self.feedback_frames.message,
                                                      self.torque_frames.message) if m.is_fd)
        self.controller_challenge_id = self.controller_challenge_frames.message.frame_id
        # the controller's other status frames: checked and counted, not acted on
        self.rx_controller_other = {codec[n].frame_id: Receiver(codec[n], None) for n in (
            "CONTROLLER_SURFACE", "CONTROLLER_TRACKING", "CONTROLLER_VERDICT")}
        # our own status and challenge: what comes back is our echo or someone else's
        self._other_rx = (self.rx_operator, self.rx_controller_challenge,
                          self.rx_controller_status, *self.rx_controller_other.values())
        self.own_status_ids = frozenset(codec[n].frame_id for n in (
            "PLANT_STATUS", "PLANT_CHALLENGE", "PLANT_VERDICT"))
        self.own_status = OwnIdWatch(32)
        self.own_echo = 0  # our own frames looped back (feedback, status, challenge)
        self.not_ours = 0  # frames on our status/challenge IDs we did not send
        self.handled = 0  # frames ``handle`` judged: each lands in exactly one count
        self.counts_per_rev = codec.encoder_counts_per_rev("ENCODER_FEEDBACK",
                                                           "Encoder_Joint1")
        fb = self.feedback_frames.message
        self.sent_ns = [0] * (1 << fb.signals[fb.counter_index].length)  # per alive counter
        # secured classic: each feedback frame is followed by its ENCODER_AUTH frame
        tx = self.feedback_frames.tx
        auth = authenticator_of(codec, "ENCODER_FEEDBACK")
        self.feedback_tx_auth = tx if isinstance(tx, ClassicSecuredTransmitter) \
            and tx.authenticator is not None else None
        self.feedback_auth_id = auth.frame_id if self.feedback_tx_auth is not None \
            and auth is not None else -1
        self._msg_auth = message_for(auth.frame_id, auth.length) \
            if self.feedback_tx_auth is not None and auth is not None else None
        self.own_auth = OwnIdWatch(64)
        self.auth_sent = 0
        self.injector = BusFaultInjector(faults)
        # what the injector plans for is the pair: the authenticator goes (or is lost,
        # delayed, repeated, held back) with its frame, so it always follows it
        self.schedule = SendSchedule[tuple[can.Message, can.Message | None]](
            self._send_own, clock, lockstep)
        self.torque = TorqueCommand()
        self.torque_data: bytes | bytearray = b""  # the accepted torque frame's payload
        self.operator = OperatorEvent()
        self.unknown_id = 0
        self.not_data = 0
        self._msg_feedback = message_for(fb.frame_id, fb.length, fb.is_fd)
        self._own_pair = (self._msg_feedback, self._msg_auth)  # no tuple per period
        self._msg_status = message_for(self.status_frames.tx.codec.frame_id, 8)
        self._msg_challenge = message_for(self.challenge_frames.message.frame_id, 8)
        self.verdict_frames = VerdictFrames(codec, "PLANT_VERDICT", key)
        self.iv = tuple(self.verdict_frames.index(f) for f in (
            "Estopped", "WatchdogLatched", "Conflict", "EpochChanged", "LastRefusal"))
        self._msg_verdict = message_for(self.verdict_frames.codec.frame_id, 8)
        # what ``handle`` acts on; our own feedback ID too, to see a second talker on it
        self.port.receive_only((self.torque_id, self.operator_id, self.controller_challenge_id,
                                self.controller_status_id, self.feedback_id)
                               + ((self.feedback_auth_id,) if self.feedback_auth_id >= 0 else ()))

    # ------------------------------------------------------------------ read
    def discard_backlog(self) -> None:
        """Real time, right before the first period: what queued while we set up is not
        ours (a restarted plant would otherwise judge a dead controller's queued frames)."""
        self.port.discard_backlog()

    def read(self, now: int, on_torque: Callable[[TorqueCommand, int], None],
             on_operator: Callable[[OperatorEvent], None]) -> int:
        """Handle every frame waiting; returns how many were rejected."""
        errors_before = self.port.receive_errors
        rejected = 0
        recv = self.port.recv
        msg = recv(0.0)
        while msg is not None:
            code = self.handle(msg)
            if code >= 0:
                on_torque(self.torque, now)
            elif code == OPERATOR:
                on_operator(self.operator)
            elif code == REJECTED:
                rejected += 1
            msg = recv(0.0)
        return rejected + self.port.receive_errors - errors_before

    def read_one(self, timeout: float) -> tuple[int, bool]:
        """Lockstep: at most one frame.  (echo counter of an accepted torque frame, or
        LOST_ON_BUS / NOTHING; whether an operator command arrived)."""
        msg = self.port.recv(timeout)
        if msg is None:
            return NOTHING, False
        code = self.handle(msg)
        if code >= 0:
            return self.torque.echo_counter, False
        return (LOST_ON_BUS if code == DROPPED else NOTHING), code == OPERATOR

    def handle(self, msg: can.Message) -> int:
        """>= 0: an accepted torque frame (in ``self.torque``); else a code below."""
        self.handled += 1
        if not is_protocol_data(msg, self.fd_ids):
            if msg.is_error_frame:
                self.port.error_frames += 1
            self.not_data += 1
            return REJECTED
        fid = msg.arbitration_id
        if fid == self.torque_id:
            if self.injector.active and self.injector.drop_rx():
                return DROPPED  # lost on the (emulated) bus: never reached the drive
            arrival = self.port.arrival_ns(msg)  # not now: a backlog keeps its real gaps
            status = self.rx_torque.accept(msg.data, arrival)
            if self.torque_watch.observe(status):
                self.conflict = True  # two senders interleaving on TORQUE_COMMAND
            if status != Status.OK:
                return REJECTED
            self.torque_frames.unpack(self.rx_torque.values, self.torque)
            self.torque.arrival_ns = arrival
            self.torque_data = msg.data
            return 0
        if fid == self.operator_id:
            return self._operator(msg.data)
        if fid == self.controller_challenge_id:
            rx = self.rx_controller_challenge
            if rx.accept(msg.data) != Status.OK:
                return REJECTED
            self.controller_challenge_frames.unpack(rx.values, self.controller_challenge)
            self._sync_torque(self.controller_challenge.epoch, self.port.arrival_ns(msg))
            return KNOWN
        if fid == self.controller_status_id:
            rx = self.rx_controller_status
            if rx.accept(msg.data) != Status.OK:
                return REJECTED
            v = rx.values
            if int(v[self.i_ctrl_state]) == State.FAULT and \
                    int(v[self.i_ctrl_fault]) == FaultReason.BUS_CONFLICT:
                self.conflict = True  # the controller saw a second talker: so do we
            return KNOWN
        if fid == self.feedback_id:
            return self._own_stream(self.own_feedback, msg.data)
        if fid == self.feedback_auth_id:
            return self._own_stream(self.own_auth, msg.data)
        if fid in self.own_status_ids:
            if self.own_status.seen(msg.data):
                self.not_ours += 1
                return REJECTED
            self.own_echo += 1
            return KNOWN
        other = self.rx_controller_other.get(fid)
        if other is not None:
            return KNOWN if other.accept(msg.data) == Status.OK else REJECTED
        self.unknown_id += 1
        return REJECTED

    def _own_stream(self, own: OwnIdWatch, data: bytes | bytearray) -> int:
        """A frame on one of our own cyclic IDs: our echo, or a second talker on it."""
        if own.seen(data):  # not ours
            self.foreign += 1
            self.conflict = True
            return REJECTED
        self.own_echo += 1
        return KNOWN

    def _sync_torque(self, epoch: int, arrival: int) -> None:
        """The controller's published epoch: syncs an unsynced stream; within the run, an
        epoch its stream cannot have reached (a restarted controller, or a forged challenge)
        latches zero torque like a BUS_CONFLICT, until RESET."""
        rx = self.rx_torque
        if not isinstance(rx, Receiver):
            return  # secured profile: the freshness is in the frame
        rx.synchronise(epoch, arrival)
        if rx.epoch_latched and not self.epoch_changed:
            self.epoch_changed = self.conflict = True

    @property
    def epoch_changes(self) -> int:
        """Challenge frames that carried an epoch the run's torque stream cannot have."""
        rx = self.rx_torque
        return rx.epoch_changes if isinstance(rx, Receiver) else 0

    def clear_latches(self) -> None:
        """The operator's RESET: BUS_CONFLICT and a changed epoch are released (the torque
        stream then syncs afresh on the next challenge)."""
        self.conflict = self.epoch_changed = False
        if isinstance(self.rx_torque, Receiver):
            self.rx_torque.release_epoch()

    def _operator(self, data: bytes | bytearray) -> int:
        nonce = self.gate.nonces.current
        verdict = self.gate.judge(data, self.clock())
        if self.gate.nonces.current != nonce:
            self.verdict_frames.answered = self.gate.answered  # the nonce it answered
        if verdict is None:
            return REJECTED
        if not verdict.accepted:
            return KNOWN  # refused (published in PLANT_CHALLENGE), or for the controller
        self.operator.command, self.operator.law = int(verdict.command), verdict.law
        return OPERATOR

    # ------------------------------------------------------------------ write
    def write_feedback(self, fb: JointFeedback) -> bool:
        """Send through the injector.  False: the frame will not arrive intact (in lockstep
        that skips the exchange instead of waiting for a reply that cannot come)."""
        msg = self._msg_feedback
        msg.data[:] = self.feedback_frames.pack(fb)
        self.sent_ns[fb.counter] = self.clock()
        return self._emit(msg)

    def write_status(self, st: PlantStatus) -> None:
        self.write_challenge()
        self._msg_status.data[:] = self.status_frames.pack(st)
        self.own_status.sent(self._msg_status.data)
        self.port.send(self._msg_status)
        self.write_verdict(st.estopped, st.watchdog_latched)

    def write_verdict(self, estopped: bool, watchdog_latched: bool) -> None:
        """PLANT_VERDICT: the latches and the last refusal, MAC'd to the last judged nonce."""
        vf = self.verdict_frames
        v, (i_stop, i_wd, i_conflict, i_epoch, i_refusal) = vf.values, self.iv
        v[i_stop], v[i_wd] = estopped, watchdog_latched
        v[i_conflict], v[i_epoch] = self.conflict, self.epoch_changed
        v[i_refusal] = int(self.gate.last_refusal)
        self._msg_verdict.data[:] = vf.pack()
        self.own_status.sent(self._msg_verdict.data)
        self.port.send(self._msg_verdict)

    def write_challenge(self) -> None:
        """Nonce, last refusal and the feedback stream's epoch (receivers sync on it)."""
        ch = self.challenge
        ch.nonce = self.gate.nonces.tick(self.clock())
        ch.refusal = int(self.gate.last_refusal)
        ch.epoch = self.feedback_frames.tx.epoch
        self._msg_challenge.data[:] = self.challenge_frames.pack(ch)
        self.own_status.sent(self._msg_challenge.data)
        self.port.send(self._msg_challenge)

    def _send_own(self, frames: tuple[can.Message, can.Message | None]) -> None:
        """A feedback frame, then (secured classic) its authenticator frame."""
        msg, auth = frames
        self.own_feedback.sent(msg.data)
        self.port.send(msg)
        if auth is not None:
            self.own_auth.sent(auth.data)
            self.port.send(auth)
            self.auth_sent += 1

    def _emit(self, msg: can.Message) -> bool:
        auth = self._msg_auth
        if auth is not None and self.feedback_tx_auth is not None:
            auth.data[:] = self.feedback_tx_auth.auth_buffer  # made by the feedback's pack
        if not self.injector.active:
            self._send_own(self._own_pair if msg is self._msg_feedback else (msg, auth))
            return True
        data = bytearray(msg.data)
        corrupted_before = self.injector.counts["corrupted"]
        copies, delay, hold = self.injector.plan_tx(data)
        if copies == 0:
            return False
        frame = can.Message(arbitration_id=msg.arbitration_id, data=data, is_extended_id=False,
                            is_fd=msg.is_fd, bitrate_switch=msg.bitrate_switch)
        # the authenticator of the frame as it was made: a corrupted frame fails its CRC
        auth_copy = None if auth is None else can.Message(
            arbitration_id=auth.arbitration_id, data=bytearray(auth.data), is_extended_id=False)
        self.schedule.send((frame, auth_copy), copies, delay, hold)
        return self.injector.counts["corrupted"] == corrupted_before

    def release_delayed(self, now: int) -> None:
        self.schedule.release(now)

    # ------------------------------------------------------------------ accounting
    def rejected_total(self) -> int:
        n = (sum(self.rx_torque.rejected) + self.unknown_id + self.not_data
             + self.port.receive_errors + self.gate.over_budget + self.foreign + self.not_ours)
        for rx in self._other_rx:  # no allocation: it goes out in every status frame
            n += sum(rx.rejected)
        return n

    def accepted_total(self) -> int:
        """Frames judged and not rejected: acted on, or counted as traffic (torque frames
        the fault injector dropped are counted there, ``drop_rx``)."""
        return self.rx_torque.accepted + sum(rx.accepted for rx in self._other_rx) \
            + self.own_echo

    def rejected_summary(self) -> dict[str, int]:
        others = self._other_rx
        out = {Status(i).name: n + sum(rx.rejected[i] for rx in others)
               for i, n in enumerate(self.rx_torque.rejected) if i}
        out["UNKNOWN_ID"] += self.unknown_id
        out["NOT_DATA"] += self.not_data
        out["RECEIVE_ERROR"] = self.port.receive_errors
        out["MAC_BUDGET"] = self.gate.over_budget
        out["FOREIGN_SENDER"] = self.foreign
        out["NOT_OURS"] = self.not_ours
        return out

    def frames_summary(self) -> dict[str, Any]:
        return {"torque_frames_accepted": self.rx_torque.accepted,
                "torque_frames_lost": self.rx_torque.lost,
                "other_node_traffic": self.rx_controller_challenge.accepted
                + self.rx_controller_status.accepted
                + sum(rx.accepted for rx in self.rx_controller_other.values()),
                "operator_accepted": self.rx_operator.accepted,
                "own_echo": self.own_echo,
                "encoder_auth_sent": self.auth_sent,
                "handled": self.handled,  # = accepted + rejected - RECEIVE_ERROR + drop_rx
                "accepted": self.accepted_total(),
                "send_errors": self.port.send_errors,
                "error_frames": self.port.error_frames,
                "discarded_before_start": self.port.discarded_before_start,
                "socket_drops": self.port.socket_drops(),
                "kernel_filters": self.port.kernel_filters,
                "last_bus_error": self.port.last_error,
                "bus_conflict": self.conflict,
                "bus_conflict_windows": self.torque_watch.tripped,
                "operator_authenticated": self.gate.authenticated,
                "operator_refusals": self.gate.refusals,
                "secured_cyclic_frames": self.secured}

