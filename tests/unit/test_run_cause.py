"""The run's cause line names what faulted the pair (issue 26: a CiA 402 run's PLANT_FAULT
did not say which drive or why)."""

from __future__ import annotations

from uwarm_hil.launch.cause import explain

S = 1_000_000_000


def _controller(fault: str, drive_faults: list[dict], fault_at_s: float = 2.0) -> dict:
    return {"final_state": "FAULT", "fault": fault, "origin_ns": 10 * S,
            "events": [{"event": "state -> FAULT", "t_ns": int((10 + fault_at_s) * S)}],
            "frames": {"drive_faults": drive_faults}}


def _drive(node: int, why: str, at_s: float) -> dict:
    return {"t_ns": int((10 + at_s) * S), "node": node, "joint": node, "why": why}


def test_a_drive_fault_names_the_drive_and_why() -> None:
    ctrl = _controller("PLANT_FAULT", [_drive(2, "EMCY 0x5000 (device hardware)", 1.998)])
    cause, host = explain(ctrl, {})
    assert cause == ("controller fault PLANT_FAULT at t = 2 s: drive node 2 (joint 2): EMCY "
                     "0x5000 (device hardware) at t = 1.998 s")
    assert not host


def test_the_drive_fault_named_is_the_last_before_the_final_fault() -> None:
    """One reset since: the earlier fault is not the cause."""
    ctrl = _controller("FEEDBACK_STALE", [
        _drive(2, "statusword 0x0008: FAULT", 0.5),
        _drive(1, "heartbeat silent for more than 300 ms", 1.9),
        _drive(2, "left NMT OPERATIONAL (heartbeat state 0x7F)", 3.0)])
    cause, _ = explain(ctrl, {})
    assert "drive node 1 (joint 1): heartbeat silent for more than 300 ms at t = 1.900 s" \
        in cause and "3 drive faults in all" in cause


def test_the_dbc_profile_plant_fault_says_what_the_plant_latched() -> None:
    ctrl = _controller("PLANT_FAULT", [])
    cause, _ = explain(ctrl, {"estopped": True, "bus_conflicts_latched": 0})
    assert cause == "controller fault PLANT_FAULT at t = 2 s: the plant reported a fault: its " \
                    "e-stop"
