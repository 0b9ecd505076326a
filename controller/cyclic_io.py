"""The contract's cycle, written once for both profiles' I/O (``controller.contract``).

A profile class brings the frame-level pieces (``drain``, ``read_one``, ``write_torque``,
``write_challenge``, ``write_status``, ``start``, ``discard_backlog``, ``frames_summary``)
and the state they fill (``feedback``/``fresh``, ``operator``, ``verdict``, ``ready``); this
mixin turns them into values: ``read`` and ``poll`` hand over an ``Inputs`` and forget
what they handed over, ``write`` takes an ``Outputs``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from controller.contract import Inputs, OperatorQueue, Outputs, SampleMaker
from uwarm_common.frames import ControllerStatus, JointFeedback
from uwarm_common.port import BusPort
from uwarm_common.protocol import FaultReason

RESYNC_EVERY = 1000  # idle calls between two re-measures of the wall/monotonic offset
_NO_FAULT = FaultReason.NONE  # a module name: an enum member's lookup costs ~0.5 us here


class CyclicIO:
    """Mixin: the profile class sets these attributes in its constructor."""

    port: BusPort
    feedback: JointFeedback
    fresh: bool  # a feedback sample completed since the last read
    operator: OperatorQueue
    verdict: FaultReason
    ready: bool
    fault_stop: bool  # the last Outputs said stop (CiA 402: quick stop instead of enable off)
    sampler: SampleMaker
    lockstep: bool

    # ------------------------------------------------------------------ frame level
    # (the profile's own; each raises here so that a missing one is no silent no-op)
    def drain(self, now: int) -> int:
        raise NotImplementedError

    def read_one(self, timeout: float) -> bool:
        raise NotImplementedError

    def write_torque(self, tau1: float, tau2: float, enable: bool) -> None:
        raise NotImplementedError

    def write_challenge(self, refusal: int) -> None:
        raise NotImplementedError

    def write_status(self, st: ControllerStatus, refusal: int) -> None:
        raise NotImplementedError

    def start(self, keep_alive: Callable[[], bool]) -> None:
        raise NotImplementedError

    def discard_backlog(self) -> None:
        raise NotImplementedError

    def rehearse(self) -> None:
        """Warm the I/O's hot path before a deadline, changing nothing (default: nothing)."""

    def frames_summary(self) -> dict[str, Any]:
        raise NotImplementedError

    # ------------------------------------------------------------------ the contract
    def configure(self, keep_alive: Callable[[], bool]) -> None:
        self.start(keep_alive)

    def activate(self) -> None:
        self.discard_backlog()

    def read(self, now: int) -> Inputs:
        return self._take(self.drain(now), True)

    def poll(self, timeout: float) -> Inputs:
        self.fresh = False
        self.read_one(timeout)
        return self._take(0, False)

    def _take(self, rejected: int, counted: bool) -> Inputs:
        """What arrived, as values; the I/O keeps nothing of it for the next cycle."""
        sample = None
        if self.fresh:
            self.fresh = False
            sample = self.sampler.sample(self.feedback)
        elif counted:
            self.sampler.nothing()
        verdict, self.verdict = self.verdict, _NO_FAULT
        return Inputs(sample, self.operator.take(), verdict, self.ready, rejected)

    def write(self, now: int, out: Outputs) -> None:
        self.fault_stop = out.stop
        if self.lockstep:
            # the plant steps only on our answer: if a storm made it lose our epoch it must
            # get it back at once, not at the next status period
            self.write_challenge(out.refusal)
        self.write_torque(out.tau1, out.tau2, out.enable)
        if out.status is not None:
            if self.lockstep:
                self.write_status(out.status, out.refusal)
            else:
                # real time: sent by ``idle`` right after the cycle (the runner's ``after``),
                # off its critical path: the deadline is for the torque frame, and the five
                # status frames took ~130 us of every tenth cycle
                self._pending_status = (out.status, out.refusal)

    def publish(self, status: ControllerStatus, refusal: int) -> None:
        self._flush_status()  # in order: a cycle's status not yet sent goes first
        self.write_status(status, refusal)

    def idle(self, now: int) -> int:
        self._flush_status()
        rejected = self.drain(now)
        if self._idles % RESYNC_EVERY == 0:
            self.port.resync_clock()
        self._idles += 1
        return rejected

    _idles = 0
    _pending_status: tuple[ControllerStatus, int] | None = None

    def _flush_status(self) -> None:
        pending = self._pending_status
        if pending is not None:
            self._pending_status = None
            self.write_status(*pending)

    def deactivate(self) -> None:
        self._flush_status()  # a cycle's status not yet sent goes before the zero torques
        for _ in range(3):  # a lost frame must not leave the drives on
            self.write_torque(0.0, 0.0, False)

    def summary(self) -> dict[str, Any]:
        frames = self.frames_summary()
        return {"profile": frames.get("profile", "dbc"),
                "secured_fd": bool(getattr(self, "secured", False)),
                "frames": frames, "clock_corrected": self.sampler.clock.corrected}
