"""The meanings of the DBC's enumerated signals, checked against the DBC at start-up.

Python needs names for these values; the DBC's VAL_ tables are the contract, so
``check_protocol`` refuses to run when the two disagree instead of trusting a copy.
"""

from __future__ import annotations

from enum import IntEnum

from uwarm_common.codec import Codec, DbcError, Receiver, Transmitter, new_freshness
from uwarm_common.law_ids import LAW_DBC_LABELS, LAW_WIRE_IDS


class State(IntEnum):
    INIT = 0
    READY = 1
    ACTIVE = 2
    FAULT = 3
    ESTOP = 4


class FaultReason(IntEnum):
    NONE = 0
    FEEDBACK_STALE = 1
    CRC_ERRORS = 2
    COUNTER_JUMP = 3
    NON_FINITE = 4
    PLANT_FAULT = 5
    INTERNAL = 6
    BUS_CONFLICT = 7  # a second talker on one of our IDs (frames we did not send, interleaving)
    OVERRUN = 8  # the controller itself did not run for longer than its stall limit
    TRACKING_LIMIT = 9  # the tracking error exceeded its limit while ACTIVE (never diverge)
    SATURATION_LIMIT = 10  # a torque sat at its limit for longer than allowed
    PLANT_WATCHDOG = 11  # the plant's watchdog tripped while we were ACTIVE
    PLANT_LAGGING = 12  # the plant emulator could not keep real time for too long
    EPOCH_CHANGED = 13  # the feedback sender's freshness epoch changed within the run


class Refusal(IntEnum):
    """Why an operator command was not carried out (*Challenge_LastRefusal); the law value
    tables are the laws' (law_ids, ``check_law_tables``)."""

    NONE = 0
    NOT_AUTHENTICATED = 1  # a key is configured and the frame carries no MAC
    BAD_MAC = 2
    STALE_NONCE = 3  # the MAC answers a nonce that is no longer current (a replay, or too slow)
    FEEDBACK_NOT_FRESH = 4
    STATE_FORBIDS = 5  # e.g. ENABLE in ESTOP (RESET first), RESET with nothing latched
    INTERNAL = 6
    LAW_WHILE_ACTIVE = 7  # SELECT_LAW during motion
    UNKNOWN_LAW = 8
    UNKNOWN_COMMAND = 9


class OpTarget(IntEnum):
    """Whose challenge an authenticated command answers (OpCmd_Target)."""

    CONTROLLER = 0
    PLANT = 1


class OpCommand(IntEnum):
    NONE = 0
    ENABLE = 1
    DISABLE = 2
    ESTOP = 3
    SELECT_LAW = 4
    START_TRAJECTORY = 5
    STOP_TRAJECTORY = 6
    RESET = 7


# Commands that can move the arm or clear a latch need a MAC; stopping never needs a key.
AUTHENTICATED_COMMANDS = frozenset((OpCommand.ENABLE, OpCommand.RESET, OpCommand.SELECT_LAW,
                                    OpCommand.START_TRAJECTORY))

# Bound (freshness) streams: message -> (sync message, sync signal carrying its epoch)
FRESHNESS_SYNC = {
    "TORQUE_COMMAND": ("CONTROLLER_CHALLENGE", "CtrlChallenge_TorqueEpoch"),
    "ENCODER_FEEDBACK": ("PLANT_CHALLENGE", "PlantChallenge_EncoderEpoch"),
}

# Operator commands are events, possibly from several tools with their own alive counters:
# only a repeated counter within this window is STALE (see codec.Receiver.resync_after_ns).
OPERATOR_RESYNC_NS = 100_000_000

_CHECKS: tuple[tuple[str, str, type[IntEnum]], ...] = (
    ("CONTROLLER_STATUS", "CtrlStatus_State", State),
    ("CONTROLLER_STATUS", "CtrlStatus_FaultReason", FaultReason),
    ("OPERATOR_COMMAND", "OpCmd_Command", OpCommand),
    ("OPERATOR_COMMAND", "OpCmd_Target", OpTarget),
    ("CONTROLLER_CHALLENGE", "CtrlChallenge_LastRefusal", Refusal),
    ("PLANT_CHALLENGE", "PlantChallenge_LastRefusal", Refusal),
    ("CONTROLLER_VERDICT", "CtrlVerdict_State", State),
    ("CONTROLLER_VERDICT", "CtrlVerdict_FaultReason", FaultReason),
    ("CONTROLLER_VERDICT", "CtrlVerdict_LastRefusal", Refusal),
    ("PLANT_VERDICT", "PlantVerdict_LastRefusal", Refusal),
)

REQUIRED = {
    "ENCODER_FEEDBACK": ("Encoder_Counter", "Encoder_WatchdogTripped", "Encoder_PlantFault",
                         "Encoder_Lockstep", "Encoder_Lagging", "Encoder_Joint1",
                         "Encoder_Joint2"),
    "TORQUE_COMMAND": ("TorqueCmd_Counter", "TorqueCmd_EchoCounter", "TorqueCmd_Joint1",
                       "TorqueCmd_Joint2", "TorqueCmd_Enable"),
    "OPERATOR_COMMAND": ("OpCmd_Counter", "OpCmd_Command", "OpCmd_Law", "OpCmd_Target",
                         "OpCmd_MAC"),
    "CONTROLLER_CHALLENGE": ("CtrlChallenge_LastRefusal", "CtrlChallenge_Nonce",
                             "CtrlChallenge_TorqueEpoch"),
    "PLANT_CHALLENGE": ("PlantChallenge_LastRefusal", "PlantChallenge_Nonce",
                        "PlantChallenge_EncoderEpoch"),
    "CONTROLLER_STATUS": ("CtrlStatus_State", "CtrlStatus_Law", "CtrlStatus_FaultReason",
                          "CtrlStatus_Overruns", "CtrlStatus_Rejected"),
    "CONTROLLER_SURFACE": ("CtrlSurface_S1", "CtrlSurface_S2", "CtrlSurface_Kfuzz1",
                           "CtrlSurface_Kfuzz2"),
    "CONTROLLER_TRACKING": ("CtrlTracking_E1", "CtrlTracking_E2", "CtrlTracking_Time",
                            "CtrlTracking_TrajectoryRunning"),
    "PLANT_STATUS": ("PlantStatus_WatchdogTripped", "PlantStatus_Lockstep",
                     "PlantStatus_FaultsActive", "PlantStatus_SimTime", "PlantStatus_Rejected",
                     "PlantStatus_Lagging", "PlantStatus_WatchdogLatched"),
    # the nodes' MAC'd answers to the operator's tool (secoc.verdict_mac)
    "CONTROLLER_VERDICT": ("CtrlVerdict_State", "CtrlVerdict_LastRefusal",
                           "CtrlVerdict_FaultReason", "CtrlVerdict_NonceHint", "CtrlVerdict_MAC"),
    "PLANT_VERDICT": ("PlantVerdict_Estopped", "PlantVerdict_WatchdogLatched",
                      "PlantVerdict_Conflict", "PlantVerdict_EpochChanged",
                      "PlantVerdict_LastRefusal", "PlantVerdict_NonceHint", "PlantVerdict_MAC"),
}


LAW_TABLES = (("CONTROLLER_STATUS", "CtrlStatus_Law"), ("OPERATOR_COMMAND", "OpCmd_Law"))


def check_law_tables(codec: Codec) -> None:
    """The DBC's law value tables name exactly the laws of ``law_ids``, with their IDs."""
    expected = {LAW_WIRE_IDS[name]: label for name, label in LAW_DBC_LABELS.items()}
    for message, signal in LAW_TABLES:
        sig = codec.database.get_message_by_name(message).get_signal_by_name(signal)
        choices = {int(k): str(v) for k, v in (sig.choices or {}).items()}
        if choices != expected:
            raise DbcError(f"{codec.path}: {message}.{signal} value table {choices} does not "
                           f"match the registered laws {expected}")


def check_protocol(codec: Codec) -> None:
    """Every message and signal the nodes use exists, and the value tables match."""
    for message, signals in REQUIRED.items():
        mc = codec[message]
        for sig in signals:
            mc.index(sig)
    for message, signal, enum in _CHECKS:
        dbc_signal = codec.database.get_message_by_name(message).get_signal_by_name(signal)
        choices = {int(k): str(v) for k, v in (dbc_signal.choices or {}).items()}
        expected = {int(m): m.name for m in enum}
        if choices != expected:
            raise DbcError(f"{codec.path}: {message}.{signal} value table {choices} does not "
                           f"match the protocol {expected}")
    enc, tq = codec["ENCODER_FEEDBACK"], codec["TORQUE_COMMAND"]
    echo = tq.signal("TorqueCmd_EchoCounter")
    if (echo.length, echo.signed, echo.maximum) != (enc.counter_width, False,
                                                    enc.counter_modulus - 1):
        raise DbcError(f"{codec.path}: TORQUE_COMMAND.TorqueCmd_EchoCounter must be as wide "
                       f"as ENCODER_FEEDBACK.Encoder_Counter ({enc.counter_width} bits, "
                       f"[0|{enc.counter_modulus - 1}])")
    for message, (sync_message, sync_signal) in FRESHNESS_SYNC.items():
        layout = codec[sync_message].signal(sync_signal)
        if layout.signed or layout.scale != 1 or layout.offset != 0 or layout.length > 32 \
                or layout.maximum != layout.mask:
            raise DbcError(f"{codec.path}: {sync_message}.{sync_signal}: the epoch of "
                           f"{message} must be an unsigned raw field of at most 32 bits "
                           f"with range [0|{layout.mask}]")
    for message, signal in (("OPERATOR_COMMAND", "OpCmd_MAC"),
                            ("CONTROLLER_VERDICT", "CtrlVerdict_MAC"),
                            ("PLANT_VERDICT", "PlantVerdict_MAC"),
                            ("CONTROLLER_CHALLENGE", "CtrlChallenge_Nonce"),
                            ("PLANT_CHALLENGE", "PlantChallenge_Nonce")):
        field = codec[message].signal(signal)
        if (field.length, field.signed, field.start % 8) != (32, False, 0):
            raise DbcError(f"{codec.path}: {message}.{signal} must be an unsigned, "
                           "byte-aligned 32-bit field")


def epoch_bits(codec: Codec, message: str) -> int:
    """Width of a bound stream's epoch, from its sync signal in the DBC."""
    sync_message, sync_signal = FRESHNESS_SYNC[message]
    return codec[sync_message].signal(sync_signal).length


def bound_transmitter(codec: Codec, message: str, freshness: int | None = None) -> Transmitter:
    """A freshness-bound sender for one of FRESHNESS_SYNC's streams (random start)."""
    start = new_freshness() if freshness is None else freshness
    return Transmitter(codec[message], freshness=start, epoch_bits=epoch_bits(codec, message))


def bound_receiver(codec: Codec, message: str, max_delta: int | None = 3,
                   sync_gap_ns: int | None = None, latch_epoch_change: bool = False
                   ) -> Receiver:
    """The matching receiver: feed it the sync signal's value while ``needs_sync``.
    ``sync_gap_ns=0``: never drop the sync on silence (lockstep, observers of a log);
    ``latch_epoch_change``: a node's receiver (codec.Receiver)."""
    return Receiver(codec[message], max_delta, bound=True,
                    epoch_bits=epoch_bits(codec, message), sync_gap_ns=sync_gap_ns,
                    latch_epoch_change=latch_epoch_change)
