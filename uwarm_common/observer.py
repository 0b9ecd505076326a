"""A passive node's view of the two bound cyclic streams (tools, tests, the replay).

TORQUE_COMMAND and ENCODER_FEEDBACK are freshness-bound: their CRC covers the sender's epoch,
which is published in the sender's *_CHALLENGE frame.  An observer joining mid-run (or
reading a log) synchronises on those frames, then decodes the streams as the nodes do.
"""

from __future__ import annotations

import can

from uwarm_common.codec import Codec, Receiver, Status
from uwarm_common.frames import (
    Challenge,
    ChallengeFrames,
    FeedbackFrames,
    JointFeedback,
    TorqueCommand,
    TorqueFrames,
)
from uwarm_common.protocol import bound_receiver


class StreamObserver:
    def __init__(self, codec: Codec) -> None:
        self.feedback_frames, self.torque_frames = FeedbackFrames(codec), TorqueFrames(codec)
        self.rx_feedback = bound_receiver(codec, "ENCODER_FEEDBACK", None, sync_gap_ns=0)
        self.rx_torque = bound_receiver(codec, "TORQUE_COMMAND", None, sync_gap_ns=0)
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
