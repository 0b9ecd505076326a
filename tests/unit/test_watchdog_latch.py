"""A tripped plant watchdog latches (RESET + a fresh ENABLE), and counts only the silence of
the controller, not the plant's own stall (issue 27 finding 2, issue 21)."""

from __future__ import annotations

from plant_emulator.drives.cia402 import EMCY_COMMAND_WATCHDOG, EmulatedDrive
from plant_emulator.drives.guard import DriveGuard
from uwarm_common.cia402 import DriveState as D

MS = 1_000_000
SUB = MS // 4  # the plant's substep (4 per 1 ms period)


class Plant:
    """The node's use of the guard on a fake clock: per substep, frames in, then the check."""

    def __init__(self) -> None:
        self.guard = DriveGuard(20 * MS, (-60.0, 60.0))
        self.now = 0

    def run(self, ms: float, frame: tuple[float, bool] | None = (20.0, True)) -> None:
        """``ms`` of substeps the plant executed, a torque frame every 1 ms (None: none)."""
        for k in range(round(ms * 4)):
            self.now += SUB
            if frame is not None and k % 4 == 0:
                self.guard.command(frame[0], 0.0, frame[1], self.now)
            self.guard.check(self.now)

    def frozen(self, ms: float) -> None:
        """The plant itself did not run: the runner reports the substeps it skipped."""
        self.now += round(ms * MS)
        self.guard.stalled(round(ms * MS))


def test_the_start_is_not_a_trip_and_the_first_valid_stream_starts_it() -> None:
    p = Plant()
    assert p.guard.tripped and not p.guard.latched
    p.run(30, None)  # never commanded: no trip counted, nothing latched
    assert p.guard.trips == 0 and not p.guard.latched
    p.run(2)
    assert not p.guard.tripped and p.guard.tau == [20.0, 0.0]


def test_a_silent_controller_trips_and_the_trip_latches_until_reset_and_fresh_enable() -> None:
    p = Plant()
    p.run(5)
    p.run(25, None)  # the controller silent 25 ms while the plant ran
    g = p.guard
    assert g.tripped and g.latched and g.trips == 1 and g.tau == [0.0, 0.0]
    p.run(50)  # a spoofer (or the revived controller) streams valid frames, enable 1
    assert g.latched and g.tau == [0.0, 0.0]
    g.reset()  # the operator's RESET ...
    p.run(10)  # ... but the enable bit never dropped since: not a fresh ENABLE
    assert g.latched and g.tau == [0.0, 0.0]
    p.run(3, (20.0, False))  # enable 0 after the RESET ...
    assert g.latched and g.tau == [0.0, 0.0]
    p.run(1)  # ... then 1: released
    assert not g.latched and not g.tripped and g.tau == [20.0, 0.0]
    # last frame at 4.25 ms, tripped at the first substep more than 20 ms later (24.5 ms),
    # released by the first frame of the last millisecond (93.25 ms)
    assert g.latched_time_ns(p.now) == 93_250_000 - 24_500_000
    assert g.trips == 1


def test_a_reset_before_the_trip_does_not_count_for_the_release() -> None:
    p = Plant()
    p.run(5, (20.0, False))
    p.guard.reset()  # nothing latched: no effect
    p.run(25, None)
    p.run(5, (20.0, False))
    p.run(5)
    assert p.guard.latched and p.guard.tau == [0.0, 0.0]


def test_the_plant_frozen_100_ms_is_not_the_controllers_silence() -> None:
    p = Plant()
    p.run(5)
    p.frozen(100)  # SIGSTOP / a host stall: frames queued meanwhile arrive on resume
    p.run(5)
    assert not p.guard.tripped and p.guard.trips == 0 and p.guard.tau == [20.0, 0.0]
    # the whole host stalled: the controller sent nothing either, and its first frame
    # comes 3 ms after the plant resumed: still within its 20 ms
    p.frozen(100)
    p.run(3, None)
    p.run(2)
    assert p.guard.trips == 0 and not p.guard.latched


def test_a_stall_does_not_hide_real_silence_after_it() -> None:
    p = Plant()
    p.run(5)
    p.frozen(100)
    p.run(25, None)  # resumed, and the controller stays silent for 25 ms of our own time
    assert p.guard.latched and p.guard.trips == 1


def test_an_estop_during_the_latch_still_needs_its_reset() -> None:
    p = Plant()
    p.run(5)
    p.run(25, None)
    p.guard.estop()
    p.guard.reset()
    p.run(2, (0.0, False))
    p.run(2)
    assert not p.guard.latched and not p.guard.estopped and p.guard.tau == [20.0, 0.0]


def _enabled_cst_drive() -> EmulatedDrive:
    d = EmulatedDrive(20000, 3000)
    d.mode = 10
    for cw in (0x0006, 0x0007, 0x000F):
        d.on_sync(True, cw, 100)
    assert d.enabled
    return d


def test_a_cia402_watchdog_fault_needs_the_operators_reset_before_the_masters() -> None:
    d = _enabled_cst_drive()
    assert d.fault(EMCY_COMMAND_WATCHDOG)
    d.on_sync(False, 0, 0)
    assert d.state == D.FAULT and d.torque_nm() == 0.0
    for cw in (0x0080, 0x0000, 0x0080, 0x0006, 0x0007, 0x000F):  # the master's walk up
        d.on_sync(True, cw, 100)
    assert d.state == D.FAULT and d.fault_code == EMCY_COMMAND_WATCHDOG  # refused
    d.release()  # the operator's RESET
    for cw in (0x0000, 0x0080, 0x0006, 0x0007, 0x000F):
        d.on_sync(True, cw, 100)
    assert d.enabled and d.fault_code == 0 and d.torque_nm() > 0


def test_other_cia402_faults_are_still_cleared_by_the_master() -> None:
    d = _enabled_cst_drive()
    assert d.fault(0x5000)
    d.on_sync(False, 0, 0)
    d.on_sync(True, 0x0080, 0)
    assert d.state == D.SWITCH_ON_DISABLED and not d.watchdog_latched
