"""The real-time run's timing, reproduced in simulated time: deterministic A/B of a fix.

``uwarm_hil.simulation.closed_loop`` is the lockstep data path: the torque computed from the
sample at t_k is held over exactly [t_k, t_k+1].  A real-time run differs in three ways, each
measured on this machine's runs (controller_timing.csv, plant_trace.csv) and each reproduced
here:

- **latency**: the torque from the sample at t_k reaches the plant ~0.34 ms later and is
  applied from the next 0.2 ms substep on; until then the previous torque holds;
- **unused frames**: a frame that arrives after the controller's wake is superseded by the
  next one (the counter steps by 2; ~1.7 % of frames);
- **plant stalls**: the plant misses whole ticks, integrates them with the held torque and
  sends its next frame one counter step later (56 times in 20 s, 1-8 periods);
- **a free start**: the plant runs (zero torque, the arm moving on its own) before the
  controller is ACTIVE: ``free_run_periods`` ticks whose frames reach a READY controller
  (3-5 measured with ``uwarm-hil run``'s auto-enable, the handshake; an operator ENABLE:
  seconds).

Per period the plant integrates ``substeps`` RK4 substeps; the encoder sample at the tick
goes to the controller core unless the tick is stalled or the frame unused.  The controller
learns the gap either from the counter alone (``use_arrival_clock=False``, as before) or
through ``controller.contract`` from the frames' arrival times (tick time plus a
jitter below a substep).  Events are drawn from ``random.Random(seed)``, jitter from
``seed + 1``: an A/B sees the same events.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

import numpy as np

from controller.config import ControllerConfig
from controller.contract import SampleMaker, Sampling
from controller.core import ControllerCore
from plant_emulator.physics.arm import Plant, PlantConfig
from uwarm_common.codec import load_codec
from uwarm_common.streams import JointFeedback
from uwarm_hil.simulation.closed_loop import TorqueWire

COUNTER_RANGE = 1 << 62  # the alive counter here never wraps
# measured on a 20 s real-time run here (cylinder plant): extra periods per stall -> count
STALL_EXTRA_PERIODS = ((1, 44), (2, 5), (3, 2), (4, 2), (7, 1), (8, 2))


@dataclass(frozen=True)
class RealtimeTiming:
    latency_substeps: int = 2  # torque applied from this substep of the period on (0.4 ms)
    unused_rate: float = 0.017  # frames superseded before the controller read them
    stalls_per_s: float = 2.8  # plant stalls (ticks with no frame)
    jitter_ns: int = 150_000  # arrival jitter, uniform in [0, jitter)
    free_run_periods: int = 0  # plant ticks before the controller is ACTIVE (zero torque)
    seed: int = 11


@dataclass
class TimingResult:
    t: np.ndarray  # reference time of each law step [s]
    q: np.ndarray  # (n, 2) measured angles the law used
    qref: np.ndarray  # (n, 2)
    tau: np.ndarray  # (n, 2) torque commanded at each law step
    qd: np.ndarray  # (n, 2) the velocity estimate the law used
    qd_true: np.ndarray  # (n, 2) the plant's velocity at that sample
    stalls: int
    corrected: int  # samples whose gap the arrival clock made longer than the counter


def _stall_lengths(rng: random.Random) -> int:
    total = sum(n for _, n in STALL_EXTRA_PERIODS)
    pick = rng.random() * total
    for extra, n in STALL_EXTRA_PERIODS:
        pick -= n
        if pick < 0:
            return extra
    return STALL_EXTRA_PERIODS[-1][0]


def simulate_timing(ctrl: ControllerConfig, plant_cfg: PlantConfig, duration: float,
                    timing: RealtimeTiming, use_arrival_clock: bool,
                    latency_aware: bool = False,
                    observe_before_enable: bool = True) -> TimingResult:
    """``latency_aware``: tell the controller core each torque's latency (the node does).
    ``observe_before_enable``: the velocity estimate tracks the frames of the free start (the
    node does); False: it starts at zero velocity on the first ACTIVE sample (as before)."""
    codec = load_codec(ctrl.dbc or None)
    cpr = codec.encoder_counts_per_rev("ENCODER_FEEDBACK", "Encoder_Joint1")
    core = ControllerCore.of(ctrl, cpr)
    core.follows_free_arm = observe_before_enable
    plant = Plant(plant_cfg, cpr)
    wire = TorqueWire(codec)
    period_ns = round(ctrl.period * 1e9)
    # the counter alone (as before the arrival clock), or with the frames' arrival times
    samples = SampleMaker(Sampling(period_ns, lockstep=not use_arrival_clock), COUNTER_RANGE)
    rng = random.Random(timing.seed)  # events: the same whatever the controller does
    jitter = random.Random(timing.seed + 1)
    sub_dt = plant_cfg.period / plant_cfg.substeps
    latency = timing.latency_substeps * sub_dt if latency_aware else 0.0
    held = (0.0, 0.0)
    rows: list[tuple[float, ...]] = []
    stall_left = stalls = 0
    fb = JointFeedback()
    fb.counter = -1  # frames sent: the alive counter
    active = False
    free = timing.free_run_periods
    for n in range(free + round(duration * ctrl.rate_hz)):
        pending: tuple[float, float] | None = None
        if stall_left == 0 and n > 0 and rng.random() < timing.stalls_per_s * ctrl.period:
            stall_left = _stall_lengths(rng)
            stalls += 1
        if stall_left > 0:
            stall_left -= 1  # no frame this tick: the counter does not advance
        elif n > 0 and rng.random() < timing.unused_rate:
            fb.counter += 1  # sent, superseded before it was read
        else:
            fb.counter += 1
            if n >= free and not active:  # the node's activation: the first ACTIVE frame
                active = True
                if not observe_before_enable:
                    samples.restart()  # the estimate and the arrival grid start afresh
                core.start()
            fb.counts1, fb.counts2 = plant.encoder_counts()
            if use_arrival_clock:
                fb.arrival_ns = n * period_ns + jitter.randrange(timing.jitter_ns)
            s = samples.sample(fb)
            if not active:  # READY: enable off, zero torque
                if observe_before_enable:
                    core.step(s, False, latency)
                pending = (0.0, 0.0)
            else:
                tau = core.step(s, True, latency)
                pending = wire.round_trip(tau[0], tau[1])
                rows.append((core.ref_time, core.q[0], core.q[1], core.ref[0], core.ref[1],
                             *pending, core.qd[0], core.qd[1], plant.x[2], plant.x[3]))
        for sub in range(plant_cfg.substeps):
            if pending is not None and sub == timing.latency_substeps:
                held = pending
            plant.substep(held[0], held[1], sub_dt)
        plant.finish_period()
    a = np.array(rows)
    return TimingResult(a[:, 0], a[:, 1:3], a[:, 3:5], a[:, 5:7], a[:, 7:9], a[:, 9:11], stalls,
                        samples.clock.corrected)
