"""The plant node's lockstep face for the runner: poll -> advance one period -> reply."""

from __future__ import annotations

from typing import Protocol

from uwarm_common.runner import CycleTimes


class LockstepIO(Protocol):
    def begin(self) -> None: ...
    def poll(self, timeout: float) -> bool: ...
    def reply(self) -> None: ...


class LockstepNode(Protocol):
    @property
    def io(self) -> LockstepIO: ...
    def lockstep_update(self, now: int) -> None: ...
    def lockstep_record(self) -> None: ...
    def finished(self) -> bool: ...


class LockstepFace:
    def __init__(self, node: LockstepNode) -> None:
        self.node = node

    def begin(self) -> None:
        self.node.io.begin()

    def poll(self, timeout: float) -> bool:
        return self.node.io.poll(timeout)

    def update(self, now: int) -> None:
        self.node.lockstep_update(now)

    def write(self, now: int) -> None:
        self.node.io.reply()

    def record(self, times: CycleTimes) -> None:
        self.node.lockstep_record()

    def finished(self) -> bool:
        return self.node.finished()
