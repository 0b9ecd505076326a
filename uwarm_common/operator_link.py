"""A plant node's operator side of the bus, the same for both plant profiles' I/O: the gate an
OPERATOR_COMMAND passes (E2E, MAC against the node's nonce: ``secoc``), the node's
*_CHALLENGE frame (the nonce, the last refusal, the node's bound stream's epoch) and its
*_VERDICT frame, MAC'd to the nonce the last judged command answered (``verdict``)."""

from __future__ import annotations

import can

from uwarm_common.codec import Codec
from uwarm_common.port import message_for
from uwarm_common.secoc import OperatorGate, Verdict
from uwarm_common.streams import Challenge, ChallengeFrames
from uwarm_common.verdict import VerdictFrames


class OperatorLink:
    def __init__(self, codec: Codec, role: str, key: bytes | None, gate: OperatorGate) -> None:
        """``role``: the frames' prefix (PLANT, CONTROLLER); ``gate``: the node's door."""
        self.gate = gate
        self.challenge_frames = ChallengeFrames(codec, f"{role}_CHALLENGE")
        self.challenge = Challenge()
        self.verdict_frames = VerdictFrames(codec, f"{role}_VERDICT", key)
        self.challenge_msg = message_for(self.challenge_frames.message.frame_id, 8)
        self.verdict_msg = message_for(self.verdict_frames.codec.frame_id, 8)

    def judge(self, data: bytes | bytearray, now: int) -> Verdict | None:
        """The gate's verdict (None: failed E2E or over the MAC budget); the verdict frames
        then answer the nonce the command was judged under."""
        gate = self.gate
        nonce = gate.nonces.current
        verdict = gate.judge(data, now)
        if gate.nonces.current != nonce:
            self.verdict_frames.answered = gate.answered  # the nonce it answered
        return verdict

    def challenge_frame(self, now: int, refusal: int, epoch: int) -> can.Message:
        """The next challenge: a fresh nonce when the last one expired."""
        ch = self.challenge
        ch.nonce = self.gate.nonces.tick(now)
        ch.refusal = refusal
        ch.epoch = epoch
        self.challenge_msg.data[:] = self.challenge_frames.pack(ch)
        return self.challenge_msg

    def verdict_frame(self) -> can.Message:
        """The verdict frame of ``verdict_frames.values`` as the caller set them."""
        self.verdict_msg.data[:] = self.verdict_frames.pack()
        return self.verdict_msg
