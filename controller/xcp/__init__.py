"""An XCP-on-CAN slave for the controller (ASAM MCD-1 XCP 1.x): measure and calibrate it.

``protocol``: the command and error codes, packet layouts (pure); ``memory``: the parameter
and measurement tables, the address map and the two calibration pages; ``daq``: dynamic DAQ
lists; ``slave``: the command processor (no I/O, no clock of its own); ``link``: the node's
side (frames in and out, changes applied at the cycle boundary, the change log); ``a2l``:
the A2L generated from the same tables.
"""

from __future__ import annotations

from typing import Any, Protocol


class CycleHook(Protocol):
    """What the node calls (``controller.xcp.link.XcpLink``): typed here, so the node needs
    no import of the link (which knows the node)."""

    def cycle(self) -> None: ...  # in the cycle, after the torque frame: sample only
    def after(self) -> None: ...  # real time, the idle part: send, answer, apply
    def idle(self) -> None: ...  # lockstep, around the waits: the same
    def close(self) -> None: ...
    def summary(self) -> dict[str, Any]: ...
