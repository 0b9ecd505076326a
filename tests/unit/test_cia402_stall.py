"""The CiA 402 plant's own stalls on a fake clock: the DBC profile's lag policy (a stall of
``lag_freeze_ms`` or more is not simulated but counted, a short miss is caught up) and a
drive watchdog that does not count the emulator's own stall as the master's silence."""

from __future__ import annotations

import itertools

import can
import pytest

from controller.cia402_hardware import Cia402ControllerHardware
from controller.config import ControllerConfig
from controller.contract import Sampling
from plant_emulator.drives.cia402 import EMCY_COMMAND_WATCHDOG, EmulatedDrive
from plant_emulator.hardware.cia402 import Cia402Options
from plant_emulator.node import PlantNode, PlantNodeConfig
from uwarm_common.cia402 import MODE_CST, SW_EMULATOR_LAGGING, DriveState, state_of
from uwarm_common.cia402_pdo import EDS_PATH, PDO_DBC_PATH
from uwarm_common.codec import load_codec
from uwarm_common.plain_codec import load_plain_codec

MS = 1_000_000
_channels = itertools.count()


class FakeClock:
    def __init__(self) -> None:
        self.t = 1_000 * MS

    def __call__(self) -> int:
        return self.t


@pytest.fixture
def node():
    clock = FakeClock()
    channel = f"cia402-stall-{next(_channels)}"
    bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    n = PlantNode(PlantNodeConfig(), bus, clock=clock, sleep=lambda deadline, spin: None,
                  cia402=Cia402Options())
    n.test_clock = clock  # type: ignore[attr-defined]
    n.test_channel = channel  # type: ignore[attr-defined]
    yield n
    bus.shutdown()


def _enable(node: PlantNode) -> None:
    for j, drive in enumerate(node.io.hw.drives):
        drive.mode = MODE_CST
        drive.state = DriveState.OPERATION_ENABLED
        drive.target_permille = 100  # a held torque the arm would move with
        node.io.hw.operational[j] = True
        drive.commanded(node.clock())


def _wake(node: PlantNode, late_ns: int) -> None:
    """One substep cycle whose wake is ``late_ns`` past its deadline, as the runner runs it:
    read, update, write, then the deadlines lost."""
    clock = node.test_clock  # type: ignore[attr-defined]
    period = node.runner.period_ns
    node.runner.times.deadline = clock.t
    clock.t += late_ns
    now = clock.t
    node.read(now)
    node.update(now)
    node.write(now)
    missed = (late_ns + 1) // period  # the runner's count: whole substeps past
    if missed:
        node.skipped(missed)


def test_a_stall_of_lag_freeze_ms_or_more_is_not_simulated_but_counted(node) -> None:
    _enable(node)
    assert node.arm.freeze_periods == 2  # the DBC profile's key and default: 2 ms at 1 kHz
    t0, steps0 = node.plant.t, node.plant.steps
    _wake(node, 150 * MS)  # SIGSTOPped for 150 ms
    kept = node.summary()["realtime_kept"]
    assert kept["lag_events"] == 1
    assert kept["periods_not_simulated"] == 150
    assert kept["longest"][0]["ms"] == pytest.approx(150.0)
    # the arm did not move open-loop through the stall: less than one period simulated
    assert node.plant.t - t0 < node.cfg.plant.period
    assert node.plant.steps - steps0 <= 1
    # the substep grid moved on with the wall clock (150 periods' worth), the arm did not
    assert node.arm.sub_index >= 150 * node.substeps


def test_a_short_miss_is_caught_up_with_the_held_torque(node) -> None:
    _enable(node)
    t0 = node.plant.t
    _wake(node, 3 * MS // 2)  # 1.5 ms: below lag_freeze_ms
    assert node.arm.lag.events == 0
    assert node.summary()["realtime_kept"]["periods_not_simulated"] == 0
    assert node.plant.t - t0 == pytest.approx(1.5e-3, abs=node.arm.sub_dt * 1.01)
    assert node.arm.skipped_periods >= 1


def test_the_drives_watchdog_does_not_count_the_plants_own_stall(node) -> None:
    _enable(node)
    _wake(node, 150 * MS)  # no RPDO can arrive while we are stopped (none queued here)
    assert [d.fault_code for d in node.io.hw.drives] == [0, 0]
    assert all(d.enabled for d in node.io.hw.drives)
    assert node.summary()["watchdog_trips"] == 0
    # ... but the master's own silence after that, in time we ran, still trips it
    period = node.runner.period_ns
    for _ in range(round(21 * MS / period)):
        _wake(node, 0)
        node.test_clock.t += period  # type: ignore[attr-defined]
    assert [d.fault_code for d in node.io.hw.drives] == [EMCY_COMMAND_WATCHDOG] * 2
    assert node.summary()["watchdog_trips"] == 2


def test_a_silent_master_trips_the_watchdog_without_a_stall_of_ours(node) -> None:
    _enable(node)
    period = node.runner.period_ns
    for _ in range(round(19 * MS / period)):
        _wake(node, 0)
        node.test_clock.t += period  # type: ignore[attr-defined]
    assert [d.fault_code for d in node.io.hw.drives] == [0, 0]
    for _ in range(round(2 * MS / period) + 1):
        _wake(node, 0)
        node.test_clock.t += period  # type: ignore[attr-defined]
    assert [d.fault_code for d in node.io.hw.drives] == [EMCY_COMMAND_WATCHDOG] * 2


def test_drive_counts_only_the_part_of_our_stall_after_the_last_rpdo() -> None:
    d = EmulatedDrive(rated_mnm=50_000, max_permille=1000)
    d.mode, d.state = MODE_CST, DriveState.OPERATION_ENABLED
    d.commanded(0)
    d.stalled(10 * MS, 160 * MS)  # we were stopped 10..160 ms
    d.commanded(40 * MS)  # an RPDO the master sent within our stall, read on resume
    assert d.stalled_ns == 120 * MS  # 40..160 was ours, not the master's silence
    assert not d.watchdog_expired(165 * MS, 20 * MS)  # 5 ms of the master's silence
    assert d.watchdog_expired(181 * MS, 20 * MS)  # 21 ms of it


def _statuswords(rx: can.BusABC, fid: int) -> list[int]:
    words = []
    m = rx.recv(0.0)
    while m is not None:
        if m.arbitration_id == fid:
            words.append(int.from_bytes(m.data[0:2], "little"))
        m = rx.recv(0.0)
    return words


def test_the_first_tpdo_after_a_frozen_stall_carries_the_lagging_bit(node) -> None:
    rx = can.Bus(interface="virtual", channel=node.test_channel)
    try:
        _enable(node)
        node.io._on_sync(1)
        _wake(node, 0)  # a SYNC answered on time: no bit
        node.io._on_sync(2)  # the next SYNC arrives, then we stall 150 ms
        _wake(node, 150 * MS)
        node.io._on_sync(3)
        _wake(node, 0)
        words = _statuswords(rx, 0x181)
        assert len(words) == 3
        assert [bool(w & SW_EMULATOR_LAGGING) for w in words] == [False, True, False]
        assert all(state_of(w) == DriveState.OPERATION_ENABLED for w in words)
    finally:
        rx.shutdown()


def _tpdo1(word: int, counts: int) -> bytes:
    return word.to_bytes(2, "little") + counts.to_bytes(4, "little", signed=True) + bytes(2)


@pytest.mark.parametrize("trusted", [True, False])
def test_the_master_counts_a_lagging_set_as_one_period(trusted: bool) -> None:
    bus = can.Bus(interface="virtual", channel=f"cia402-master-{next(_channels)}")
    try:
        hw = Cia402ControllerHardware(bus, load_codec(), load_plain_codec(PDO_DBC_PATH),
                                      [str(EDS_PATH)] * 2, 1_000_000,
                                      sampling=Sampling.of(ControllerConfig()))
        assert hw.trusts_lagging == [True, True]  # the emulator's EDS
        hw.trusts_lagging = [trusted, trusted]  # a real drive's EDS: its bit 14 is its own
        enabled = 0x0027  # OPERATION_ENABLED

        def feedback_set(sync_counter: int, word: int) -> tuple[int, bool]:
            hw.sync_counter = sync_counter
            for fid in (0x181, 0x182):
                hw.handle(can.Message(arbitration_id=fid, data=_tpdo1(word, 7),
                                      is_extended_id=False))
            return hw.feedback.counter, hw.feedback.lagging

        assert feedback_set(1, enabled) == (0, False)
        # 150 SYNCs later, the emulator says it did not simulate them
        lagging = feedback_set(151, enabled | SW_EMULATOR_LAGGING)
        assert lagging == ((1, True) if trusted else (150, False))
        assert feedback_set(152, enabled) == ((2, False) if trusted else (151, False))
        assert hw.frames_summary()["emulator_lagging_sets"] == (1 if trusted else 0)
    finally:
        bus.shutdown()


def test_after_a_short_miss_the_tpdo_reports_the_caught_up_state(node) -> None:
    """Reported first and integrated after, a short miss (1.5 ms: under lag_freeze_ms) would
    reach the master as its motion in the next single SYNC step (a velocity spike: the
    torque kicks)."""
    rx = can.Bus(interface="virtual", channel=node.test_channel)
    try:
        _enable(node)
        for _ in range(50):  # let the arm move
            node.after(0)
        node.io._on_sync(1)
        before = node.plant.encoder_counts()
        _wake(node, 3 * MS // 2)
        m = rx.recv(0.0)
        while m is not None and m.arbitration_id != 0x181:
            m = rx.recv(0.0)
        assert m is not None
        reported = int.from_bytes(m.data[2:6], "little", signed=True)
        assert reported == node.plant.encoder_counts()[0] != before[0]
    finally:
        rx.shutdown()
