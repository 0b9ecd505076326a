"""Every control law by name, with the ID it has on the wire (the DBC's Law value tables).

A law is its step, one plain function of ``steps`` (``steps.pd_step``, ``steps.pid_step``),
and its ``LawForm``, which the step reads as flags of its gains (``Gains``).  The node calls
the step bound to the law's gains and nominal model (``Law``); the batch simulator compiles
the same functions and derives its laws from this list (``uwarm_hil.simulation.batch.records``).

Adding a law: its step (or a form of an existing step) in ``steps``, one entry below,
its wire ID in ``uwarm_common.law_ids`` (this module refuses a law without one) and the
matching VAL_ entries in the DBC (the wire side, ``protocol.check_law_tables``, refuses to
run when they differ).  Nothing here loads the codec.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any, Protocol

from controller.laws.gains import Gains
from controller.laws.params import LawParams
from controller.laws.steps import pd_step, pid_step
from uwarm_common.arm_model import ArmParams
from uwarm_common.config import ConfigError
from uwarm_common.law_ids import LAW_WIRE_IDS

# step(ws, q1, q2, qd1, qd2, ref, dt) -> ws.tau; ws: the core's Workspace (controller.core)
Step = Callable[[Any, float, float, float, float, list[float], float], list[float]]


class ControlLaw(Protocol):
    name: str
    params: LawParams
    nominal: ArmParams
    step: Step


@dataclass(frozen=True)
class LawForm:
    """What a law computes: ``surface`` "pd" (s = e' + lam e) or "pid" (+ lam2 int e,
    integrated while the joint does not saturate); ``switch`` "sign", "exp"
    (exp(-alpha/|s|) sign s) or "sat" (sat(s / phi)); ``gain`` "smc" (tau_eq + K sw),
    "fuzzy" (tau_eq + N1 kf sw + N2 kf s with kf from Table 2) or "constant" (the same with
    kf = kfuzz_fixed)."""

    surface: str
    switch: str
    gain: str


@dataclass(frozen=True)
class LawEntry:
    name: str
    wire_id: int  # value of CtrlStatus_Law / OpCmd_Law (uwarm_common.law_ids)
    step: Callable[..., Any]  # step(gains, coefficients, ws, q1, q2, qd1, qd2, ref, dt)
    form: LawForm
    summary: str

    def build(self, params: LawParams, nominal: ArmParams) -> Law:
        return Law(self, params, nominal)


class Law:
    """A registered law with its gains and nominal model bound: ``step(ws, q1, q2, qd1, qd2,
    ref, dt) -> ws.tau`` is the law's step function itself (a partial: no frame between)."""

    step: Step

    def __init__(self, entry: LawEntry, params: LawParams, nominal: ArmParams) -> None:
        self.name = entry.name
        self.params = params
        self.nominal = nominal
        self.gains = Gains(params, entry.form.switch, entry.form.gain)
        self.step = partial(entry.step, self.gains, nominal.coefficients)


def _entry(name: str, form: LawForm, summary: str) -> LawEntry:
    if name not in LAW_WIRE_IDS:
        raise ConfigError(f"law {name!r} has no wire ID in uwarm_common.law_ids")
    step = {"pd": pd_step, "pid": pid_step}[form.surface]
    return LawEntry(name, LAW_WIRE_IDS[name], step, form, summary)


def _entries() -> tuple[LawEntry, ...]:
    return (
        _entry("smc", LawForm("pd", "sign", "smc"),
               "conventional SMC: s = e' + lam e, K sign(s)"),
        _entry("sm_pidfc_sign", LawForm("pid", "sign", "fuzzy"),
               "SM-PIDFC, PID surface, fuzzy k1 sign(s) + k2 s"),
        _entry("sm_pidfc_exp", LawForm("pid", "exp", "fuzzy"),
               "SM-PIDFC with the exp(-alpha/|s|) sign(s) switch (the paper's)"),
        _entry("smc_boundary", LawForm("pd", "sat", "smc"),
               "boundary-layer SMC: s = e' + lam e, K sat(s / phi)"),
        _entry("sm_pidfc_fixed", LawForm("pid", "exp", "constant"),
               "SM-PIDFC exp switch with kfuzz held at kfuzz_fixed (no fuzzy tuner)"),
    )


REGISTRY: dict[str, LawEntry] = {}


def registry() -> dict[str, LawEntry]:
    if not REGISTRY:
        entries = {e.name: e for e in _entries()}
        if list(entries) != list(LAW_WIRE_IDS):
            raise ConfigError(f"the laws {list(entries)} are not those of uwarm_common.law_ids "
                              f"{list(LAW_WIRE_IDS)}")
        REGISTRY.update(entries)
    return REGISTRY


def make_law(params: LawParams, nominal: ArmParams) -> ControlLaw:
    return registry()[params.law].build(params, nominal)


def wire_id(name: str) -> int:
    return registry()[name].wire_id


def by_wire_id(value: int) -> LawEntry | None:
    for entry in registry().values():
        if entry.wire_id == value:
            return entry
    return None
