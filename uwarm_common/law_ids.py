"""The control laws' names and their IDs on the wire (OpCmd_Law, CtrlStatus_Law).

What a tool that only talks to the controller needs (`uwarm-hil operator`), without the
laws' code and its numpy; controller.laws.registry takes its IDs from here (and refuses a
law that is not here), and ``protocol.check_law_tables`` holds the DBC's value tables to
them: the wire's facts live on the wire side, no law module loads the codec.
"""

from __future__ import annotations

LAW_WIRE_IDS: dict[str, int] = {"smc": 0, "sm_pidfc_sign": 1, "sm_pidfc_exp": 2,
                                "smc_boundary": 3, "sm_pidfc_fixed": 4}
# each law's label in the DBC's Law value tables (VAL_ of CtrlStatus_Law, OpCmd_Law)
LAW_DBC_LABELS: dict[str, str] = {name: name.upper() for name in LAW_WIRE_IDS}


def law_name(wire_id: int) -> str | None:
    return next((name for name, i in LAW_WIRE_IDS.items() if i == wire_id), None)
