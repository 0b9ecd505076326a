"""The controller node outside its cycle: bring-up and the lockstep wait.

- ``bring_up``: the I/O's ``configure`` (CiA 402: boot, SDO set-up, NMT start);
- ``lockstep_wait``: between two lockstep cycles, one frame; a fresh feedback sample makes
  a cycle due, anything else (commands, verdicts, the time spent waiting for the plant)
  the supervisor judges at once (``Supervisor.between``), so an e-stop never waits for the
  next feedback;
- ``IdleStatus``: the status frame while no cycle sends it.

The shutdown (zero torque with enable off, whatever ended the run) is the node's own
``shutdown_output``.
"""

from __future__ import annotations

from collections.abc import Callable

from controller.cia402_hardware import DriveSetupError
from controller.contract import ControllerIO, Inputs
from controller.supervisor import Decision, Supervisor

IDLE_STATUS_NS = 10_000_000
# Lockstep: one poll counts at most its own timeout plus this slack as time waited for the
# plant (the supervisor's FEEDBACK_STALE rule): a stalled machine (a loaded host, an
# emulator, 13 s measured) freezes both nodes alike and is no silence of the plant.
LOCKSTEP_POLL_SLACK_NS = 100_000_000


class IdleStatus:
    """The status frame while no cycle sends it (set-up, lockstep idle): at most every
    IDLE_STATUS_NS, so the operator sees we are alive."""

    def __init__(self, send: Callable[[], None]) -> None:
        self.send = send
        self.last_ns = 0

    def due(self, now: int) -> None:
        if now - self.last_ns > IDLE_STATUS_NS:
            self.last_ns = now
            self.send()


def bring_up(io: ControllerIO, keep_alive: Callable[[], bool]) -> str:
    """The I/O's bring-up (CiA 402: boot, SDO set-up, NMT start); why it failed, or ''."""
    try:
        io.configure(keep_alive)
    except DriveSetupError as exc:
        return str(exc)
    return ""


def lockstep_wait(io: ControllerIO, sup: Supervisor, clock: Callable[[], int],
                  timeout: float) -> tuple[Inputs, Decision | None, int]:
    """One frame, waiting up to ``timeout``: its Inputs, and unless they carry a sample
    (a cycle is due) the supervisor's decision on them; and the time after the wait."""
    before = clock()
    inputs = io.poll(timeout)
    now = clock()
    if inputs.sample is not None:
        return inputs, None, now
    waited = min(now - before, int(timeout * 1e9) + LOCKSTEP_POLL_SLACK_NS)
    return inputs, sup.between(now, inputs, waited), now
