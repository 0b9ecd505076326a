"""The DBC profile's plant frames out: ENCODER_FEEDBACK through the fault injector (with the
secured classic profile's ENCODER_AUTH after each), and the status, challenge and verdict
frames, with what it takes to tell their echo from a second talker's frames."""

from __future__ import annotations

from collections.abc import Callable

import can

from plant_emulator.hardware.faults import BusFaultInjector, SendSchedule
from uwarm_common.codec import Codec
from uwarm_common.operator_link import OperatorLink
from uwarm_common.port import BusPort, OwnIdWatch, message_for
from uwarm_common.secoc import OperatorInbox
from uwarm_common.secured import ClassicSecuredTransmitter, authenticator_of
from uwarm_common.streams import FeedbackFrames, JointFeedback, PlantStatus, PlantStatusFrames


class FeedbackSender:
    """ENCODER_FEEDBACK out through the fault injector (and, secured classic, each frame's
    ENCODER_AUTH right after it), with the time each alive counter went out."""

    def __init__(self, port: BusPort, codec: Codec, frames: FeedbackFrames,
                 injector: BusFaultInjector, clock: Callable[[], int], lockstep: bool) -> None:
        self.port, self.frames, self.injector, self.clock = port, frames, injector, clock
        fb = frames.message
        self.sent_ns = [0] * (1 << fb.signals[fb.counter_index].length)  # per alive counter
        # secured classic: each feedback frame is followed by its ENCODER_AUTH frame
        tx = frames.tx
        auth = authenticator_of(codec, "ENCODER_FEEDBACK")
        self.tx_auth = tx if isinstance(tx, ClassicSecuredTransmitter) \
            and tx.authenticator is not None else None
        self.auth_id = auth.frame_id if self.tx_auth is not None and auth is not None else -1
        self._msg_auth = message_for(auth.frame_id, auth.length) \
            if self.tx_auth is not None and auth is not None else None
        self.own_feedback = OwnIdWatch(64)  # delayed/reordered injections go out late
        self.own_auth = OwnIdWatch(64)
        self.auth_sent = 0
        # what the injector plans for is the pair: the authenticator goes (or is lost,
        # delayed, repeated, held back) with its frame, so it always follows it
        self.schedule = SendSchedule[tuple[can.Message, can.Message | None]](
            self._send_own, clock, lockstep)
        self._msg_feedback = message_for(fb.frame_id, fb.length, fb.is_fd)
        self._own_pair = (self._msg_feedback, self._msg_auth)  # no tuple per period

    def write(self, fb: JointFeedback) -> bool:
        """Send through the injector.  False: the frame will not arrive intact (in lockstep
        that skips the exchange instead of waiting for a reply that cannot come)."""
        msg = self._msg_feedback
        msg.data[:] = self.frames.pack(fb)
        self.sent_ns[fb.counter] = self.clock()
        return self._emit(msg)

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
        if auth is not None and self.tx_auth is not None:
            auth.data[:] = self.tx_auth.auth_buffer  # made by the feedback's pack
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


class StatusSender:
    """PLANT_STATUS, PLANT_CHALLENGE and PLANT_VERDICT out (``OperatorLink``); what comes
    back on those IDs is our echo, or someone else's (``own``)."""

    def __init__(self, port: BusPort, codec: Codec, gate: OperatorInbox, key: bytes | None,
                 feedback_frames: FeedbackFrames, clock: Callable[[], int]) -> None:
        self.port, self.gate, self.clock = port, gate, clock
        self.frames = PlantStatusFrames(codec)
        self.feedback_frames = feedback_frames  # its epoch goes out in the challenge
        self.link = OperatorLink(codec, "PLANT", key, gate)
        self.own_ids = frozenset(codec[n].frame_id for n in (
            "PLANT_STATUS", "PLANT_CHALLENGE", "PLANT_VERDICT"))
        self.own = OwnIdWatch(32)
        self._msg_status = message_for(self.frames.tx.codec.frame_id, 8)
        self.iv = tuple(self.link.verdict_frames.index(f) for f in (
            "Estopped", "WatchdogLatched", "Conflict", "EpochChanged", "LastRefusal"))

    def write_status(self, st: PlantStatus, conflict: bool, epoch_changed: bool) -> None:
        self.write_challenge()
        self._msg_status.data[:] = self.frames.pack(st)
        self._send(self._msg_status)
        self.write_verdict(st.estopped, st.watchdog_latched, conflict, epoch_changed)

    def write_verdict(self, estopped: bool, watchdog_latched: bool, conflict: bool,
                      epoch_changed: bool) -> None:
        """PLANT_VERDICT: the latches and the last refusal, MAC'd to the last judged nonce."""
        v, (i_stop, i_wd, i_conflict, i_epoch, i_refusal) = self.link.verdict_frames.values, \
            self.iv
        v[i_stop], v[i_wd] = estopped, watchdog_latched
        v[i_conflict], v[i_epoch] = conflict, epoch_changed
        v[i_refusal] = int(self.gate.last_refusal)
        self._send(self.link.verdict_frame())

    def write_challenge(self) -> None:
        """Nonce, last refusal and the feedback stream's epoch (receivers sync on it)."""
        self._send(self.link.challenge_frame(self.clock(), int(self.gate.last_refusal),
                                             self.feedback_frames.tx.epoch))

    def _send(self, msg: can.Message) -> None:
        self.own.sent(msg.data)
        self.port.send(msg)
