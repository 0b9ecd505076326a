"""``ControllerCore.step``: the one place that counts the reference time and the periods a
sample spans, and that swaps law params at a cycle boundary (issue 22)."""

from __future__ import annotations

from dataclasses import replace

from controller.config import ControllerConfig
from controller.contract import Sample
from controller.core import ControllerCore

CPR = 1 << 20


def _sample(counts: int, periods: int) -> Sample:
    return Sample(0, counts, -counts, periods, periods, 0, 0.0, False, False, False, False,
                  False)


def _core(**changes) -> ControllerCore:
    return ControllerCore.of(replace(ControllerConfig(), **changes), CPR)


def test_the_reference_time_counts_periods_from_the_activating_sample() -> None:
    core = _core(lockstep=True)
    core.start()
    times = []
    for periods in (5, 1, 3, 1):  # the first sample is t = 0 whatever came before
        core.step(_sample(100, periods), True)
        times.append(round(core.ref_time / core.period))
    assert times == [0, 1, 4, 5]
    core.step(_sample(100, 1), True, running=False)  # HOLD: the reference stands
    assert round(core.ref_time / core.period) == 5


def test_from_the_plant_start_the_first_sample_s_periods_count() -> None:
    core = _core(lockstep=True)
    core.start(from_plant_start=True)
    core.step(_sample(100, 3), True)  # frames at ticks 0 and 1 lost: this is tick 2
    assert round(core.ref_time / core.period) == 2


def test_a_gap_beyond_the_resume_limit_re_seeds_and_ramps() -> None:
    cfg = ControllerConfig()
    core = _core(lockstep=True)
    core.start()
    for k in range(5):
        core.step(_sample(100 + k, 1), True)
    assert core.resume.resumes == 0
    full = list(core.step(_sample(105, 1), True))
    core.step(_sample(130, cfg.resume_gap_periods + 1), True)
    assert core.resume.resumes == 1
    assert core.resume.k == 1 < core.resume.ramp_steps  # the torque ramps from here
    assert full != [0.0, 0.0]


def test_the_estimate_follows_the_free_arm_in_real_time_only() -> None:
    for lockstep, keeps in ((False, True), (True, False)):
        core = _core(lockstep=lockstep)
        for k in range(10):  # torque off: only the estimate moves
            assert core.step(_sample(1000 * k, 1), False) == [0.0, 0.0]
        core.start()
        assert core.velocity.started == keeps
        core.lost()
        assert not core.tracking


def test_params_swap_at_a_cycle_boundary() -> None:
    core = _core(lockstep=True)
    core.start()
    for k in range(20):
        core.step(_sample(50 * k, 1), True)
    integral = list(core.ws.integral)
    assert integral != [0.0, 0.0]
    stronger = replace(core.law_params, n1=(20.0, 5.0))
    core.use_params(stronger)  # a calibration: same law, its state goes on
    assert core.law_params is stronger and core.law.params is stronger
    assert core.ws.integral == integral
    core.use_params(replace(stronger, law="smc"))  # another law starts afresh
    assert core.ws.integral == [0.0, 0.0] and core.law.name == "smc"
