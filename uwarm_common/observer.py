"""A passive node's view of the two bound cyclic streams (tools, tests, the replay).

TORQUE_COMMAND and ENCODER_FEEDBACK are freshness-bound: their CRC covers the sender's epoch,
which is published in the sender's *_CHALLENGE frame.  An observer joining mid-run (or
reading a log) synchronises on those frames, then decodes the streams as the nodes do.

The secured CAN FD profile's streams carry their freshness: an observer with the key verifies
them as the nodes do (live, on this host's clock; in a log, on the frames' recorded times); one
without it checks only the E2E CRC and cannot tell a forged frame from an authentic one.
"""

from __future__ import annotations

from collections.abc import Callable

import can

from uwarm_common.codec import Codec, MessageCodec, Receiver, Status
from uwarm_common.protocol import bound_receiver
from uwarm_common.secured import SecuredReceiver, is_secured, node_clock_us
from uwarm_common.streams import (
    Challenge,
    ChallengeFrames,
    FeedbackFrames,
    JointFeedback,
    TorqueCommand,
    TorqueFrames,
)


class CrcOnlyReceiver:
    """A secured stream seen without the key: E2E CRC and range only (no freshness, no MAC)."""

    def __init__(self, codec: MessageCodec) -> None:
        self.codec = codec
        self.values: list[float] = [0.0] * len(codec.signals)
        self.rejected = [0] * len(Status)

    def accept(self, data: bytes | bytearray, now_ns: int = 0) -> Status:
        status = Status(self.codec.decode(data, self.values))
        self.rejected[status] += status != Status.OK
        return status

    def synchronise(self, epoch: int) -> None:
        """Nothing to synchronise on."""


def _stream_receiver(codec: Codec, name: str, key: bytes | None,
                     clock_us: Callable[[], int]
                     ) -> Receiver | SecuredReceiver | CrcOnlyReceiver:
    if not is_secured(codec):
        return bound_receiver(codec, name, None, sync_gap_ns=0)
    if key is None:
        return CrcOnlyReceiver(codec[name])
    return SecuredReceiver(codec[name], key, codec[name].counter_modulus - 2,
                           clock_us=clock_us)


class StreamObserver:
    def __init__(self, codec: Codec, key: bytes | None = None,
                 clock_us: Callable[[], int] = node_clock_us) -> None:
        """``key``: the secured profile's, to verify its frames (see the module's text);
        ``clock_us``: the time their freshness is judged against -- this host's clock live,
        the frame's recorded time when reading a log."""
        self.feedback_frames, self.torque_frames = FeedbackFrames(codec), TorqueFrames(codec)
        self.rx_feedback = _stream_receiver(codec, "ENCODER_FEEDBACK", key, clock_us)
        self.rx_torque = _stream_receiver(codec, "TORQUE_COMMAND", key, clock_us)
        self.challenges = {
            codec["PLANT_CHALLENGE"].frame_id: (ChallengeFrames(codec, "PLANT_CHALLENGE"),
                                                Receiver(codec["PLANT_CHALLENGE"], None),
                                                self.rx_feedback),
            codec["CONTROLLER_CHALLENGE"].frame_id: (
                ChallengeFrames(codec, "CONTROLLER_CHALLENGE"),
                Receiver(codec["CONTROLLER_CHALLENGE"], None), self.rx_torque)}
        self.feedback_id = self.feedback_frames.message.frame_id
        self.torque_id = self.torque_frames.message.frame_id
        self.feedback, self.torque, self.challenge = JointFeedback(), TorqueCommand(), Challenge()

    def accept(self, msg: can.Message) -> str | None:
        """"feedback" / "torque" when ``msg`` was an accepted frame of that stream (decoded
        into ``self.feedback`` / ``self.torque``); None otherwise."""
        fid = msg.arbitration_id
        if fid == self.feedback_id:
            if self.rx_feedback.accept(msg.data) == Status.OK:
                self.feedback_frames.unpack(self.rx_feedback.values, self.feedback)
                return "feedback"
        elif fid == self.torque_id:
            if self.rx_torque.accept(msg.data) == Status.OK:
                self.torque_frames.unpack(self.rx_torque.values, self.torque)
                return "torque"
        elif fid in self.challenges:
            frames, rx, stream = self.challenges[fid]
            rx.reset()  # event-like for an observer: no counter history needed
            if rx.accept(msg.data) == Status.OK:
                frames.unpack(rx.values, self.challenge)
                stream.synchronise(self.challenge.epoch)
        return None
