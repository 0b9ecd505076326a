"""One emulated CiA 402 servo drive's device control (pure: no bus, no clock).

Synchronous RPDO semantics (CiA 301): the controlword and target torque received between two
SYNCs take effect at the next SYNC.  At a SYNC the drive first finishes what the previous one
started (a quick stop or fault reaction ends: transitions 12 and 14), then applies the latched
command.  In CST mode (0x6060 = 10) and OPERATION_ENABLED the motor follows the target torque
(per-mille of the rated torque 0x6076, clamped to 0x6072); in every other state or mode the
torque is zero.  A quick stop zeroes the torque at once (an emulated drive has no ramp).

The operator's e-stop acts like the drive's own quick-stop input: OPERATION_ENABLED goes to
QUICK_STOP_ACTIVE (transition 11) and the powered states to SWITCH_ON_DISABLED (7, 10) at
once, whatever the master's controlword says, and the drive stays out of the powered states
until ``release`` (the operator's RESET); fault handling goes on as usual.

A command-watchdog fault (EMCY 0x8250: the master went silent while the drive was enabled)
latches beyond the drive's own fault reset: the master's FAULT_RESET edge is refused until
the operator's RESET (``release``), so a master that died cannot be revived, nor
impersonated, by whoever sends the next RPDOs; after the RESET the master walks the drive up
again (fault reset, shutdown, switch on, enable operation: a fresh ENABLE).  The silence that
watchdog measures is the master's, not the emulator's: time in which the emulator itself did
not run (``stalled``: the host stalled it, or a SIGSTOP) is not counted, as in the DBC
profile's ``guard.DriveGuard``.
"""

from __future__ import annotations

from uwarm_common.cia402 import (
    MODE_CST,
    Command,
    DriveState,
    after_stop,
    command_of,
    next_state,
    permille_to_torque,
    statusword,
)

_POWERED = (DriveState.READY_TO_SWITCH_ON, DriveState.SWITCHED_ON, DriveState.OPERATION_ENABLED)
EMCY_COMMAND_WATCHDOG = 0x8250  # no RPDO within the watchdog time while enabled


class EmulatedDrive:
    def __init__(self, rated_mnm: int, max_permille: int, quick_stop_option: int = 2) -> None:
        self.rated_mnm = rated_mnm
        self.max_permille = max_permille
        self.quick_stop_option = quick_stop_option
        self.mode = 0
        self.state = DriveState.SWITCH_ON_DISABLED  # after power-up (transitions 0, 1)
        self.last_controlword = 0
        self.target_permille = 0
        self.fault_code = 0  # the EMCY code of the latched fault, 0 when none
        self.faults = 0
        self.estopped = False
        self.watchdog_latched = False  # a 0x8250 fault: FAULT_RESET refused until ``release``
        self._stop_since_sync = False  # a stop began between SYNCs: it ends one SYNC later
        self.last_rpdo_ns = 0  # arrival of the last valid RPDO
        self.stalled_ns = 0  # the emulator's own stall since then (not the master's silence)
        self._stall_start = self._stall_end = 0  # the last one

    def on_sync(self, latched: bool, controlword: int, target_permille: int) -> None:
        """A SYNC: finish stops, then apply the command latched since the last SYNC."""
        if self._stop_since_sync:
            self._stop_since_sync = False  # this SYNC reports it; the next one finishes it
        else:
            self.state = after_stop(self.state, self.quick_stop_option)
        if latched:
            command = command_of(controlword, self.last_controlword)
            self.last_controlword = controlword
            held = False
            if command == Command.FAULT_RESET and self.state == DriveState.FAULT:
                held = self.watchdog_latched  # the operator's RESET first
                if not held:
                    self.fault_code = 0
            state = self.state if held else next_state(self.state, command,
                                                       self.quick_stop_option)
            if not (self.estopped and state in _POWERED):
                self.state = state
            self.target_permille = target_permille

    def commanded(self, arrival_ns: int) -> None:
        """A valid RPDO arrived (its kernel stamp): the master is alive.  Read after a
        stall of ours, it may have arrived within it: the rest of that stall stays ours."""
        self.last_rpdo_ns = arrival_ns
        self.stalled_ns = max(0, self._stall_end - max(self._stall_start, arrival_ns))

    def stalled(self, start_ns: int, end_ns: int) -> None:
        """The emulator itself did not run from ``start_ns`` to ``end_ns``: not silence of
        the master's (only the part after the last RPDO counts against it)."""
        self.stalled_ns += max(0, end_ns - max(start_ns, self.last_rpdo_ns))
        self._stall_start, self._stall_end = start_ns, end_ns

    def watchdog_expired(self, now: int, watchdog_ns: int) -> bool:
        """Enabled, and the master silent (in time the emulator ran) for over ``watchdog_ns``."""
        return self.enabled and now - self.last_rpdo_ns - self.stalled_ns > watchdog_ns

    def estop(self) -> None:
        """The e-stop input: stop now (no torque from here on), latched until ``release``."""
        self.estopped = True
        if self.state == DriveState.OPERATION_ENABLED:
            self.state = DriveState.QUICK_STOP_ACTIVE  # 11; 12 at the second SYNC from now
            self._stop_since_sync = True
        elif self.state in (DriveState.READY_TO_SWITCH_ON, DriveState.SWITCHED_ON):
            self.state = DriveState.SWITCH_ON_DISABLED  # 7, 10

    def release(self) -> None:
        """RESET: the master may walk the drive back up (a watchdog fault too)."""
        self.estopped = False
        self.watchdog_latched = False

    def fault(self, code: int) -> bool:
        """Enter the fault reaction (transition 13); False if a fault is already latched."""
        if self.state in (DriveState.FAULT, DriveState.FAULT_REACTION_ACTIVE):
            return False
        self.state = DriveState.FAULT_REACTION_ACTIVE
        self.fault_code = code
        self.watchdog_latched = code == EMCY_COMMAND_WATCHDOG
        self.faults += 1
        return True

    @property
    def enabled(self) -> bool:
        return self.state == DriveState.OPERATION_ENABLED

    def applied_permille(self) -> int:
        if self.state != DriveState.OPERATION_ENABLED or self.mode != MODE_CST:
            return 0
        pm, hi = self.target_permille, self.max_permille
        return hi if pm > hi else (-hi if pm < -hi else pm)

    def torque_nm(self) -> float:
        return permille_to_torque(self.applied_permille(), self.rated_mnm)

    def statusword(self) -> int:
        return statusword(self.state)
