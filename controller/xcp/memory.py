"""The slave's memory: calibration pages over the controller's parameters, a measurement
block over its signals, and read-only blocks (the A2L, identification strings).

One table each (``CHARACTERISTICS``, ``MEASUREMENTS``) gives names, units, limits and
offsets; the A2L is generated from the same tables, so an address cannot differ between the
two.  Every value is FLOAT32 (a 2-joint parameter is two of them, 8 bytes): one element fits
one DOWNLOAD on CAN, both joints one block-mode transfer.

Segment 0 has two pages: page 0, the working page (RAM), and page 1, the reference page
(read-only), holding the start-up values.  A float32 cannot hold most start-up values
exactly (alpha 0.02), so an element whose bytes equal the reference page's runs with the
configured float64 value; only a changed element runs with the float32 it was given.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterator
from dataclasses import dataclass, replace
from typing import NamedTuple

from controller.config import ControllerConfig
from controller.laws import LawParams

CAL_BASE = 0x0001_0000  # segment 0 (both pages at the same addresses)
MEAS_BASE = 0x0002_0000  # measurement block, read-only
ID_BASE = 0x0100_0000  # GET_ID's identification, uploaded from here (read-only)
F32 = struct.Struct("<f")


@dataclass(frozen=True)
class Characteristic:
    name: str  # A2L name
    path: str  # where in ControllerConfig ("law.n1", "law.fuzzy.s_scale")
    count: int  # 1, or 2 (per joint)
    unit: str
    lower: float  # calibration limits: a write outside them is refused
    upper: float
    live_safe: bool  # may change while ACTIVE
    description: str
    offset: int = 0  # from CAL_BASE, assigned by ``layout``

    @property
    def address(self) -> int:
        return CAL_BASE + self.offset

    @property
    def size(self) -> int:
        return 4 * self.count


# Limits: within what a tuning of this arm could want (tau_max is 50 N m), far inside the
# law's own BOUNDS; a configured start-up value outside them widens them to include it.
_CHARACTERISTICS = (
    Characteristic("lambda", "law.lam", 2, "1/s", 0.1, 100.0, False,
                   "sliding surface slope lambda (lambda1 of SM-PIDFC)"),
    Characteristic("N1", "law.n1", 2, "N m", 0.0, 50.0, True,
                   "SM-PIDFC switching gain at kfuzz = 1"),
    Characteristic("N2", "law.n2", 2, "N m s/rad", 0.0, 100.0, True,
                   "SM-PIDFC linear gain at kfuzz = 1"),
    Characteristic("K_smc", "law.smc_gain", 2, "N m", 0.0, 50.0, True,
                   "switching gain K of the conventional and boundary-layer SMC"),
    Characteristic("alpha", "law.alpha", 1, "rad/s", 0.0, 1.0, True,
                   "exp(-alpha/|s|) switch boundary"),
    Characteristic("phi", "law.phi", 1, "rad/s", 0.001, 1.0, True,
                   "boundary-layer width of sat(s/phi)"),
    Characteristic("kfuzz_fixed", "law.kfuzz_fixed", 1, "-", 0.0, 1.0, True,
                   "sm_pidfc_fixed: the constant kfuzz"),
    Characteristic("fuzzy_s_scale", "law.fuzzy.s_scale", 1, "rad/s", 0.01, 10.0, True,
                   "fuzzy input scaling of s"),
    Characteristic("fuzzy_sdot_scale", "law.fuzzy.sdot_scale", 1, "rad/s^2", 0.1, 100.0, True,
                   "fuzzy input scaling of s'"),
    Characteristic("observer_bandwidth", "velocity_bandwidth_hz", 1, "Hz", 1.0, 200.0, False,
                   "velocity observer bandwidth"),
)


class Measurement(NamedTuple):
    name: str
    kind: str  # A2L datatype: FLOAT32_IEEE, ULONG, UBYTE
    unit: str
    lower: float
    upper: float
    description: str


# The measurement block's layout: one struct, filled once per refresh
MEASUREMENT_LAYOUT = struct.Struct("<IB3x15f")
def _per_joint(name: str, unit: str, lower: float, upper: float, what: str
               ) -> tuple[Measurement, Measurement]:
    """A signal of both joints: ``name`` with {j} for the joint's number."""
    m1, m2 = (Measurement(name.format(j=j), "FLOAT32_IEEE", unit, lower, upper,
                          f"joint {j} {what}") for j in (1, 2))
    return m1, m2


MEASUREMENTS = (
    Measurement("cycle", "ULONG", "-", 0, 4294967295, "controller cycle index"),
    Measurement("state", "UBYTE", "-", 0, 255, "supervisor state (protocol.State)"),
    *_per_joint("q{j}", "rad", -100, 100, "angle"),
    *_per_joint("qd{j}", "rad/s", -1000, 1000, "velocity estimate"),
    *_per_joint("q{j}_ref", "rad", -100, 100, "reference angle"),
    *_per_joint("e{j}", "rad", -100, 100, "tracking error"),
    *_per_joint("s{j}", "rad/s", -1000, 1000, "sliding surface"),
    *_per_joint("kfuzz{j}", "-", 0, 1, "fuzzy gain"),
    *_per_joint("tau{j}", "N m", -1000, 1000, "torque command"),
    Measurement("lateness_us", "FLOAT32_IEEE", "us", -1e6, 1e6, "wake-up lateness"),
)
_SIZES = {"ULONG": 4, "UBYTE": 1, "FLOAT32_IEEE": 4}


def measurement_offsets() -> dict[str, int]:
    """Each measurement's offset in the block, from the struct's layout (pad after state)."""
    offsets, at = {}, 0
    for m in MEASUREMENTS:
        offsets[m.name] = at
        at += _SIZES[m.kind] + (3 if m.name == "state" else 0)
    assert at == MEASUREMENT_LAYOUT.size
    return offsets


MEAS_OFFSETS = measurement_offsets()


def measurement_address(name: str) -> int:
    return MEAS_BASE + MEAS_OFFSETS[name]


def measurement_size(name: str) -> int:
    return next(_SIZES[m.kind] for m in MEASUREMENTS if m.name == name)


def read_path(cfg: ControllerConfig, path: str) -> tuple[float, ...]:
    obj: object = cfg
    for part in path.split("."):
        obj = getattr(obj, part)
    return tuple(obj) if isinstance(obj, tuple) else (float(obj),)  # type: ignore[arg-type]


def layout(cfg: ControllerConfig) -> tuple[Characteristic, ...]:
    """The characteristics with offsets, limits widened to hold the start-up values."""
    out, at = [], 0
    for c in _CHARACTERISTICS:
        values = read_path(cfg, c.path)
        out.append(replace(c, offset=at, lower=min(c.lower, *values),
                           upper=max(c.upper, *values)))
        at += c.size
    return tuple(out)


class Change(NamedTuple):
    name: str  # "N1[0]"
    old: float
    new: float


class CalibrationPages:
    """The two pages of segment 0 and what a page means as controller parameters."""

    def __init__(self, cfg: ControllerConfig) -> None:
        self.cfg = cfg
        self.table = layout(cfg)
        size = sum(c.size for c in self.table)
        self.reference = bytearray(size)  # page 1; never written after this
        for c in self.table:
            for i, v in enumerate(read_path(cfg, c.path)):
                F32.pack_into(self.reference, c.offset + 4 * i, v)
        self.working = bytearray(self.reference)  # page 0
        self.candidate = bytearray(size)  # a write's scratch copy, preallocated

    @property
    def size(self) -> int:
        return len(self.reference)

    def page(self, number: int) -> bytearray:
        return self.working if number == 0 else self.reference

    def touched(self, offset: int, length: int) -> Iterator[Characteristic]:
        for c in self.table:
            if offset < c.offset + c.size and c.offset < offset + length:
                yield c

    def values(self, page: bytes | bytearray, c: Characteristic) -> tuple[float, ...]:
        """What the controller runs with for ``c`` on ``page`` (float64 where unchanged)."""
        start = read_path(self.cfg, c.path)
        out = []
        for i in range(c.count):
            at = c.offset + 4 * i
            if page[at:at + 4] == self.reference[at:at + 4]:
                out.append(start[i])
            else:
                out.append(float(F32.unpack_from(page, at)[0]))
        return tuple(out)

    def out_of_limits(self, page: bytes | bytearray, offset: int, length: int) -> str:
        """Why the bytes [offset, offset+length) of ``page`` are refused ("" if not)."""
        for c in self.touched(offset, length):
            for i, v in enumerate(self.values(page, c)):
                if not (math.isfinite(v) and c.lower <= v <= c.upper):
                    return (f"{c.name}[{i}] = {v:g} outside {c.lower:g}..{c.upper:g} "
                            f"{c.unit}")
        return ""

    def changes(self, old: bytes | bytearray, new: bytes | bytearray) -> list[tuple[
            Characteristic, Change]]:
        out = []
        for c in self.table:
            a, b = self.values(old, c), self.values(new, c)
            for i in range(c.count):
                if a[i] != b[i]:
                    suffix = f"[{i}]" if c.count > 1 else ""
                    out.append((c, Change(c.name + suffix, a[i], b[i])))
        return out

    def config(self, page: bytes | bytearray) -> ControllerConfig:
        """The controller configuration ``page`` stands for (validated by its dataclasses:
        ConfigError / ValueError when it is not a valid one)."""
        law: LawParams = self.cfg.law
        fuzzy = law.fuzzy
        law_changes: dict[str, object] = {}
        fuzzy_changes: dict[str, float] = {}
        top: dict[str, float] = {}
        for c in self.table:
            v = self.values(page, c)
            parts = c.path.split(".")
            if parts[0] == "law" and len(parts) == 3:
                fuzzy_changes[parts[2]] = v[0]
            elif parts[0] == "law":
                law_changes[parts[1]] = v if c.count > 1 else v[0]
            else:
                top[parts[0]] = v[0]
        law_changes["fuzzy"] = replace(fuzzy, **fuzzy_changes)
        return replace(self.cfg, law=replace(law, **law_changes), **top)  # type: ignore[arg-type]
