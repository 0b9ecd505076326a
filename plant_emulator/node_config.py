"""The plant node's configuration (both profiles' nodes and their shared base read it)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

from plant_emulator.hardware.faults import FaultConfig
from plant_emulator.physics.arm import PlantConfig
from uwarm_common.config import Bounds, Range, check_bounds, require
from uwarm_common.timing import RealtimeConfig


@dataclass(frozen=True)
class PlantNodeConfig:
    plant: PlantConfig = field(default_factory=PlantConfig)
    faults: FaultConfig = field(default_factory=FaultConfig)
    lockstep: bool = False
    watchdog_ms: float = 20.0  # no valid torque for this long -> zero torque
    # a stall of the emulator itself this long or longer is not simulated (the arm would
    # move open-loop while nobody sees it) but counted and flagged; a shorter miss (one
    # period) is integrated late with the held torque, as a drive holds it.  At 5 ms the
    # misses of 2-4 periods that a loaded host makes by the hundred were integrated
    # open-loop: the loop's delay grew and real-time runs diverged to TRACKING_LIMIT
    # (tools/steal.py at 45-60 %: 0.23-0.30 rad; at 2 ms: PLANT_LAGGING at <= 13 mrad)
    lag_freeze_ms: float = 2.0
    handshake_ms: float = 20.0  # lockstep: re-send feedback this often until the first reply
    lockstep_resend_ms: float = 1000.0  # lockstep: re-send if a reply is this late
    duration_s: float = 0.0  # 0 = until stopped
    # room in the logs, made before the loop, for this many seconds of periods (a run whose
    # length its launcher knows: no log grows inside the timed loop); the run still ends
    # when stopped, and a longer one grows its logs as it goes; 0: as duration_s
    log_room_s: float = 0.0
    status_period_ms: int = 10
    counter_max_delta: int = 3
    realtime: RealtimeConfig = field(default_factory=lambda: RealtimeConfig(priority=70,
                                                                           spin_us=50))
    dbc: str = ""
    key_file: str = ""  # operator-command key for the e-stop RESET; "" = unauthenticated

    BOUNDS: ClassVar[Bounds] = {
        "watchdog_ms": Range(0.0, 1000.0, low_open=True, unit="ms"),
        "lag_freeze_ms": Range(1.0, 1000.0, unit="ms"),
        "handshake_ms": Range(0.0, 10000.0, low_open=True, unit="ms"),
        "lockstep_resend_ms": Range(0.0, 1e6, low_open=True, unit="ms"),
        "duration_s": Range(0.0, 30 * 24 * 3600.0, unit="s"),
        "log_room_s": Range(0.0, 30 * 24 * 3600.0, unit="s"),
        "status_period_ms": Range(1, 60000, unit="ms"),
        "counter_max_delta": Range(1, 14),
    }

    def __post_init__(self) -> None:
        require(math.isfinite(self.watchdog_ms) and 0 < self.watchdog_ms <= 1000,
                f"watchdog_ms = {self.watchdog_ms}: expected 0 < watchdog_ms <= 1000")
        require(math.isfinite(self.handshake_ms) and 0 < self.handshake_ms <= 10000,
                f"handshake_ms = {self.handshake_ms}: expected 0 < handshake_ms <= 10000")
        require(math.isfinite(self.lockstep_resend_ms) and self.lockstep_resend_ms > 0,
                "lockstep_resend_ms must be a finite number > 0")
        require(math.isfinite(self.duration_s) and self.duration_s >= 0,
                f"duration_s = {self.duration_s}: expected a finite number >= 0")
        require(self.status_period_ms >= 1, "status_period_ms must be >= 1")
        require(1 <= self.counter_max_delta <= 14, "counter_max_delta must be in 1..14")
        check_bounds(self, self.BOUNDS)
