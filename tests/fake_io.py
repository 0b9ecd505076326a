"""A scripted ControllerIO (controller.contract): the node's unit tests feed it samples and
operator commands and read back the Outputs the node wrote, with no bus and no codec."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from controller.contract import Command, Inputs, Outputs, SampleMaker, Sampling
from uwarm_common.codec import load_codec
from uwarm_common.protocol import FaultReason
from uwarm_common.streams import ControllerStatus, JointFeedback

CODEC = load_codec()
COUNTS_PER_REV = CODEC.encoder_counts_per_rev("ENCODER_FEEDBACK", "Encoder_Joint1")
COUNTER_MODULUS = CODEC["ENCODER_FEEDBACK"].counter_modulus


class ScriptedIO:
    counts_per_rev = COUNTS_PER_REV
    phase_lockable = True

    def __init__(self, period_ns: int = 1_000_000, lockstep: bool = False,
                 stale_after: int = 3, command_latency_us: float = 0.0) -> None:
        self.sampler = SampleMaker(Sampling(period_ns, lockstep, stale_after,
                                            command_latency_us), COUNTER_MODULUS)
        self._feedback: JointFeedback | None = None
        self._commands: list[Command] = []
        self._verdict = FaultReason.NONE
        self.ready = True
        self.written: list[Outputs] = []
        self.published = 0
        self.closed = False

    # ------------------------------------------------------------------ the script
    def feed(self, counts1: float, counts2: float, counter: int, arrival_ns: int,
             watchdog: bool = False, fault: bool = False, lagging: bool = False) -> None:
        """A feedback frame that arrived before the next read."""
        fb = JointFeedback()
        fb.counts1, fb.counts2, fb.counter, fb.arrival_ns = counts1, counts2, counter, \
            arrival_ns
        fb.watchdog_tripped, fb.plant_fault, fb.lagging = watchdog, fault, lagging
        self._feedback = fb

    def command(self, command: int, law: int = 0, refusal: int = 0) -> None:
        self._commands.append(Command(int(command), law, refusal))

    def verdict(self, reason: FaultReason) -> None:
        self._verdict = reason

    # ------------------------------------------------------------------ the contract
    def configure(self, keep_alive: Callable[[], bool]) -> None:
        pass

    def activate(self) -> None:
        pass

    def read(self, now: int) -> Inputs:
        return self._take(counted=True)

    def poll(self, timeout: float) -> Inputs:
        return self._take(counted=False)

    def _take(self, counted: bool) -> Inputs:
        sample = None
        if self._feedback is not None:
            sample = self.sampler.sample(self._feedback)
            self._feedback = None
        elif counted:
            self.sampler.nothing()
        inputs = Inputs(sample, tuple(self._commands), self._verdict, self.ready, 0)
        self._commands.clear()
        self._verdict = FaultReason.NONE
        return inputs

    def write(self, now: int, out: Outputs) -> None:
        self.written.append(out)

    def publish(self, status: ControllerStatus, refusal: int) -> None:
        self.published += 1

    def rehearse(self) -> None:
        pass  # nothing to warm

    def idle(self, now: int) -> int:
        return 0

    def deactivate(self) -> None:
        self.written.append(Outputs(0.0, 0.0, False, False, None, 0))

    def close(self) -> None:
        self.closed = True

    def summary(self) -> dict[str, Any]:
        return {"profile": "scripted", "secured_fd": False, "frames": {},
                "clock_corrected": self.sampler.clock.corrected}
