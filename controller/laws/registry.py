"""Every control law by name, with the ID it has on the wire (the DBC's Law value tables).

Adding a law: one module with a class that has ``name``, ``params``, ``nominal`` and
``step(ws, q1, q2, qd1, qd2, ref, dt) -> ws.tau``, plus one entry here and the matching
VAL_ entries in the DBC (``check_law_tables`` refuses to run when they differ).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from uwarm_common.codec import Codec, DbcError
from uwarm_common.config import ConfigError
from uwarm_common.law_ids import LAW_WIRE_IDS

if TYPE_CHECKING:
    from controller.laws.params import LawParams
    from controller.laws.workspace import Workspace
    from uwarm_common.arm_model import ArmParams


class ControlLaw(Protocol):
    name: str
    params: LawParams
    nominal: ArmParams

    def step(self, ws: Workspace, q1: float, q2: float, qd1: float, qd2: float,
             ref: list[float], dt: float) -> list[float]: ...


@dataclass(frozen=True)
class LawEntry:
    name: str
    wire_id: int  # value of CtrlStatus_Law / OpCmd_Law
    dbc_label: str  # its label in those VAL_ tables
    build: Callable[[LawParams, ArmParams], ControlLaw]
    summary: str


def _entries() -> tuple[LawEntry, ...]:
    from controller.laws import sm_pidfc, sm_pidfc_fixed, smc, smc_boundary

    ids = LAW_WIRE_IDS  # the wire IDs, shared with tools that do not load the laws
    return (
        LawEntry("smc", ids["smc"], "SMC", smc.ConventionalSmc,
                 "conventional SMC: s = e' + lam e, K sign(s)"),
        LawEntry("sm_pidfc_sign", ids["sm_pidfc_sign"], "SM_PIDFC_SIGN", sm_pidfc.sign_switch,
                 "SM-PIDFC, PID surface, fuzzy k1 sign(s) + k2 s"),
        LawEntry("sm_pidfc_exp", ids["sm_pidfc_exp"], "SM_PIDFC_EXP", sm_pidfc.exp_switch,
                 "SM-PIDFC with the exp(-alpha/|s|) sign(s) switch (the paper's)"),
        LawEntry("smc_boundary", ids["smc_boundary"], "SMC_BOUNDARY", smc_boundary.BoundaryLayerSmc,
                 "boundary-layer SMC: s = e' + lam e, K sat(s / phi)"),
        LawEntry("sm_pidfc_fixed", ids["sm_pidfc_fixed"], "SM_PIDFC_FIXED",
                 sm_pidfc_fixed.FixedGainSmPidfc,
                 "SM-PIDFC exp switch with kfuzz held at kfuzz_fixed (no fuzzy tuner)"),
    )


REGISTRY: dict[str, LawEntry] = {}


def registry() -> dict[str, LawEntry]:
    if not REGISTRY:
        REGISTRY.update({e.name: e for e in _entries()})
    return REGISTRY


def require_known(name: str) -> None:
    if name not in registry():
        raise ConfigError(f"law = {name!r}: expected one of {', '.join(registry())}")


def make_law(params: LawParams, nominal: ArmParams) -> ControlLaw:
    return registry()[params.law].build(params, nominal)


def wire_id(name: str) -> int:
    return registry()[name].wire_id


def by_wire_id(value: int) -> LawEntry | None:
    for entry in registry().values():
        if entry.wire_id == value:
            return entry
    return None


LAW_TABLES = (("CONTROLLER_STATUS", "CtrlStatus_Law"), ("OPERATOR_COMMAND", "OpCmd_Law"))


def check_law_tables(codec: Codec) -> None:
    """The DBC's law value tables name exactly the registered laws, with their IDs."""
    expected = {e.wire_id: e.dbc_label for e in registry().values()}
    for message, signal in LAW_TABLES:
        sig = codec.database.get_message_by_name(message).get_signal_by_name(signal)
        choices = {int(k): str(v) for k, v in (sig.choices or {}).items()}
        if choices != expected:
            raise DbcError(f"{codec.path}: {message}.{signal} value table {choices} does not "
                           f"match the registered laws {expected}")
