"""The CiA 402 drive profile's device control, as pure functions (no bus, no clock).

Both ends use it: the emulated drive steps its state with ``next_state`` on each controlword,
the master picks the controlword that moves a drive one transition towards where it wants it
with ``controlword_towards``, and both read the state out of the statusword with
``state_of``.  Transition numbers are those of CiA 402 part 2 (IEC 61800-7-201), figure
"State machine of the PDS".  The quick-stop option code (0x605A) decides whether a finished
quick stop drops to SWITCH_ON_DISABLED (1..4) or stays in QUICK_STOP_ACTIVE (5..8).
"""

from __future__ import annotations

from enum import IntEnum

# Object dictionary indices of the profile's objects this project uses
CONTROLWORD = 0x6040
STATUSWORD = 0x6041
QUICK_STOP_OPTION = 0x605A
MODES_OF_OPERATION = 0x6060
MODES_OF_OPERATION_DISPLAY = 0x6061
POSITION_ACTUAL = 0x6064
VELOCITY_ACTUAL = 0x606C
TARGET_TORQUE = 0x6071
MAX_TORQUE = 0x6072
RATED_TORQUE = 0x6076
TORQUE_ACTUAL = 0x6077
ENCODER_RESOLUTION = 0x608F  # :1 encoder increments, :2 motor revolutions
DEVICE_TYPE_SERVO = 0x00020192  # 0x1000: profile 402, servo drive

MODE_CST = 10  # cyclic synchronous torque

# EMCY error codes (CiA 301 / 402) the emulated drives send
EMCY_HEARTBEAT = 0x8130  # life guard / heartbeat error: the master went silent
EMCY_GENERIC = 0x1000
EMCY_DRIVE_FAULT = 0x5000  # device hardware (injected fault)
# what an EMCY code says, for the run's cause line (CiA 301's table, the codes met here)
EMCY_MEANING = {
    0x1000: "generic error",
    0x5000: "device hardware",
    0x8130: "life guard or heartbeat error: the master went silent",
    0x8250: "RPDO timeout: no command within the drive's watchdog time",
}


class DriveState(IntEnum):
    NOT_READY_TO_SWITCH_ON = 0
    SWITCH_ON_DISABLED = 1
    READY_TO_SWITCH_ON = 2
    SWITCHED_ON = 3
    OPERATION_ENABLED = 4
    QUICK_STOP_ACTIVE = 5
    FAULT_REACTION_ACTIVE = 6
    FAULT = 7


# statusword bits 0..3, 5, 6 (mask, value) per state
_STATUS_PATTERN: dict[DriveState, tuple[int, int]] = {
    DriveState.NOT_READY_TO_SWITCH_ON: (0x4F, 0x00),
    DriveState.SWITCH_ON_DISABLED: (0x4F, 0x40),
    DriveState.READY_TO_SWITCH_ON: (0x6F, 0x21),
    DriveState.SWITCHED_ON: (0x6F, 0x23),
    DriveState.OPERATION_ENABLED: (0x6F, 0x27),
    DriveState.QUICK_STOP_ACTIVE: (0x6F, 0x07),
    DriveState.FAULT_REACTION_ACTIVE: (0x4F, 0x0F),
    DriveState.FAULT: (0x4F, 0x08),
}
SW_VOLTAGE_ENABLED = 0x0010
SW_REMOTE = 0x0200
SW_TARGET_REACHED = 0x0400
# bit 14, manufacturer-specific: uwarm-hil's emulated drive stalled (lag_freeze_ms or more)
# before this TPDO and did not simulate that time; honoured only from drives whose EDS names
# the emulator's vendor (a real drive may use the bit for something else)
SW_EMULATOR_LAGGING = 0x4000
EMULATOR_VENDOR = "uwarm-hil"


class Command(IntEnum):
    """The device-control commands a controlword encodes (bits 0-3 and 7)."""

    SHUTDOWN = 0
    SWITCH_ON = 1  # also "disable operation"
    ENABLE_OPERATION = 2  # also "switch on + enable operation" from READY_TO_SWITCH_ON
    DISABLE_VOLTAGE = 3
    QUICK_STOP = 4
    FAULT_RESET = 5  # the 0 -> 1 edge of bit 7


CW_SHUTDOWN = 0x0006
CW_SWITCH_ON = 0x0007
CW_ENABLE_OPERATION = 0x000F
CW_DISABLE_VOLTAGE = 0x0000
CW_QUICK_STOP = 0x0002
CW_FAULT_RESET = 0x0080


def statusword(state: DriveState, voltage: bool = True) -> int:
    """The statusword a drive in ``state`` reports (remote bit set: it obeys the bus)."""
    word = _STATUS_PATTERN[state][1] | SW_REMOTE
    if voltage and state not in (DriveState.NOT_READY_TO_SWITCH_ON,
                                 DriveState.SWITCH_ON_DISABLED):
        word |= SW_VOLTAGE_ENABLED
    return word


def state_of(word: int) -> DriveState | None:
    """The state a statusword reports; None for a pattern the profile does not define."""
    for state, (mask, value) in _STATUS_PATTERN.items():
        if word & mask == value:
            return state
    return None


def command_of(controlword: int, previous: int) -> Command:
    """Decode a controlword (``previous`` is the last one received, for the reset edge)."""
    if controlword & 0x80 and not previous & 0x80:
        return Command.FAULT_RESET
    if not controlword & 0x02:
        return Command.DISABLE_VOLTAGE
    if not controlword & 0x04:
        return Command.QUICK_STOP
    if not controlword & 0x01:
        return Command.SHUTDOWN
    if not controlword & 0x08:
        return Command.SWITCH_ON
    return Command.ENABLE_OPERATION


S, C = DriveState, Command
# command -> the states it moves, and where to (CiA 402's transition numbers); a state a
# command does not list stays as it is
_MOVES: tuple[tuple[Command, tuple[DriveState, ...], DriveState], ...] = (
    (C.SHUTDOWN, (S.SWITCH_ON_DISABLED, S.SWITCHED_ON, S.OPERATION_ENABLED),
     S.READY_TO_SWITCH_ON),  # 2, 6, 8
    (C.SWITCH_ON, (S.READY_TO_SWITCH_ON, S.OPERATION_ENABLED), S.SWITCHED_ON),  # 3, 5
    # 3 + 4, 4, 16 (16: quick-stop options 5..8 only, see next_state)
    (C.ENABLE_OPERATION, (S.READY_TO_SWITCH_ON, S.SWITCHED_ON, S.QUICK_STOP_ACTIVE),
     S.OPERATION_ENABLED),
    (C.DISABLE_VOLTAGE, (S.READY_TO_SWITCH_ON, S.OPERATION_ENABLED, S.SWITCHED_ON,
                         S.QUICK_STOP_ACTIVE), S.SWITCH_ON_DISABLED),  # 7, 9, 10, 12
    (C.QUICK_STOP, (S.READY_TO_SWITCH_ON, S.SWITCHED_ON), S.SWITCH_ON_DISABLED),  # 7, 10
    (C.QUICK_STOP, (S.OPERATION_ENABLED,), S.QUICK_STOP_ACTIVE),  # 11
    (C.FAULT_RESET, (S.FAULT,), S.SWITCH_ON_DISABLED),  # 15
)
del S, C
_TRANSITIONS: dict[tuple[DriveState, Command], DriveState] = {
    (state, command): to for command, states, to in _MOVES for state in states}


def next_state(state: DriveState, command: Command, quick_stop_option: int = 2) -> DriveState:
    """The drive's state after ``command`` (transitions 2..12, 15, 16)."""
    if (state == DriveState.QUICK_STOP_ACTIVE and command == Command.ENABLE_OPERATION
            and not 5 <= quick_stop_option <= 8):
        return state  # 16 exists only for the options that stay in QUICK_STOP_ACTIVE
    return _TRANSITIONS.get((state, command), state)


def after_stop(state: DriveState, quick_stop_option: int) -> DriveState:
    """The automatic transitions once a stop has finished (one SYNC later here): 12 for
    quick-stop options 0..4, 14 for a fault reaction."""
    if state == DriveState.QUICK_STOP_ACTIVE and quick_stop_option <= 4:
        return DriveState.SWITCH_ON_DISABLED
    if state == DriveState.FAULT_REACTION_ACTIVE:
        return DriveState.FAULT
    if state == DriveState.NOT_READY_TO_SWITCH_ON:
        return DriveState.SWITCH_ON_DISABLED  # 1
    return state


class Target(IntEnum):
    """Where the master wants a drive."""

    DISABLED = 0  # SWITCH_ON_DISABLED: no torque, no voltage
    SWITCHED_ON = 1  # READY (supervisor): powered, no torque, one step from enabled
    ENABLED = 2  # OPERATION_ENABLED: follows the target torque
    QUICK_STOP = 3  # stop now, then off


def controlword_towards(state: DriveState | None, target: Target, previous: int) -> int:
    """The controlword that moves a drive in ``state`` one transition towards ``target``
    (``previous``: the last controlword sent, for the fault-reset edge)."""
    if state is None:
        return CW_DISABLE_VOLTAGE
    if target == Target.QUICK_STOP:
        if state in (DriveState.OPERATION_ENABLED, DriveState.QUICK_STOP_ACTIVE):
            return CW_QUICK_STOP if state == DriveState.OPERATION_ENABLED \
                else CW_DISABLE_VOLTAGE  # stopped: then disable (transition 12)
        return CW_DISABLE_VOLTAGE
    if target == Target.DISABLED:
        return CW_DISABLE_VOLTAGE
    if state == DriveState.FAULT:
        return CW_DISABLE_VOLTAGE if previous & 0x80 else CW_FAULT_RESET  # a fresh edge
    if state in (DriveState.SWITCH_ON_DISABLED, DriveState.NOT_READY_TO_SWITCH_ON,
                 DriveState.FAULT_REACTION_ACTIVE):
        return CW_SHUTDOWN
    if state == DriveState.QUICK_STOP_ACTIVE:
        return CW_DISABLE_VOLTAGE
    if target == Target.SWITCHED_ON:
        return CW_SWITCH_ON  # from READY_TO_SWITCH_ON (3) or OPERATION_ENABLED (5)
    if state == DriveState.READY_TO_SWITCH_ON:
        return CW_SWITCH_ON  # one step at a time: 3, then 4
    return CW_ENABLE_OPERATION


# ---------------------------------------------------------------------- drive units
def torque_to_permille(tau_nm: float, rated_mnm: int, max_permille: int) -> int:
    """0x6071 target torque: thousandths of the rated torque, clamped to 0x6072, NaN -> 0."""
    if tau_nm != tau_nm:
        return 0
    pm = round(tau_nm * 1e6 / rated_mnm)
    return max_permille if pm > max_permille else (-max_permille if pm < -max_permille else pm)


def permille_to_torque(permille: int, rated_mnm: int) -> float:
    return permille * rated_mnm * 1e-6
