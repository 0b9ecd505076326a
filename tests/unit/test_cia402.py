"""CiA 402 device control, table-driven, against the standard's own numbers.

The tables are transcribed from CiA 402-2 (IEC 61800-7-201) by hand, as hex controlwords and
statuswords, not built from the module's constants: state machine figure, table "Command
coding" (controlword bits 7, 3..0) and table "State coding" (statusword bits 6, 5, 3..0).
"""

from __future__ import annotations

import pytest

from plant_emulator.drives.cia402 import EmulatedDrive
from uwarm_common.cia402 import (
    DriveState,
    Target,
    command_of,
    controlword_towards,
    next_state,
    permille_to_torque,
    state_of,
    statusword,
    torque_to_permille,
)

D = DriveState
# (transition, from state, controlword, to state)
TRANSITIONS = [
    (2, D.SWITCH_ON_DISABLED, 0x0006, D.READY_TO_SWITCH_ON),
    (3, D.READY_TO_SWITCH_ON, 0x0007, D.SWITCHED_ON),
    ("3+4", D.READY_TO_SWITCH_ON, 0x000F, D.OPERATION_ENABLED),
    (4, D.SWITCHED_ON, 0x000F, D.OPERATION_ENABLED),
    (5, D.OPERATION_ENABLED, 0x0007, D.SWITCHED_ON),
    (6, D.SWITCHED_ON, 0x0006, D.READY_TO_SWITCH_ON),
    (7, D.READY_TO_SWITCH_ON, 0x0000, D.SWITCH_ON_DISABLED),
    ("7q", D.READY_TO_SWITCH_ON, 0x0002, D.SWITCH_ON_DISABLED),
    (8, D.OPERATION_ENABLED, 0x0006, D.READY_TO_SWITCH_ON),
    (9, D.OPERATION_ENABLED, 0x0000, D.SWITCH_ON_DISABLED),
    (10, D.SWITCHED_ON, 0x0000, D.SWITCH_ON_DISABLED),
    ("10q", D.SWITCHED_ON, 0x0002, D.SWITCH_ON_DISABLED),
    (11, D.OPERATION_ENABLED, 0x0002, D.QUICK_STOP_ACTIVE),
    (12, D.QUICK_STOP_ACTIVE, 0x0000, D.SWITCH_ON_DISABLED),
    (15, D.FAULT, 0x0080, D.SWITCH_ON_DISABLED),
    # "don't care" bits: bit 1 low is disable voltage whatever else is set
    ("9x", D.OPERATION_ENABLED, 0x000D, D.SWITCH_ON_DISABLED),
    # bits 4..6, 8.. are mode specific / halt: they do not change the device control
    ("4h", D.SWITCHED_ON, 0x010F, D.OPERATION_ENABLED),
    # commands with no transition from that state leave it alone
    ("-", D.SWITCH_ON_DISABLED, 0x000F, D.SWITCH_ON_DISABLED),
    ("-", D.SWITCH_ON_DISABLED, 0x0007, D.SWITCH_ON_DISABLED),
    ("-", D.FAULT, 0x000F, D.FAULT),
    ("-", D.FAULT, 0x0006, D.FAULT),
    ("-", D.OPERATION_ENABLED, 0x000F, D.OPERATION_ENABLED),
]


@pytest.mark.parametrize(("transition", "start", "controlword", "end"), TRANSITIONS,
                         ids=[f"{t}:{s.name}:0x{c:04X}" for t, s, c, _ in TRANSITIONS])
def test_transition(transition, start, controlword, end) -> None:
    assert next_state(start, command_of(controlword, 0x0000)) == end


def test_fault_reset_needs_a_rising_edge() -> None:
    assert next_state(D.FAULT, command_of(0x0080, 0x0080)) == D.FAULT
    assert next_state(D.FAULT, command_of(0x0080, 0x0000)) == D.SWITCH_ON_DISABLED


@pytest.mark.parametrize(("option", "end"), [(2, D.QUICK_STOP_ACTIVE), (6, D.OPERATION_ENABLED)])
def test_transition_16_only_for_options_5_to_8(option, end) -> None:
    assert next_state(D.QUICK_STOP_ACTIVE, command_of(0x000F, 0), option) == end


# statusword as a drive reports it (bit 4 voltage enabled, bit 9 remote) -> state
STATUSWORDS = [
    (0x0200, D.NOT_READY_TO_SWITCH_ON),
    (0x0240, D.SWITCH_ON_DISABLED),
    (0x0231, D.READY_TO_SWITCH_ON),
    (0x0233, D.SWITCHED_ON),
    (0x0237, D.OPERATION_ENABLED),
    (0x0217, D.QUICK_STOP_ACTIVE),
    (0x021F, D.FAULT_REACTION_ACTIVE),
    (0x0218, D.FAULT),
    (0x1637, D.OPERATION_ENABLED),  # bits 10, 12 (target reached, mode specific): no matter
]


@pytest.mark.parametrize(("word", "state"), STATUSWORDS)
def test_state_of_statusword(word, state) -> None:
    assert state_of(word) == state


@pytest.mark.parametrize(("word", "state"), STATUSWORDS[:8])
def test_statusword_round_trip(word, state) -> None:
    assert statusword(state) == word
    assert state_of(statusword(state)) == state


def test_undefined_statusword_pattern() -> None:
    assert state_of(0x0001) is None  # ready to switch on without quick stop bit: undefined


def _walk(target: Target, start: DriveState, option: int = 2, steps: int = 8
          ) -> list[DriveState]:
    """The master's controlwords applied to the drive's table, one per cycle."""
    state, prev, seen = start, 0, [start]
    for _ in range(steps):
        cw = controlword_towards(state, target, prev)
        state = next_state(state, command_of(cw, prev), option)
        if state == D.QUICK_STOP_ACTIVE and option <= 4:
            seen.append(state)
            state = D.SWITCH_ON_DISABLED  # automatic 12 after the stop
        prev = cw
        seen.append(state)
    return seen


def test_master_walks_to_operation_enabled_one_transition_per_cycle() -> None:
    seen = _walk(Target.ENABLED, D.SWITCH_ON_DISABLED, steps=4)
    assert seen == [D.SWITCH_ON_DISABLED, D.READY_TO_SWITCH_ON, D.SWITCHED_ON,
                    D.OPERATION_ENABLED, D.OPERATION_ENABLED]


def test_master_resets_a_fault_then_enables() -> None:
    seen = _walk(Target.ENABLED, D.FAULT, steps=4)
    assert seen == [D.FAULT, D.SWITCH_ON_DISABLED, D.READY_TO_SWITCH_ON, D.SWITCHED_ON,
                    D.OPERATION_ENABLED]


def test_master_quick_stop_then_disable() -> None:
    assert controlword_towards(D.OPERATION_ENABLED, Target.QUICK_STOP, 0x000F) == 0x0002
    assert controlword_towards(D.QUICK_STOP_ACTIVE, Target.QUICK_STOP, 0x0002) == 0x0000
    seen = _walk(Target.QUICK_STOP, D.OPERATION_ENABLED, option=6, steps=2)
    assert seen == [D.OPERATION_ENABLED, D.QUICK_STOP_ACTIVE, D.SWITCH_ON_DISABLED]


def test_master_ready_is_switched_on() -> None:
    assert _walk(Target.SWITCHED_ON, D.SWITCH_ON_DISABLED, steps=3)[-1] == D.SWITCHED_ON
    assert controlword_towards(D.OPERATION_ENABLED, Target.SWITCHED_ON, 0x000F) == 0x0007


def test_torque_units() -> None:
    # rated 20 N m = 20000 mN m: 1 per mille = 0.02 N m; clamp at 0x6072
    assert torque_to_permille(1.0, 20000, 3000) == 50
    assert torque_to_permille(-0.011, 20000, 3000) == -1
    assert torque_to_permille(100.0, 20000, 3000) == 3000
    assert torque_to_permille(float("nan"), 20000, 3000) == 0
    assert permille_to_torque(50, 20000) == pytest.approx(1.0)


def test_emulated_drive_applies_rpdo_at_the_sync_and_quick_stops() -> None:
    d = EmulatedDrive(20000, 3000, quick_stop_option=2)
    d.mode = 10
    for cw in (0x0006, 0x0007):
        d.on_sync(True, cw, 500)
        assert d.torque_nm() == 0.0
    d.on_sync(True, 0x000F, 500)
    assert d.state == D.OPERATION_ENABLED and d.torque_nm() == pytest.approx(10.0)
    d.on_sync(True, 0x000F, 5000)
    assert d.applied_permille() == 3000  # 0x6072
    d.on_sync(True, 0x0002, 500)
    assert d.state == D.QUICK_STOP_ACTIVE and d.torque_nm() == 0.0
    d.on_sync(False, 0, 0)  # option 2: the stop is over, transition 12
    assert d.state == D.SWITCH_ON_DISABLED


def test_emulated_drive_fault_needs_reset_and_cst_mode() -> None:
    d = EmulatedDrive(20000, 3000)
    for cw in (0x0006, 0x0007, 0x000F):
        d.on_sync(True, cw, 100)
    assert d.enabled and d.torque_nm() == 0.0  # mode 0: no torque outside CST
    d.mode = 10
    assert d.torque_nm() == pytest.approx(2.0)
    assert d.fault(0x5000) and not d.fault(0x5000)
    assert d.torque_nm() == 0.0
    d.on_sync(True, 0x000F, 100)
    assert d.state == D.FAULT and d.fault_code == 0x5000
    d.on_sync(True, 0x0080, 0)
    assert d.state == D.SWITCH_ON_DISABLED and d.fault_code == 0
