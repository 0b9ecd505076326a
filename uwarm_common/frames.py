"""Typed views of the DBC's frames and pure builders for them (no bus, no clock).

Each ``*Frames`` class resolves its message's signal positions once, at configure time;
``pack`` turns a typed value into the frame's bytes (alive counter and CRC filled by the
codec's ``Transmitter``), ``unpack`` fills a typed value from decoded signal values.  The
``make_*`` functions are one-shot twins for tools and tests (moteus-style).  Nothing outside
this module and the codec knows a signal name or a bit position.
"""

from __future__ import annotations

from uwarm_common.codec import Codec, Transmitter
from uwarm_common.protocol import bound_transmitter
from uwarm_common.secured import (
    ClassicSecuredTransmitter,
    SecuredTransmitter,
    cyclic_transmitter,
)


class JointFeedback:
    """ENCODER_FEEDBACK: the plant's joint angles in counts and its health bits."""

    __slots__ = ("counter", "counts1", "counts2", "watchdog_tripped", "plant_fault",
                 "lockstep", "lagging", "arrival_ns")

    def __init__(self) -> None:
        self.counter = -1  # -1: none received yet
        self.counts1 = self.counts2 = 0.0
        self.watchdog_tripped = self.plant_fault = self.lockstep = False
        self.lagging = False  # the emulator stalled before this frame: one period, not more
        self.arrival_ns = 0


class TorqueCommand:
    """TORQUE_COMMAND: both joints' torques, enable, and the feedback counter they answer."""

    __slots__ = ("counter", "tau1", "tau2", "enable", "echo_counter", "arrival_ns")

    def __init__(self) -> None:
        self.counter = -1
        self.tau1 = self.tau2 = 0.0
        self.enable = False
        self.echo_counter = 0
        self.arrival_ns = 0


class OperatorEvent:
    """OPERATOR_COMMAND: one command (protocol.OpCommand), its law argument and, when the
    receiving node refused it before acting (authentication), why (protocol.Refusal)."""

    __slots__ = ("command", "law", "refusal")

    def __init__(self, command: int = 0, law: int = 0, refusal: int = 0) -> None:
        self.command = command
        self.law = law
        self.refusal = refusal


class Challenge:
    """*_CHALLENGE: the node's current nonce, its last refusal, and the epoch of its bound
    cyclic stream (receivers synchronise on it)."""

    __slots__ = ("nonce", "refusal", "epoch")

    def __init__(self) -> None:
        self.nonce = self.refusal = self.epoch = 0


class ControllerStatus:
    """CONTROLLER_STATUS + CONTROLLER_SURFACE + CONTROLLER_TRACKING, sent together."""

    __slots__ = ("state", "law", "fault", "overruns", "rejected", "s1", "s2", "kfuzz1",
                 "kfuzz2", "e1", "e2", "ref_time", "trajectory_running")

    def __init__(self) -> None:
        self.state = self.law = self.fault = self.overruns = self.rejected = 0
        self.s1 = self.s2 = self.kfuzz1 = self.kfuzz2 = self.e1 = self.e2 = 0.0
        self.ref_time = 0.0
        self.trajectory_running = True


class PlantStatus:
    """PLANT_STATUS; ``estopped`` goes in PLANT_VERDICT only (sent with it)."""

    __slots__ = ("watchdog_tripped", "watchdog_latched", "lockstep", "lagging", "faults_active",
                 "sim_time", "rejected", "estopped")

    def __init__(self) -> None:
        self.watchdog_tripped = self.lockstep = self.lagging = False
        self.watchdog_latched = self.estopped = False
        self.faults_active = 0
        self.sim_time = 0.0
        self.rejected = 0


def _cyclic_transmitter(codec: Codec, name: str, bound: bool, key: bytes | None
                        ) -> Transmitter | SecuredTransmitter | ClassicSecuredTransmitter:
    """A 1 kHz stream's sender: secured (``key`` and a MAC in the DBC: freshness + MAC, the
    secured CAN FD or classic profile), freshness-bound, or plain E2E."""
    if key is not None:
        return cyclic_transmitter(codec, name, key)
    return bound_transmitter(codec, name) if bound else Transmitter(codec[name])


class FeedbackFrames:
    def __init__(self, codec: Codec, bound: bool = False, key: bytes | None = None) -> None:
        self.message = m = codec["ENCODER_FEEDBACK"]
        self.tx = _cyclic_transmitter(codec, m.name, bound, key)
        (self.i_counter, self.i_j1, self.i_j2, self.i_wd, self.i_fault,
         self.i_lockstep, self.i_lagging) = m.indices(
            "Encoder_Counter", "Encoder_Joint1", "Encoder_Joint2", "Encoder_WatchdogTripped",
            "Encoder_PlantFault", "Encoder_Lockstep", "Encoder_Lagging")

    def pack(self, fb: JointFeedback) -> bytearray:
        """Encode with the next alive counter (written back into ``fb.counter``)."""
        v = self.tx.values
        v[self.i_j1], v[self.i_j2] = fb.counts1, fb.counts2
        v[self.i_wd] = 1 if fb.watchdog_tripped else 0
        v[self.i_fault] = 1 if fb.plant_fault else 0
        v[self.i_lockstep] = 1 if fb.lockstep else 0
        v[self.i_lagging] = 1 if fb.lagging else 0
        fb.counter = self.tx.counter
        return self.tx.pack()

    def unpack(self, values: list[float], fb: JointFeedback) -> None:
        fb.counter = int(values[self.i_counter])
        fb.counts1, fb.counts2 = values[self.i_j1], values[self.i_j2]
        fb.watchdog_tripped = values[self.i_wd] != 0
        fb.plant_fault = values[self.i_fault] != 0
        fb.lockstep = values[self.i_lockstep] != 0
        fb.lagging = values[self.i_lagging] != 0


def check_torque_limits(codec: Codec, tau_max: tuple[float, float]) -> None:
    """The DBC profile: +-tau_max must lie inside the torque signals' DBC range, or the
    DBC, not the configured actuator limit, would clamp the torque (DbcError naming both)."""
    m = codec["TORQUE_COMMAND"]
    for joint, limit in enumerate(tau_max, 1):
        m.require_inside(f"TorqueCmd_Joint{joint}", -limit, limit,
                         f"the actuator limit +-tau_max[{joint - 1}]")


class TorqueFrames:
    def __init__(self, codec: Codec, bound: bool = False, key: bytes | None = None) -> None:
        self.message = m = codec["TORQUE_COMMAND"]
        self.tx = _cyclic_transmitter(codec, m.name, bound, key)
        self.i_counter, self.i_echo, self.i_j1, self.i_j2, self.i_en = m.indices(
            "TorqueCmd_Counter", "TorqueCmd_EchoCounter", "TorqueCmd_Joint1",
            "TorqueCmd_Joint2", "TorqueCmd_Enable")
        j1 = m.signal("TorqueCmd_Joint1")
        self.range = (j1.minimum, j1.maximum)

    def pack(self, cmd: TorqueCommand) -> bytearray:
        v = self.tx.values
        v[self.i_j1], v[self.i_j2] = cmd.tau1, cmd.tau2
        v[self.i_en] = 1 if cmd.enable else 0
        v[self.i_echo] = cmd.echo_counter
        cmd.counter = self.tx.counter
        return self.tx.pack()

    def unpack(self, values: list[float], cmd: TorqueCommand) -> None:
        cmd.counter = int(values[self.i_counter])
        cmd.tau1, cmd.tau2 = values[self.i_j1], values[self.i_j2]
        cmd.enable = values[self.i_en] >= 0.5
        cmd.echo_counter = int(values[self.i_echo])


class OperatorFrames:
    def __init__(self, codec: Codec) -> None:
        self.message = m = codec["OPERATOR_COMMAND"]
        self.tx = Transmitter(m)
        self.i_cmd, self.i_law = m.indices("OpCmd_Command", "OpCmd_Law")

    def pack(self, event: OperatorEvent) -> bytearray:
        self.tx.values[self.i_cmd] = event.command
        self.tx.values[self.i_law] = event.law
        return self.tx.pack()

    def unpack(self, values: list[float], event: OperatorEvent) -> None:
        event.command = int(values[self.i_cmd])
        event.law = int(values[self.i_law])


class ChallengeFrames:
    """CONTROLLER_CHALLENGE or PLANT_CHALLENGE (``prefix`` Ctrl / Plant)."""

    def __init__(self, codec: Codec, message: str) -> None:
        self.tx = Transmitter(codec[message])
        self.message = m = self.tx.codec
        prefix = {"CONTROLLER_CHALLENGE": "CtrlChallenge", "PLANT_CHALLENGE": "PlantChallenge"}[
            message]
        epoch = "TorqueEpoch" if message == "CONTROLLER_CHALLENGE" else "EncoderEpoch"
        self.i_nonce, self.i_refusal, self.i_epoch = m.indices(
            f"{prefix}_Nonce", f"{prefix}_LastRefusal", f"{prefix}_{epoch}")

    def pack(self, ch: Challenge) -> bytearray:
        v = self.tx.values
        v[self.i_nonce], v[self.i_refusal], v[self.i_epoch] = ch.nonce, ch.refusal, ch.epoch
        return self.tx.pack()

    def unpack(self, values: list[float], ch: Challenge) -> None:
        ch.nonce = int(values[self.i_nonce])
        ch.refusal = int(values[self.i_refusal])
        ch.epoch = int(values[self.i_epoch])


class ControllerStatusFrames:
    """The controller's three 100 Hz frames, packed from one ``ControllerStatus``."""

    def __init__(self, codec: Codec) -> None:
        self.status = Transmitter(codec["CONTROLLER_STATUS"])
        self.surface = Transmitter(codec["CONTROLLER_SURFACE"])
        self.tracking = Transmitter(codec["CONTROLLER_TRACKING"])
        self._i_status = self.status.codec.indices(
            "CtrlStatus_State", "CtrlStatus_Law", "CtrlStatus_FaultReason",
            "CtrlStatus_Overruns", "CtrlStatus_Rejected")
        self._i_surface = self.surface.codec.indices(
            "CtrlSurface_S1", "CtrlSurface_S2", "CtrlSurface_Kfuzz1", "CtrlSurface_Kfuzz2")
        self._i_tracking = self.tracking.codec.indices(
            "CtrlTracking_E1", "CtrlTracking_E2", "CtrlTracking_Time",
            "CtrlTracking_TrajectoryRunning")

    def pack_status(self, st: ControllerStatus) -> bytearray:
        v = self.status.values
        i_state, i_law, i_fault, i_over, i_rej = self._i_status
        v[i_state], v[i_law], v[i_fault] = st.state, st.law, st.fault
        v[i_over], v[i_rej] = st.overruns, st.rejected
        return self.status.pack()

    def pack_surface(self, st: ControllerStatus) -> bytearray:
        v = self.surface.values
        i_s1, i_s2, i_k1, i_k2 = self._i_surface
        v[i_s1], v[i_s2], v[i_k1], v[i_k2] = st.s1, st.s2, st.kfuzz1, st.kfuzz2
        return self.surface.pack()

    def pack_tracking(self, st: ControllerStatus) -> bytearray:
        v = self.tracking.values
        i_e1, i_e2, i_t, i_run = self._i_tracking
        v[i_e1], v[i_e2], v[i_t] = st.e1, st.e2, st.ref_time
        v[i_run] = 1 if st.trajectory_running else 0
        return self.tracking.pack()


class PlantStatusFrames:
    def __init__(self, codec: Codec) -> None:
        self.tx = Transmitter(codec["PLANT_STATUS"])
        self._i = self.tx.codec.indices(
            "PlantStatus_WatchdogTripped", "PlantStatus_Lockstep", "PlantStatus_FaultsActive",
            "PlantStatus_SimTime", "PlantStatus_Rejected", "PlantStatus_Lagging",
            "PlantStatus_WatchdogLatched")

    def pack(self, st: PlantStatus) -> bytearray:
        v = self.tx.values
        i_wd, i_ls, i_faults, i_time, i_rej, i_lag, i_latched = self._i
        v[i_wd] = 1 if st.watchdog_tripped else 0
        v[i_latched] = 1 if st.watchdog_latched else 0
        v[i_ls] = 1 if st.lockstep else 0
        v[i_lag] = 1 if st.lagging else 0
        v[i_faults], v[i_time], v[i_rej] = st.faults_active, st.sim_time, st.rejected
        return self.tx.pack()


def _at(tx: Transmitter | SecuredTransmitter | ClassicSecuredTransmitter, codec: Codec,
        counter: int, freshness: int | None
        ) -> Transmitter | SecuredTransmitter | ClassicSecuredTransmitter:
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
