"""The control laws: their steps (``steps``), a registry by name and wire ID, their params.

Each law is a pure step over a preallocated workspace (``controller.core.Workspace``): it
reads the measured state and the reference and writes torques (clamped to the actuator
limits), s, s', kfuzz and monitors into the workspace; no I/O, clock, logging or
allocation.  The steps are plain functions in one module, the node's and (compiled) the
batch simulator's alike.
"""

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
           "by_wire_id", "make_law", "registry", "wire_id"]
