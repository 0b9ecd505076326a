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

from plant_emulator.hardware.dbc_senders import FeedbackSender, StatusSender
from plant_emulator.hardware.faults import BusFaultInjector, BusFaults
from uwarm_common.codec import Codec, Receiver, Status
from uwarm_common.frames import stream_sender
from uwarm_common.port import BusPort, InterleaveWatch, LinkCounts, OwnIdWatch, is_protocol_data
from uwarm_common.protocol import FaultReason, OpTarget, State
from uwarm_common.secoc import OperatorInbox
from uwarm_common.secured import cyclic_receiver
from uwarm_common.streams import (
    Challenge,
    ChallengeFrames,
    FeedbackFrames,
    OperatorEvent,
    OperatorFrames,
    TorqueCommand,
    TorqueFrames,
)
from uwarm_common.timing import now_ns

LOST_ON_BUS = -2  # read_one: a torque frame the injector dropped before the drive saw it
NOTHING = -1
REJECTED, DROPPED, OPERATOR, KNOWN = -1, -2, -3, -4  # _handle's codes (>= 0: torque)
EPOCH, CONFLICT = -5, -6  # ControllerFrames.judge: known, and it carries news


class PlantHardware(LinkCounts):
    def __init__(self, bus: can.BusABC, codec: Codec, counter_max_delta: int,
                 faults: BusFaults, lockstep: bool, clock: Callable[[], int] = now_ns,
                 key: bytes | None = None, frame_key: bytes | None = None) -> None:
        self.port = BusPort(bus, clock)
        self.clock = clock
        self.lockstep = lockstep
        self.torque_frames = TorqueFrames(codec)
        self.operator_frames = OperatorFrames(codec)
        self.feedback_frames = FeedbackFrames(codec, stream_sender(codec, "ENCODER_FEEDBACK", True,
                                                                   frame_key))
        # lockstep: frames come when the controller answers, not on a clock: no silence limit
        self.rx_torque = cyclic_receiver(codec, "TORQUE_COMMAND", counter_max_delta,
                                         frame_key, sync_gap_ns=0 if lockstep else None)
        if isinstance(self.rx_torque, Receiver):  # bound classic stream: the run's epoch
            self.rx_torque.latch_epoch_change = True
        self.epoch_changed = False  # latched with ``conflict`` until the operator's RESET
        self.secured = frame_key is not None
        self.gate = OperatorInbox(self.operator_frames.message, key, OpTarget.PLANT, clock())
        self.rx_operator = self.gate.rx
        self.controller = ControllerFrames(codec)
        self.torque_watch = InterleaveWatch()
        self.conflict = False  # a second talker was seen: the node latches zero torque
        self.count_frames()
        self.torque_id = self.torque_frames.message.frame_id
        self.operator_id = self.operator_frames.message.frame_id
        self.feedback_id = self.feedback_frames.message.frame_id
        self.fd_ids = frozenset(m.frame_id for m in (self.feedback_frames.message,
                                                      self.torque_frames.message) if m.is_fd)
        self.other_rx = (self.rx_operator, *self.controller.receivers)
        self.status = StatusSender(self.port, codec, self.gate, key, self.feedback_frames, clock)
        self.counts_per_rev = codec.encoder_counts_per_rev("ENCODER_FEEDBACK",
                                                           "Encoder_Joint1")
        self.injector = BusFaultInjector(faults)
        self.sender = FeedbackSender(self.port, codec, self.feedback_frames, self.injector,
                                     clock, lockstep)
        self.sent_ns = self.sender.sent_ns  # when each alive counter went out
        self.feedback_auth_id = self.sender.auth_id
        self.torque = TorqueCommand()
        self.torque_data: bytes | bytearray = b""  # the accepted torque frame's payload
        self.operator = OperatorEvent()
        # what ``handle`` acts on; our own feedback ID too, to see a second talker on it
        self.port.receive_only((self.torque_id, self.operator_id, self.controller.challenge_id,
                                self.controller.status_id, self.feedback_id)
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
            self.not_data_frame(msg)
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
        if fid in self.controller.ids:
            code = self.controller.judge(fid, msg.data)
            if code == EPOCH:
                self._sync_torque(self.controller.challenge.epoch, self.port.arrival_ns(msg))
            elif code == CONFLICT:
                self.conflict = True  # the controller saw a second talker: so do we
            return REJECTED if code == REJECTED else KNOWN
        if fid == self.feedback_id:
            return self._own_stream(self.sender.own_feedback, msg.data)
        if fid == self.feedback_auth_id:
            return self._own_stream(self.sender.own_auth, msg.data)
        if fid in self.status.own_ids:
            if self.status.own.seen(msg.data):
                self.not_ours += 1
                return REJECTED
            self.own_echo += 1
            return KNOWN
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
        verdict = self.status.link.judge(data, self.clock())
        if verdict is None:
            return REJECTED
        if not verdict.accepted:
            return KNOWN  # refused (published in PLANT_CHALLENGE), or for the controller
        self.operator.command, self.operator.law = int(verdict.command), verdict.law
        return OPERATOR

    # ------------------------------------------------------------------ write
    def release_delayed(self, now: int) -> None:
        self.sender.schedule.release(now)

    # ------------------------------------------------------------------ accounting
    def rejected_total(self) -> int:
        n = (sum(self.rx_torque.rejected) + self.unknown_id + self.not_data
             + self.port.receive_errors + self.gate.over_budget + self.foreign + self.not_ours)
        for rx in self.other_rx:  # no allocation: it goes out in every status frame
            n += sum(rx.rejected)
        return n

    def accepted_total(self) -> int:
        """Frames judged and not rejected: acted on, or counted as traffic (torque frames
        the fault injector dropped are counted there, ``drop_rx``)."""
        return self.rx_torque.accepted + sum(rx.accepted for rx in self.other_rx) \
            + self.own_echo


class ControllerFrames:
    """The controller's status, challenge and verdict frames as the plant sees them: checked
    (E2E) and counted as other-node traffic; its challenge carries the torque stream's epoch
    (EPOCH), its status a BUS_CONFLICT the plant then shares (CONFLICT)."""

    def __init__(self, codec: Codec) -> None:
        self.challenge_frames = ChallengeFrames(codec, "CONTROLLER_CHALLENGE")
        self.challenge = Challenge()
        self.rx_challenge = Receiver(self.challenge_frames.message, None)
        status = codec["CONTROLLER_STATUS"]
        self.rx_status = Receiver(status, None)
        self.challenge_id = self.challenge_frames.message.frame_id
        self.status_id = status.frame_id
        self.i_state, self.i_fault = status.indices("CtrlStatus_State", "CtrlStatus_FaultReason")
        # the controller's other status frames: checked and counted, not acted on
        self.rx_other = {codec[n].frame_id: Receiver(codec[n], None) for n in (
            "CONTROLLER_SURFACE", "CONTROLLER_TRACKING", "CONTROLLER_VERDICT")}
        self.receivers = (self.rx_challenge, self.rx_status, *self.rx_other.values())
        self.ids = frozenset((self.challenge_id, self.status_id, *self.rx_other))

    def judge(self, fid: int, data: bytes | bytearray) -> int:
        """KNOWN, REJECTED, EPOCH (in ``challenge``) or CONFLICT, for a frame on ``ids``."""
        if fid == self.challenge_id:
            rx = self.rx_challenge
            if rx.accept(data) != Status.OK:
                return REJECTED
            self.challenge_frames.unpack(rx.values, self.challenge)
            return EPOCH
        if fid == self.status_id:
            rx = self.rx_status
            if rx.accept(data) != Status.OK:
                return REJECTED
            v = rx.values
            if int(v[self.i_state]) == State.FAULT and \
                    int(v[self.i_fault]) == FaultReason.BUS_CONFLICT:
                return CONFLICT
            return KNOWN
        return KNOWN if self.rx_other[fid].accept(data) == Status.OK else REJECTED


def rejected_summary(hw: PlantHardware) -> dict[str, int]:
    """Every frame rejected, by reason (the torque stream's and the other streams')."""
    return hw.rejected_by_reason((hw.rx_torque.rejected, *(rx.rejected for rx in hw.other_rx)),
                                 hw.gate.over_budget)


def frames_summary(hw: PlantHardware) -> dict[str, Any]:
    """The summary's frame counts of the DBC profile's plant."""
    return {"torque_frames_accepted": hw.rx_torque.accepted,
            "torque_frames_lost": hw.rx_torque.lost,
            "other_node_traffic": sum(rx.accepted for rx in hw.controller.receivers),
            "operator_accepted": hw.rx_operator.accepted,
            "own_echo": hw.own_echo,
            "encoder_auth_sent": hw.sender.auth_sent,
            "handled": hw.handled,  # = accepted + rejected - RECEIVE_ERROR + drop_rx
            "accepted": hw.accepted_total(),
            "send_errors": hw.port.send_errors,
            "error_frames": hw.port.error_frames,
            "discarded_before_start": hw.port.discarded_before_start,
            "socket_drops": hw.port.socket_drops(),
            "kernel_filters": hw.port.kernel_filters,
            "last_bus_error": hw.port.last_error,
            "bus_conflict": hw.conflict,
            "bus_conflict_windows": hw.torque_watch.tripped,
            "operator_authenticated": hw.gate.authenticated,
            "operator_refusals": hw.gate.refusals,
            "secured_cyclic_frames": hw.secured}
