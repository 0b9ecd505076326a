"""Building a stream's frames: which sender it gets, and one-shot frames for tools and tests.

The frames' typed values and views are ``uwarm_common.streams``'s (each ``*Frames`` class
resolves its message's signal positions once; ``pack`` fills a frame from a typed value,
alive counter and CRC by its sender; ``unpack`` fills a typed value).  Here: the sender a
1 kHz stream gets by profile (``stream_sender``: plain E2E, freshness-bound, or secured),
the DBC's torque range against the actuator limits, and the ``make_*`` one-shot twins of the
views for tools and tests (moteus-style).  Nothing outside the views and the codec knows a
signal name or a bit position.
"""

from __future__ import annotations

from uwarm_common.codec import Codec, Transmitter
from uwarm_common.protocol import bound_transmitter
from uwarm_common.secured import (
    ClassicSecuredTransmitter,
    SecuredTransmitter,
    cyclic_transmitter,
)
from uwarm_common.streams import (
    Challenge,
    ChallengeFrames,
    FeedbackFrames,
    JointFeedback,
    OperatorEvent,
    OperatorFrames,
    Sender,
    TorqueCommand,
    TorqueFrames,
)


def stream_sender(codec: Codec, name: str, bound: bool, key: bytes | None
                        ) -> Transmitter | SecuredTransmitter | ClassicSecuredTransmitter:
    """A 1 kHz stream's sender: secured (``key`` and a MAC in the DBC: freshness + MAC, the
    secured CAN FD or classic profile), freshness-bound, or plain E2E."""
    if key is not None:
        return cyclic_transmitter(codec, name, key)
    return bound_transmitter(codec, name) if bound else Transmitter(codec[name])


def check_torque_limits(codec: Codec, tau_max: tuple[float, float]) -> None:
    """The DBC profile: +-tau_max must lie inside the torque signals' DBC range, or the
    DBC, not the configured actuator limit, would clamp the torque (DbcError naming both)."""
    m = codec["TORQUE_COMMAND"]
    for joint, limit in enumerate(tau_max, 1):
        m.require_inside(f"TorqueCmd_Joint{joint}", -limit, limit,
                         f"the actuator limit +-tau_max[{joint - 1}]")


def _at(tx: Sender, codec: Codec, counter: int, freshness: int | None) -> Sender:
    """A transmitter about to send ``counter`` (or the full ``freshness`` of a bound stream)."""
    if freshness is not None:
        return bound_transmitter(codec, tx.codec.name, freshness)
    tx.counter = counter
    return tx


def make_torque_frame(codec: Codec, counter: int, tau1: float, tau2: float, enable: bool,
                      echo_counter: int = 0, freshness: int | None = None) -> bytes:
    """One TORQUE_COMMAND; ``freshness``: as a bound sender at that freshness value."""
    frames = TorqueFrames(codec)
    frames.tx = _at(frames.tx, codec, counter, freshness)
    cmd = TorqueCommand()
    cmd.tau1, cmd.tau2, cmd.enable, cmd.echo_counter = tau1, tau2, enable, echo_counter
    return bytes(frames.pack(cmd))


def make_feedback_frame(codec: Codec, counter: int, counts1: int, counts2: int,
                        watchdog_tripped: bool = False, plant_fault: bool = False,
                        lockstep: bool = False, freshness: int | None = None) -> bytes:
    frames = FeedbackFrames(codec)
    frames.tx = _at(frames.tx, codec, counter, freshness)
    fb = JointFeedback()
    fb.counts1, fb.counts2 = counts1, counts2
    fb.watchdog_tripped, fb.plant_fault, fb.lockstep = watchdog_tripped, plant_fault, lockstep
    return bytes(frames.pack(fb))


def make_challenge_frame(codec: Codec, message: str, counter: int, epoch: int, nonce: int = 0,
                         refusal: int = 0) -> bytes:
    frames = ChallengeFrames(codec, message)
    frames.tx.counter = counter
    ch = Challenge()
    ch.nonce, ch.refusal, ch.epoch = nonce, refusal, epoch
    return bytes(frames.pack(ch))


def make_operator_frame(codec: Codec, counter: int, command: int, law: int = 0) -> bytes:
    frames = OperatorFrames(codec)
    frames.tx.counter = counter
    return bytes(frames.pack(OperatorEvent(command, law)))
