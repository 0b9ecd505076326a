"""The pure pieces of issue 21: the controller's own stalls, the motion guard, the plant-lag
rate, the resume ramp, the lagging flag in the feedback clock, the supervisor's plant-watchdog
rule, and the launcher's cause line."""

from __future__ import annotations

from controller.contract import FeedbackClock
from controller.supervisor import (
    ARM_CYCLES,
    LagMeter,
    MotionGuard,
    ResumeRamp,
    StallLog,
    Supervisor,
)
from plant_emulator.lag import FrameGaps, LagRecord
from uwarm_common.protocol import FaultReason, State
from uwarm_hil.launch.cause import explain, host_timing

MS = 1_000_000


def test_stall_log_counts_only_gaps_of_a_whole_missed_period_and_keeps_the_longest() -> None:
    log = StallLog(MS, limit_ns=100 * MS)
    assert log.wake(0, 5 * MS) == 0  # no previous wake yet
    assert log.wake(10 * MS, 11 * MS + 900_000) == 0  # 0.9 ms late: jitter, not a stall
    assert log.wake(20 * MS, 23 * MS) == 2 * MS
    gap = log.wake(30 * MS, 241 * MS)
    assert gap == 210 * MS and log.exceeds_limit(gap) and not log.exceeds_limit(2 * MS)
    s = log.summary(origin_ns=0)
    assert s["count"] == 2 and s["over_limit"] == 1 and s["total_ms"] == 212.0
    assert s["longest"][0] == {"ms": 210.0, "at_s": 0.241}  # longest first, with its time


def test_motion_guard_arms_at_the_reference_then_trips_on_error_and_saturation() -> None:
    g = MotionGuard(0.1, max_saturated=3, tau_max=(50.0, 50.0), max_approach=5)
    # enabled 0.3 rad away: approaching, not a fault, even at the torque limit
    for _ in range(5):
        assert g.check(0.3, 0.0, 50.0, 0.0) == FaultReason.NONE
    assert not g.armed
    assert g.check(0.05, 0.0, 50.0, 0.0) == FaultReason.NONE and g.armed
    for _ in range(2):  # at the limit: 3 steps in a row allowed, counted from arming
        assert g.check(0.05, 0.0, 50.0, 0.0) == FaultReason.NONE
    assert g.check(0.05, 0.0, -50.0, 0.0) == FaultReason.SATURATION_LIMIT
    g.reset()
    g.check(0.0, 0.0, 1.0, 1.0)
    assert g.check(0.0, -0.11, 1.0, 1.0) == FaultReason.TRACKING_LIMIT
    assert g.check(float("nan"), 0.0, 1.0, 1.0) == FaultReason.TRACKING_LIMIT


def test_motion_guard_faults_an_arm_that_never_reaches_its_reference() -> None:
    g = MotionGuard(0.1, max_saturated=0, tau_max=(50.0, 50.0), max_approach=3)
    results = [g.check(0.5, 0.0, 50.0, 0.0) for _ in range(4)]
    assert results == [FaultReason.NONE] * 3 + [FaultReason.TRACKING_LIMIT]


def test_lag_meter_trips_on_the_time_not_simulated_not_on_the_frames() -> None:
    m = LagMeter(rate_hz=1000.0, limit_ms_per_s=100.0)  # 100 periods a second
    # a leaky sum over ~1000 frames: a 2-period gap (1 not simulated) every 20 frames is
    # 50 a second, settling near 50 periods: under the limit
    assert not any([m.sample(k % 20 == 0, 2) for k in range(5000)])
    assert m.frames == 250 and m.periods == 250
    # as many frames, each after an 11-period gap (10 lost): 500 a second, over it
    m2 = LagMeter(rate_hz=1000.0, limit_ms_per_s=100.0)
    assert any([m2.sample(k % 20 == 0, 11) for k in range(2000)])
    assert not LagMeter(1000.0, 0.0).sample(True, 10_000)  # 0: off


def test_resume_ramp_scales_from_zero_after_a_gap_only() -> None:
    r = ResumeRamp(max_gap=20, ramp_steps=4)
    assert not r.gap(20) and r.scale() == 1.0
    assert r.gap(21) and r.resumes == 1
    assert [r.scale() for _ in range(5)] == [0.25, 0.5, 0.75, 1.0, 1.0]


def test_feedback_clock_counts_a_lagging_frame_as_the_counter_says() -> None:
    clock = FeedbackClock(MS)
    clock.periods(1, 0)
    assert clock.periods(1, 1 * MS) == 1
    assert clock.periods(1, 11 * MS) == 10  # a plant that caught up: the arrival grid says 10
    assert clock.periods(1, 31 * MS, lagging=True) == 1  # the emulator froze: one period
    assert clock.periods(1, 32 * MS) == 1  # the grid moved on with it: no phantom periods


def test_lag_record_flags_the_next_frame_and_status_once() -> None:
    lag = LagRecord()
    lag.origin_ns = 1_000 * MS
    lag.lost(7, wall_ns=1_500 * MS, sim_t=0.4)
    lag.lost(150, wall_ns=2_000 * MS, sim_t=0.6)
    assert lag.take_pending() and not lag.take_pending()
    assert lag.take_status() and not lag.take_status()
    s = lag.summary(sim_t=1.0, period_s=1e-3)
    assert s["periods_not_simulated"] == 157 and s["lag_events"] == 2
    assert s["longest"][0] == {"ms": 150.0, "at_s": 1.0, "sim_t_s": 0.6}
    assert s["origin_ns"] == 1_000 * MS
    assert s["fraction_simulated"] == round(1.0 / 1.157, 4)


def _active(sup: Supervisor) -> None:
    sup.observe(True, True, False, False)  # INIT -> READY
    sup.command(1, 0, True)  # ENABLE
    assert sup.state == State.ACTIVE


def test_plant_watchdog_after_it_was_clear_is_a_fault() -> None:
    sup = Supervisor()
    _active(sup)
    sup.observe(True, True, False, False)
    assert sup.state == State.ACTIVE
    sup.observe(False, True, True, False)  # the drives zeroed the torque on their own
    assert (sup.state, sup.fault) == (State.FAULT, FaultReason.PLANT_WATCHDOG)


def test_a_plant_that_stays_tripped_after_enable_is_a_fault_in_arm_cycles() -> None:
    sup = Supervisor()
    _active(sup)
    for _ in range(ARM_CYCLES):
        sup.observe(True, True, True, False)
    assert sup.state == State.ACTIVE  # its first frames may predate our enabled torque
    sup.observe(True, True, True, False)
    assert sup.fault == FaultReason.PLANT_WATCHDOG


def _ctrl(fault: str, stall_ms: float = 0.0) -> dict:
    origin = 10_000_000_000
    return {"final_state": "FAULT", "fault": fault, "origin_ns": origin,
            "events": [{"event": "state -> FAULT", "t_ns": origin + 7_900_000_000}],
            "stalls": {"count": 1 if stall_ms else 0, "over_limit": 0,
                       "longest": [{"ms": stall_ms, "at_s": 7.9}] if stall_ms else []}}


def test_the_cause_names_the_host_when_the_host_stalled() -> None:
    cause, host = explain(_ctrl("OVERRUN", 99.8), {})
    assert host and cause.startswith("host stall: controller woke 99.8 ms late at t = 7.9 s")
    assert cause.endswith("over the controller's stall limit: OVERRUN") and cause.count("t = ") == 1
    plant = {"realtime_kept": {"lag_events": 3, "simulated_s": 1.4, "not_simulated_s": 6.6,
                               "longest": [{"ms": 900.0, "at_s": 4.0}]}}
    cause, host = explain(_ctrl("FEEDBACK_STALE"), plant)
    assert host and cause.startswith("plant could not keep real time: 1.4 s simulated")
    assert "FEEDBACK_STALE at t = 7.9 s" in cause
    cause, host = explain(_ctrl("TRACKING_LIMIT"), {})
    assert not host and cause.startswith("controller fault TRACKING_LIMIT at t = 7.9 s")
    assert explain({"final_state": "READY", "fault": "NONE"}, {}) == ("", False)
    # CiA 402: a stalled master makes the drives' command watchdog fault them (0x8250)
    cause, host = explain(_ctrl("PLANT_FAULT", 50.9), {"watchdog_trips": 2})
    assert host and cause.startswith("host stall: controller woke 50.9 ms late")
    assert "command watchdog" in cause and "PLANT_FAULT at t = 7.9 s" in cause
    assert explain(_ctrl("PLANT_FAULT", 50.9), {"watchdog_trips": 0})[1] is False
    assert explain(_ctrl("PLANT_FAULT", 1.0), {"watchdog_trips": 2})[1] is False
    assert host_timing(_ctrl("OVERRUN", 99.8), plant)["controller_longest_stall_ms"] == 99.8


def test_a_frame_gap_of_two_periods_or_more_is_counted_with_its_length() -> None:
    gaps = FrameGaps(period_ns=1 * MS)
    t = 1_000 * MS
    for _ in range(5):  # on time, and 1.9 periods (jitter, not a missed slot)
        t += 1 * MS
        gaps.sent(t, 0.0)
    t += 1_900_000
    gaps.sent(t, 0.0)
    assert gaps.count == 0
    t += 3_400_000  # a caught-up stall: 3.4 periods without a frame
    gaps.sent(t, 0.5)
    t += 2 * MS
    gaps.sent(t, 0.6)
    s = gaps.summary(origin_ns=1_000 * MS)
    assert s["count"] == 2
    assert s["longest"][0] == {"ms": 3.4, "at_s": round((t - 2 * MS - 1_000 * MS) * 1e-9, 3),
                               "sim_t_s": 0.5}
    assert s["longest"][1]["ms"] == 2.0


def _plant_with_gap(gap_ms: float, end_s: float) -> dict:
    origin = 10_000_000_000  # the plant's clock origin: the controller's, here
    return {"realtime_kept": {"lag_events": 0, "origin_ns": origin,
                              "late_frames": {"count": 1, "longest": [
                                  {"ms": gap_ms, "at_s": end_s, "sim_t_s": end_s}]}}}


def test_a_stale_stream_from_a_caught_up_plant_stall_is_the_hosts() -> None:
    ctrl = _ctrl("FEEDBACK_STALE") | {"limits": {"feedback_timeout_periods": 3}}
    # the gap spans the fault at 7.9 s: the host stopped the plant, not the controller
    cause, host = explain(ctrl, _plant_with_gap(3.6, 7.9012))
    assert host and cause.startswith("host stall of the plant: it sent no feedback for 3.6 ms")
    assert "FEEDBACK_STALE at t = 7.9 s" in cause
    # a gap long ago, or shorter than the timeout, is not this fault's cause
    for plant in (_plant_with_gap(3.6, 5.0), _plant_with_gap(2.5, 7.9012)):
        cause, host = explain(ctrl, plant)
        assert not host and cause.startswith("controller fault FEEDBACK_STALE")


def test_late_feedback_frames_are_a_safety_event_an_ok_run_says() -> None:
    from uwarm_hil.launch.summary import safety_events

    plant = _plant_with_gap(3.6, 1.0) | {"watchdog_trips": 1}
    events = safety_events({}, plant)
    assert events == ["plant's feedback 1 times a period or more late (caught-up stalls of the "
                      "emulator, longest 3.6 ms)"]
    assert safety_events({}, {"watchdog_trips": 1}) == []


def test_the_lockstep_wait_for_feedback_is_a_bound_a_config_sets() -> None:
    from controller.config import ControllerConfig
    from controller.contract import Inputs

    nothing = Inputs(None, (), FaultReason.NONE, True, 0)
    assert ControllerConfig().lockstep_feedback_timeout_s == 5.0
    for bound_s, waits_s, faulted in ((1.0, (0.6, 0.3), False), (1.0, (0.6, 0.5), True),
                                      (600.0, (60.0, 60.0), False)):
        sup = Supervisor(lockstep_timeout_ns=round(bound_s * 1e9))
        _active(sup)
        for w in waits_s:
            sup.between(0, nothing, round(w * 1e9))
        assert (sup.fault == FaultReason.FEEDBACK_STALE) is faulted, (bound_s, waits_s)
