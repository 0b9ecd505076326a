"""Why a run ended as it did, in one line, from the two nodes' own summaries.

A newcomer must not blame the controller for a host that stalled: the controller's summary
says whether *it* ran (``stalls``), what faulted it and when (``events``); the plant's says
whether *it* kept real time (``realtime_kept``) and whether its watchdog tripped.  The
host's share is kept apart (``host_timing``), so the launcher can mark a run that the host
could not keep in real time as such (exit 3), distinct from a controller failure (exit 1).
"""

from __future__ import annotations

from typing import Any

# a stall of ours this long is the host's doing, worth naming next to any fault
NOTABLE_STALL_MS = 5.0
# steal this high during a run: every stall that faulted a run on this VM coincided with
# the hypervisor stopping a vCPU (docs/realtime.md), so a timing fault is the host's
HOST_STEAL_PERCENT = 2.0
TIMING_FAULTS = {"FEEDBACK_STALE", "PLANT_WATCHDOG", "OVERRUN", "PLANT_LAGGING"}


def host_snapshot() -> dict[str, Any]:
    """Before a run: the host's facts (uwarm-hil doctor's static part) and its CPU counters;
    never fails a run."""
    try:
        from uwarm_hil.host.hostfacts import host_facts, proc_stat

        return {"facts": host_facts(), "stat": proc_stat()}
    except Exception as exc:  # facts are a courtesy: a run goes on without them
        return {"facts": {"error": f"{type(exc).__name__}: {exc}"}, "stat": {}}


def host_after(before: dict[str, Any] | None) -> dict[str, Any]:
    """After a run: the facts and the steal during it (for summary.json ``host``)."""
    if not before:
        return {}
    try:
        from uwarm_hil.host.hostfacts import proc_stat, steal_between

        steal = steal_between(before["stat"], proc_stat()) if before["stat"] else {}
    except Exception as exc:
        steal = {"error": f"{type(exc).__name__}: {exc}"}
    return {**before["facts"], "steal_during_run": steal}


def _fault_time(ctrl: dict[str, Any]) -> float | None:
    origin, fault_ns = ctrl.get("origin_ns") or 0, _fault_ns(ctrl)
    return round((fault_ns - origin) * 1e-9, 3) if origin and fault_ns is not None else None


def _stall_text(ctrl: dict[str, Any]) -> str:
    longest = (ctrl.get("stalls") or {}).get("longest") or []
    if not longest:
        return ""
    s = longest[0]
    return f"controller woke {s['ms']:g} ms late at t = {s['at_s']:g} s"


def _on_controller_clock(at_s: float | None, ctrl: dict[str, Any],
                         kept: dict[str, Any]) -> float | None:
    """A plant time stamp (s from the plant's start) on the controller's time line, which
    the fault's time uses: the plant starts its clock later, once the controller is up."""
    plant0, ctrl0 = kept.get("origin_ns") or 0, ctrl.get("origin_ns") or 0
    if at_s is None or not plant0 or not ctrl0:
        return at_s
    return round(at_s + (plant0 - ctrl0) * 1e-9, 3)


def _lag_text(plant: dict[str, Any], ctrl: dict[str, Any] | None = None) -> str:
    kept = plant.get("realtime_kept") or {}
    if not kept.get("lag_events"):
        return ""
    worst = (kept.get("longest") or [{}])[0]
    when = _on_controller_clock(worst.get("at_s"), ctrl or {}, kept) if worst else None
    at = f" (longest {worst.get('ms', 0):g} ms at t = {when} s)" if worst else ""
    return (f"plant could not keep real time: {kept['simulated_s']:g} s simulated, "
            f"{kept['not_simulated_s']:g} s not, in {kept['lag_events']} stalls{at}")


def _late_frame_text(ctrl: dict[str, Any], plant: dict[str, Any]) -> str:
    """A stall of the emulator too short to freeze it (caught up, every period simulated)
    that still held its feedback back for the controller's feedback timeout, ending about
    when the controller faulted: the host stopped the plant, the controller saw it."""
    kept = plant.get("realtime_kept") or {}
    gaps = (kept.get("late_frames") or {}).get("longest") or []
    origin, fault_ns = kept.get("origin_ns") or 0, _fault_ns(ctrl)
    timeout = ((ctrl.get("limits") or {}).get("feedback_timeout_periods") or 3)
    period_ms = 1e3 / ((ctrl.get("config") or {}).get("rate_hz") or 1000.0)
    if not origin or fault_ns is None:
        return ""
    for gap in gaps:  # longest first
        end_ns = origin + gap["at_s"] * 1e9
        # the gap spans the fault (2 ms slack: the plant times its frame at its write)
        if gap["ms"] >= timeout * period_ms and \
                end_ns - gap["ms"] * 1e6 <= fault_ns <= end_ns + 2e6:
            return (f"host stall of the plant: it sent no feedback for {gap['ms']:g} ms "
                    f"(caught up, too short to freeze), until t = "
                    f"{_on_controller_clock(gap['at_s'], ctrl, kept)} s")
    return ""


def _fault_ns(ctrl: dict[str, Any]) -> int | None:
    return next((ev["t_ns"] for ev in ctrl.get("events", [])
                 if ev.get("event") == "state -> FAULT"), None)


def _drive_text(ctrl: dict[str, Any]) -> str:
    """CiA 402: the first drive that faulted the pair, and why (the master's record)."""
    faults = (ctrl.get("frames") or {}).get("drive_faults") or []
    if not faults:
        return ""
    # the drive fault that came last before the controller's final FAULT (an earlier one
    # may have been reset since)
    fault_ns = max((ev["t_ns"] for ev in ctrl.get("events", [])
                    if ev.get("event") == "state -> FAULT"), default=None)
    before = [f for f in faults if fault_ns is None or f["t_ns"] <= fault_ns]
    f, origin = (before or faults)[-1], ctrl.get("origin_ns") or 0
    at = f" at t = {(f['t_ns'] - origin) * 1e-9:.3f} s" if origin else ""
    more = f"; {len(faults)} drive faults in all (controller_summary.json)" \
        if len(faults) > 1 else ""
    return f"drive node {f['node']} (joint {f['joint']}): {f['why']}{at}{more}"


def _plant_fault_text(plant: dict[str, Any]) -> str:
    """The DBC profile: what the plant latched (its feedback's fault bit)."""
    latched = [what for key, what in (
        ("estopped", "its e-stop"), ("bus_conflicts_latched", "a second talker on its IDs "
                                                              "(BUS_CONFLICT)"),
        ("epoch_changes", "the torque stream's epoch changed (a restarted controller?)"))
        if plant.get(key)]
    return "the plant reported a fault" + (f": {', '.join(latched)}" if latched else
                                           " (plant_summary.json)")


def host_timing(ctrl: dict[str, Any], plant: dict[str, Any],
                bare: dict[str, Any] | None = None) -> dict[str, Any]:
    """What the host cost this run, from both nodes and the bare loop beside them (for
    summary.json)."""
    stalls = ctrl.get("stalls") or {}
    kept = plant.get("realtime_kept") or {}
    wake_p99 = ((ctrl.get("timing_us") or {}).get("wake_lateness") or {}).get("p99")
    bare_p99 = (bare or {}).get("p99_us")
    ratio = round(wake_p99 / bare_p99, 2) if isinstance(wake_p99, float) and \
        isinstance(bare_p99, float) and bare_p99 > 0 else None
    return {
        "bare_loop": bare,  # the host's floor, measured in the same seconds (None: lockstep)
        "wake_p99_over_bare_p99": ratio,
        "controller_stalls": stalls.get("count", 0),
        "controller_longest_stall_ms": ((stalls.get("longest") or [{}])[0]).get("ms", 0.0),
        "controller_stalls_over_limit": stalls.get("over_limit", 0),
        "plant_lag_events": kept.get("lag_events", 0),
        "plant_not_simulated_s": kept.get("not_simulated_s", 0.0),
        "plant_fraction_simulated": kept.get("fraction_simulated", 1.0),
        "controller_resumes_after_gap": ctrl.get("resumes_after_gap", 0),
    }


def explain(ctrl: dict[str, Any], plant: dict[str, Any],
            steal_percent: float = 0.0) -> tuple[str, bool]:
    """(the cause of a fault in one line or '', whether the host is to blame)."""
    cause, host = _explain(ctrl, plant)
    fault = ctrl.get("fault") or "NONE"
    if cause and steal_percent >= HOST_STEAL_PERCENT:
        stolen = f"the hypervisor stole {steal_percent:g} % of this machine's CPU time"
        if fault in TIMING_FAULTS:
            return f"{cause} ({stolen} during the run)", True
        # a motion limit: the host may have starved the emulator, or the law failed
        return f"{cause} ({stolen} during the run: the host may be the cause)", host
    return cause, host


def _explain(ctrl: dict[str, Any], plant: dict[str, Any]) -> tuple[str, bool]:
    fault = ctrl.get("fault") or "NONE"
    if ctrl.get("final_state") != "FAULT" or fault == "NONE":
        return "", False
    at = _fault_time(ctrl)
    when = f" at t = {at:g} s" if at is not None else ""
    stall, lag = _stall_text(ctrl), _lag_text(plant, ctrl)
    longest = ((ctrl.get("stalls") or {}).get("longest") or [{}])[0].get("ms", 0.0)
    if fault == "OVERRUN":
        # the stall's own time is the fault's: said once
        return f"host stall: {stall}, over the controller's stall limit: OVERRUN", True
    if fault == "PLANT_LAGGING":
        return f"{lag or 'plant could not keep real time'}: PLANT_LAGGING{when}", True
    if fault == "FEEDBACK_STALE" and lag:
        return f"{lag}; the controller saw no feedback while it ran: FEEDBACK_STALE{when}", True
    late = _late_frame_text(ctrl, plant) if fault == "FEEDBACK_STALE" else ""
    if late:
        return f"{late}; the controller saw no feedback while it ran: FEEDBACK_STALE{when}", True
    if fault == "PLANT_WATCHDOG" and longest >= NOTABLE_STALL_MS:
        return (f"host stall: {stall}; the plant ran on and its watchdog tripped: "
                f"PLANT_WATCHDOG{when}", True)
    if fault == "PLANT_FAULT" and plant.get("watchdog_trips") and longest >= NOTABLE_STALL_MS:
        # CiA 402: the drives' command watchdog (EMCY 0x8250) is the DBC plant's watchdog
        return (f"host stall: {stall}; the drives ran on and their command watchdog tripped "
                f"(EMCY 0x8250): PLANT_FAULT{when}", True)
    drive = _drive_text(ctrl)
    if drive and fault in ("PLANT_FAULT", "FEEDBACK_STALE"):
        return f"controller fault {fault}{when}: {drive}", False
    what = {
        "PLANT_FAULT": _plant_fault_text(plant),
        "FEEDBACK_STALE": "no fresh feedback for longer than the feedback timeout while the "
                          "controller ran (the plant or the bus went silent)",
        "PLANT_WATCHDOG": "the plant's watchdog tripped (it missed the controller's frames)",
        "TRACKING_LIMIT": "the tracking error exceeded its limit",
        "SATURATION_LIMIT": "a torque sat at its limit for longer than allowed",
    }.get(fault, fault)
    extra = f" ({stall})" if longest >= NOTABLE_STALL_MS else ""
    return f"controller fault {fault}{when}: {what}{extra}", False
