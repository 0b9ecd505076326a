"""The control laws: one module each, a registry by name and wire ID, shared pieces.

Each law is a pure step over a preallocated workspace: it reads the measured state and the
reference and writes torques (clamped to the actuator limits), s, s', kfuzz and monitors
into the workspace; no I/O, clock, logging or allocation.  The steps are plain functions,
the node's and (compiled) the batch simulator's alike.
"""

from controller.laws.common import Workspace
from controller.laws.params import LawParams
from controller.laws.registry import (
    REGISTRY,
    ControlLaw,
    Law,
    LawEntry,
    LawForm,
    by_wire_id,
    make_law,
    registry,
    wire_id,
)

LawName = str
LAWS: tuple[str, ...] = tuple(registry())

__all__ = ["LAWS", "REGISTRY", "ControlLaw", "Law", "LawEntry", "LawForm", "LawName", "LawParams",
           "Workspace", "by_wire_id", "make_law", "registry", "wire_id"]
