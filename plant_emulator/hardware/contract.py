"""The plant node's view of its I/O (one implementation per bus profile: ``dbc.DbcPlantIO``,
``cia402.Cia402PlantIO``).  The node is wiring over it: read -> step the arm -> write ->
record; what a frame means, the drives' state and the profile's lockstep rule live behind it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

from plant_emulator.logs import PlantLogs
from plant_emulator.stepping import ArmClock


class PlantIO(Protocol):
    counts_per_rev: int  # the encoders' resolution, as the bus profile declares it
    stall_at_wake: bool  # a stall of the emulator is caught up at the wake, before the read
    spin_every_substep: bool  # the runner spins before every substep (else every period's)

    def attach(self, arm: ArmClock, logs: PlantLogs) -> None: ...
    def torques(self) -> Sequence[float]: ...  # what the arm feels now [N m]
    def drives_enabled(self) -> bool: ...
    def watchdog_tripped(self) -> bool: ...
    def start(self, lockstep: bool) -> None: ...  # right before the first period
    def stop(self) -> None: ...

    # real time: one substep per call
    def read(self, now: int, first_substep: bool, stalled_ns: int) -> int: ...  # rejected
    def update(self, now: int) -> None: ...
    def write(self, now: int) -> bool: ...  # True: this substep reported a period: record it
    def skipped(self, substeps: int, substep_ns: int) -> None: ...

    # lockstep: one period per call
    def begin(self) -> None: ...
    def poll(self, timeout: float) -> bool: ...  # a period is due
    def step_due(self) -> bool: ...  # the arm advances this period
    def reply(self) -> None: ...  # the state of the period just stepped goes out

    def summary(self, common: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any],
                                                       dict[str, Any]]:
        """(keys right after ``role``, the profile's body with ``common`` placed in it, the
        config's extra keys)."""
        ...
