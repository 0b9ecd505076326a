"""Controller configuration: TOML into frozen dataclasses (see ``controller.example.toml``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

from controller.laws import LawParams
from controller.trajectory import Trajectory
from uwarm_common.arm_model import ArmParams
from uwarm_common.config import Bounds, Range, build, check_bounds, load_toml, require
from uwarm_common.timing import RealtimeConfig

MAX_DURATION_S = 30 * 24 * 3600.0  # as the --duration flags (uwarm_common.cli_support)


@dataclass(frozen=True)
class ControllerConfig:
    rate_hz: float = 1000.0
    law: LawParams = field(default_factory=LawParams)
    # The controller's nominal model: the paper's structure, its own parameters.  Smooth
    # Coulomb term so encoder noise around zero speed does not chatter the feed-forward.
    nominal: ArmParams = field(default_factory=lambda: ArmParams(coulomb_smoothing=0.02))
    trajectory: Trajectory = field(default_factory=Trajectory)
    velocity_bandwidth_hz: float = 40.0
    # "alpha_beta": kinematic tracker; "model": observer with the nominal model, the applied
    # torque and an acceleration bias (controller.core.ModelAidedVelocity)
    velocity_estimator: str = "alpha_beta"
    # with the "model" observer: subtract M^ times its acceleration bias from the torque
    compensate_bias: bool = False
    # with the "model" observer: start at this bandwidth, decaying to velocity_bandwidth_hz
    # with time constant velocity_start_s (0 = no start-up schedule)
    velocity_start_bandwidth_hz: float = 0.0
    velocity_start_s: float = 0.2
    # real time, "model" observer: from the law's wake to the torque acting in the plant,
    # on top of the feedback's age (exec + transport + the plant's substep wait; measured
    # here: encoder -> torque latency 338 us at a feedback age of 201 us, plus half a
    # 200 us substep)
    command_latency_us: float = 240.0
    # no fresh feedback for this many cycles the controller itself ran -> FAULT (its own
    # stalls do not count: those are ``stall_limit_ms``'s)
    feedback_timeout_periods: int = 3
    # the controller did not run for longer than this (a stall of its own) -> FAULT OVERRUN;
    # shorter stalls are counted and the law re-seeds if the plant moved on meanwhile
    stall_limit_ms: float = 100.0
    # never diverge: |e| of either joint above this while ACTIVE -> FAULT TRACKING_LIMIT.
    # 0.3: real-time runs the host merely degrades (17-27 % steal here) reached 0.16 rad and
    # recovered; the diverging runs of issue 21 (207-276 % tracking error) went far beyond
    max_tracking_error_rad: float = 0.3
    # ... armed once the error is first within it; an arm enabled farther away must get
    # there within this long
    max_approach_s: float = 2.0
    # a torque at its limit for longer than this -> FAULT SATURATION_LIMIT
    max_saturation_ms: float = 50.0
    # after more than this many plant periods between two samples the law re-seeds
    # (velocity estimate, integrators, filters) and its torque ramps up over resume_ramp_ms.
    # Shorter gaps the estimate bridges (the feedback clock counts their periods); at 3 the
    # 10 s demo re-seeded 77 times at load 3 and its TV went from 30 to 413 N m/s.  20: the
    # plant's own watchdog, beyond which a real drive has zeroed the torque anyway.
    resume_gap_periods: int = 20
    resume_ramp_ms: float = 20.0
    # plant time the emulator did not simulate (its lagging frames: it stalled for its
    # lag_freeze_ms, 2, or more), in ms per second of frames -> FAULT PLANT_LAGGING
    plant_lag_limit_ms_per_s: float = 100.0
    # lockstep: ACTIVE and waiting this long in all for the plant's next feedback -> FAULT
    # FEEDBACK_STALE (the plant is gone); an emulated guest under load needs more
    lockstep_feedback_timeout_s: float = 5.0
    crc_error_limit: int = 3  # consecutive bad-CRC feedback frames -> FAULT
    counter_max_delta: int = 3  # alive-counter step accepted (2..delta counted as lost)
    enable_on_start: bool = False  # go ACTIVE on the first valid feedback (launcher, tests)
    lockstep: bool = False  # compute on each feedback frame instead of on a clock
    phase_lock: bool = True  # align the wake-up to the feedback frames' arrival (SYNC style)
    phase_target_us: float = 200.0  # wake this long after the feedback frame's arrival
    status_period_ms: int = 10
    duration_s: float = 0.0  # 0 = until stopped
    realtime: RealtimeConfig = field(default_factory=RealtimeConfig)
    dbc: str = ""  # empty: the packaged dbc/uwarm.dbc
    key_file: str = ""  # operator-command key (AES-128, not group/world-readable); "" = none

    # every numeric key: finite and in range (checked before any bus is opened, by the
    # node and by the launcher's pre-check alike)
    BOUNDS: ClassVar[Bounds] = {
        "rate_hz": Range(10.0, 10000.0, unit="Hz"),
        "velocity_bandwidth_hz": Range(0.0, 5000.0, low_open=True, unit="Hz"),
        "velocity_start_bandwidth_hz": Range(0.0, 5000.0, unit="Hz"),
        "velocity_start_s": Range(0.0, 3600.0, low_open=True, unit="s"),
        "command_latency_us": Range(0.0, 1e6, unit="us"),
        "feedback_timeout_periods": Range(1, 1000, unit="periods"),
        "crc_error_limit": Range(1, 1000),
        "counter_max_delta": Range(1, 14),
        "phase_target_us": Range(0.0, 1e5, unit="us"),
        "status_period_ms": Range(1, 60000, unit="ms"),
        "duration_s": Range(0.0, MAX_DURATION_S, unit="s"),
        "stall_limit_ms": Range(0.0, 60000.0, unit="ms"),  # 0: off
        "max_tracking_error_rad": Range(0.0, 10.0, unit="rad"),  # 0: off
        "max_approach_s": Range(0.0, 3600.0, unit="s"),
        "max_saturation_ms": Range(0.0, 60000.0, unit="ms"),  # 0: off
        "resume_gap_periods": Range(1, 1000, unit="periods"),
        "resume_ramp_ms": Range(0.0, 10000.0, unit="ms"),
        "plant_lag_limit_ms_per_s": Range(0.0, 1000.0, unit="ms/s"),  # 0: off
        "lockstep_feedback_timeout_s": Range(0.1, 86400.0, unit="s"),
    }

    def __post_init__(self) -> None:
        # every range is in BOUNDS; this key is the one that is not a number
        require(self.velocity_estimator in ("alpha_beta", "model"),
                f"velocity_estimator = {self.velocity_estimator!r}: expected alpha_beta or model")
        check_bounds(self, self.BOUNDS)

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz


def with_nominal_error(nominal: ArmParams, error: float) -> ArmParams:
    """The controller's *nominal error*: what it believes about the arm, off by +-error
    (masses and drag high, added mass and friction low); the plant is not touched.

    One convention for both ways a model and an arm differ, factors on Table 1
    (``ArmParams.scaled``): the nominal error scales the controller's model (--nominal-error,
    ``Case.nominal_error``), a campaign's *plant spread* (its [plant] factors) scales the
    arm.  A factor of 1.3 on the plant's m1 with the nominal at Table 1 is +30 % of mass the
    controller does not know of; a nominal error of 0.3 is a controller that believes in
    30 % more mass than the arm has."""
    up, down = 1.0 + error, 1.0 - error
    return nominal.scaled(m1=up, m2=up, cd1=up, cd2=up, added_mass_scale=down, kc1=down,
                          kc2=down, kv1=down, kv2=down)


with_model_error = with_nominal_error  # the old name


def load_controller_config(path: str | Path | None) -> ControllerConfig:
    if path is None:
        return ControllerConfig()
    return build(ControllerConfig, load_toml(path), source=str(path))
