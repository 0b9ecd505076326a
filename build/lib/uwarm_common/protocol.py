"""The meanings of the DBC's enumerated signals, checked against the DBC at start-up.

Python needs names for these values; the DBC's VAL_ tables are the contract, so
``check_protocol`` refuses to run when the two disagree instead of trusting a copy.
"""

from __future__ import annotations

from enum import IntEnum
from typing import Literal

from uwarm_common.codec import Codec, DbcError


class State(IntEnum):
    INIT = 0
    READY = 1
    ACTIVE = 2
    FAULT = 3
    ESTOP = 4


class LawId(IntEnum):
    SMC = 0
    SM_PIDFC_SIGN = 1
    SM_PIDFC_EXP = 2


class FaultReason(IntEnum):
    NONE = 0
    FEEDBACK_STALE = 1
    CRC_ERRORS = 2
    COUNTER_JUMP = 3
    NON_FINITE = 4
    PLANT_FAULT = 5
    INTERNAL = 6


class OpCommand(IntEnum):
    NONE = 0
    ENABLE = 1
    DISABLE = 2
    ESTOP = 3
    SELECT_LAW = 4
    START_TRAJECTORY = 5
    STOP_TRAJECTORY = 6
    RESET = 7


# Operator commands are events, possibly from several tools with their own alive counters:
# only a repeated counter within this window is STALE (see codec.Receiver.resync_after_ns).
OPERATOR_RESYNC_NS = 100_000_000

LAW_NAMES: dict[LawId, Literal["smc", "sm_pidfc_sign", "sm_pidfc_exp"]] = {
    LawId.SMC: "smc", LawId.SM_PIDFC_SIGN: "sm_pidfc_sign", LawId.SM_PIDFC_EXP: "sm_pidfc_exp"}
LAW_IDS = {name: law for law, name in LAW_NAMES.items()}

_CHECKS: tuple[tuple[str, str, type[IntEnum]], ...] = (
    ("CONTROLLER_STATUS", "CtrlStatus_State", State),
    ("CONTROLLER_STATUS", "CtrlStatus_Law", LawId),
    ("CONTROLLER_STATUS", "CtrlStatus_FaultReason", FaultReason),
    ("OPERATOR_COMMAND", "OpCmd_Command", OpCommand),
    ("OPERATOR_COMMAND", "OpCmd_Law", LawId),
)

REQUIRED = {
    "ENCODER_FEEDBACK": ("Encoder_Counter", "Encoder_WatchdogTripped", "Encoder_PlantFault",
                         "Encoder_Lockstep", "Encoder_Joint1", "Encoder_Joint2"),
    "TORQUE_COMMAND": ("TorqueCmd_Counter", "TorqueCmd_EchoCounter", "TorqueCmd_Joint1",
                       "TorqueCmd_Joint2", "TorqueCmd_Enable"),
    "OPERATOR_COMMAND": ("OpCmd_Counter", "OpCmd_Command", "OpCmd_Law"),
    "CONTROLLER_STATUS": ("CtrlStatus_State", "CtrlStatus_Law", "CtrlStatus_FaultReason",
                          "CtrlStatus_Overruns", "CtrlStatus_Rejected"),
    "CONTROLLER_SURFACE": ("CtrlSurface_S1", "CtrlSurface_S2", "CtrlSurface_Kfuzz1",
                           "CtrlSurface_Kfuzz2"),
    "CONTROLLER_TRACKING": ("CtrlTracking_E1", "CtrlTracking_E2", "CtrlTracking_Time",
                            "CtrlTracking_TrajectoryRunning"),
    "PLANT_STATUS": ("PlantStatus_WatchdogTripped", "PlantStatus_Lockstep",
                     "PlantStatus_FaultsActive", "PlantStatus_SimTime", "PlantStatus_Rejected"),
}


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
