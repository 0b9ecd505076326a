"""How the arm's time follows the node's: RK4 substeps between deadlines (real time), whole
periods (lockstep), the substeps a stall of the emulator itself missed (caught up, or frozen
and counted: ``lag.LagRecord``), and divergence as a stop (``error``)."""

from __future__ import annotations

from collections.abc import Callable, Sequence

from plant_emulator.lag import FrameGaps, LagRecord
from plant_emulator.physics.arm import Plant


class ArmClock:
    def __init__(self, plant: Plant, lag_freeze_ms: float, clock: Callable[[], int]) -> None:
        self.plant = plant
        p = plant.config
        self.substeps = p.substeps
        self.sub_dt = p.period / p.substeps
        self.clock = clock
        self.sub_index = 0  # next substep to integrate
        self.skipped_periods = 0  # periods integrated late (caught up with the held torque)
        self.lag = LagRecord()  # whole periods the emulator could not simulate (it stalled)
        self.gaps = FrameGaps(round(1e9 * p.period))  # frames a caught-up stall made late
        self.freeze_periods = max(1, round(lag_freeze_ms * 1e-3 * p.rate_hz))
        self.error = ""  # the state diverged: why (the node stops)
        self._handled_substeps = 0  # dealt with at the wake already (``own_stall``)

    def substep(self, tau: Sequence[float]) -> bool:
        """One RK4 substep with the torques held; False once the state diverged."""
        self.plant.substep(tau[0], tau[1], self.sub_dt)
        self.sub_index += 1
        if self.sub_index % self.substeps == 0:
            try:
                self.plant.finish_period()
            except FloatingPointError as exc:
                self.error = str(exc)
                return False
        return True

    def advance(self, tau: Sequence[float]) -> bool:
        """Lockstep: one whole period with the torques held; False once diverged."""
        try:
            self.plant.advance(tau[0], tau[1])
        except FloatingPointError as exc:
            self.error = str(exc)
            return False
        return True

    def own_stall(self, late: int, period: int, tau: Callable[[], Sequence[float]]) -> int:
        """At the wake, before the bus is read: how long the emulator itself did not run
        (``late`` ns past this deadline).  The missed substeps are dealt with *now*, with the
        torque that was held through them: a stall of ``lag_freeze_ms`` or more frozen and
        flagged, a shorter one integrated, so the state this cycle reports is the state at
        this instant (reported first and integrated after, a miss of N periods reached the
        master as N periods of motion in one step: a kick).  The runner's ``skipped`` (after
        write) then deals only with the rest."""
        if late < period:
            return 0
        substeps = late // period
        self.catch_up(substeps, tau)
        self._handled_substeps += substeps
        return late

    def catch_up(self, substeps: int, tau: Callable[[], Sequence[float]]) -> bool:
        """Substeps whose deadlines passed.  A short miss: integrated with the torque held
        (the arm's time stays locked to the wall clock, as a drive holds its torque).
        ``lag_freeze_ms`` or more: whole periods not simulated — the emulator stalled (the
        host, a signal), not the arm, and integrating them open-loop would move the arm
        while nobody could see it.  Counted in ``realtime_kept``; the next frame says so."""
        whole = substeps // self.substeps
        if whole < self.freeze_periods:
            whole = 0  # a short miss: caught up, the feedback's arrival times tell it
        if whole:
            self.lag.lost(whole, self.clock(), self.plant.t)  # the wall grid moves on
            self.sub_index += whole * self.substeps
        ok = True
        for _ in range(substeps - whole * self.substeps):
            if self.sub_index % self.substeps == 0:
                self.skipped_periods += 1
            ok = self.substep(tau()) and ok
        return ok

    def catch_up_rest(self, substeps: int, tau: Callable[[], Sequence[float]]) -> bool:
        """The runner's count of missed substeps, less those ``own_stall`` dealt with."""
        handled = min(substeps, self._handled_substeps)
        self._handled_substeps = 0
        return self.catch_up(substeps - handled, tau)

    def realtime_kept(self) -> dict[str, object]:
        return self.lag.summary(self.plant.t, self.plant.config.period) | {
            "late_frames": self.gaps.summary(self.lag.origin_ns)}
