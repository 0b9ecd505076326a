"""Every control law by name, with the ID it has on the wire (the DBC's Law value tables).

Adding a law: one module with a class that has ``name``, ``params``, ``nominal`` and
``step(ws, q1, q2, qd1, qd2, ref, dt) -> ws.tau``, one entry here, its wire ID in
``uwarm_common.law_ids`` (this module refuses a law without one) and the matching VAL_
entries in the DBC (the wire side, ``protocol.check_law_tables``, refuses to run when they
differ).  Nothing here loads the codec.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from controller.laws import sm_pidfc, sm_pidfc_fixed, smc
from controller.laws.params import LawParams
from controller.laws.workspace import Workspace
from uwarm_common.arm_model import ArmParams
from uwarm_common.config import ConfigError
from uwarm_common.law_ids import LAW_WIRE_IDS


class ControlLaw(Protocol):
    name: str
    params: LawParams
    nominal: ArmParams

    def step(self, ws: Workspace, q1: float, q2: float, qd1: float, qd2: float,
             ref: list[float], dt: float) -> list[float]: ...


@dataclass(frozen=True)
class LawForm:
    """What a law computes, for code that computes it another way (the batch simulator
    derives its laws from these, never from their names).

    ``surface``: "pd" (s = e' + lam e) or "pid" (+ lam2 int e, integrated while the joint
    does not saturate); ``switch``: "sign", "exp" (exp(-alpha/|s|) sign s) or "sat"
    (sat(s / phi)); ``gain``: "smc" (tau_eq + K sw), "fuzzy" (tau_eq + N1 kf sw + N2 kf s
    with kf from Table 2) or "constant" (the same with kf = kfuzz_fixed)."""

    surface: str
    switch: str
    gain: str


@dataclass(frozen=True)
class LawEntry:
    name: str
    wire_id: int  # value of CtrlStatus_Law / OpCmd_Law (uwarm_common.law_ids)
    build: Callable[[LawParams, ArmParams], ControlLaw]
    form: LawForm
    summary: str


def _entry(name: str, build: Callable[[LawParams, ArmParams], ControlLaw], form: LawForm,
           summary: str) -> LawEntry:
    if name not in LAW_WIRE_IDS:
        raise ConfigError(f"law {name!r} has no wire ID in uwarm_common.law_ids")
    return LawEntry(name, LAW_WIRE_IDS[name], build, form, summary)


def _entries() -> tuple[LawEntry, ...]:
    return (
        _entry("smc", smc.ConventionalSmc, LawForm("pd", "sign", "smc"),
               "conventional SMC: s = e' + lam e, K sign(s)"),
        _entry("sm_pidfc_sign", sm_pidfc.sign_switch, LawForm("pid", "sign", "fuzzy"),
               "SM-PIDFC, PID surface, fuzzy k1 sign(s) + k2 s"),
        _entry("sm_pidfc_exp", sm_pidfc.exp_switch, LawForm("pid", "exp", "fuzzy"),
               "SM-PIDFC with the exp(-alpha/|s|) sign(s) switch (the paper's)"),
        _entry("smc_boundary", smc.BoundaryLayerSmc, LawForm("pd", "sat", "smc"),
               "boundary-layer SMC: s = e' + lam e, K sat(s / phi)"),
        _entry("sm_pidfc_fixed", sm_pidfc_fixed.FixedGainSmPidfc,
               LawForm("pid", "exp", "constant"),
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
