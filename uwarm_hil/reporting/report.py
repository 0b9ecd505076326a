"""A run folder's HTML page (HIL, lockstep or paper): its figures, tables and sections."""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path
from typing import Any

import numpy as np

from uwarm_common.arm_model import MODELS
from uwarm_hil.reporting.busload_figure import bus_load_figure
from uwarm_hil.reporting.numfmt import sig3
from uwarm_hil.reporting.run_figures import run_figures
from uwarm_hil.simulation.metrics import STEADY_AFTER_S

CSS = """
body{font-family:system-ui,sans-serif;margin:24px;max-width:1500px;color:#222}
h1{font-size:1.5em} h2{font-size:1.15em;margin-top:1.6em;border-bottom:1px solid #ddd}
h3{font-size:1em} p{max-width:1000px}
table{border-collapse:collapse;margin:8px 0} td,th{border:1px solid #ccc;padding:3px 8px;
text-align:right;font-variant-numeric:tabular-nums} th{background:#f3f3f3}
td:first-child,th:first-child{text-align:left} img{max-width:100%;border:1px solid #eee;
margin:6px 0} pre{background:#f7f7f7;padding:8px;overflow:auto;font-size:12px}
.ok{color:#170} .bad{color:#b00}
"""
CHECK_SCRIPT = """
<script>
window.addEventListener('load', function () {
  var imgs = document.images, ok = 0;
  for (var i = 0; i < imgs.length; i++) { if (imgs[i].complete && imgs[i].naturalWidth > 0) ok++; }
  var m = document.getElementById('image-check');
  m.textContent = 'images loaded: ' + ok + '/' + imgs.length;
  m.setAttribute('data-loaded', ok); m.setAttribute('data-total', imgs.length);
});
</script>
"""


def _img(path: Path, caption: str = "") -> str:
    data = base64.b64encode(path.read_bytes()).decode()
    cap = f"<div>{html.escape(caption)}</div>" if caption else ""
    return f'<figure><img alt="{html.escape(path.name)}" src="data:image/png;base64,{data}">' \
           f"{cap}</figure>"


def _cell(v: Any) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return f"{int(v):,}"
    if isinstance(v, (float, np.floating)):
        return sig3(float(v))
    return html.escape(str(v))


def _table(rows: list[list[Any]], header: list[str]) -> str:
    """Floats with three significant figures, integers with thousands separators."""
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{_cell(v)}</td>" for v in r) + "</tr>" for r in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def _read(path: Path) -> dict[str, Any]:
    try:
        return dict(json.loads(path.read_text()))
    except (OSError, ValueError, TypeError):  # TypeError: JSON that is not an object
        return {}


EQ27 = ("Eq. 27 is the Lyapunov reaching condition s·s' ≤ −η|s|: off the sliding surface, "
        "s must move towards zero.  The controller checks it for each joint on every step "
        "where |s| exceeds a small band (lyapunov_band, 0.05 rad/s by default) and counts a "
        "violation when s and its filtered rate s' do not have opposite signs (η = 0).  "
        "Violations come from the start transient, from disturbances that push s away faster "
        "than the switching term pulls it back (a switching gain below the uncertainty), and "
        "from measurement noise in s'; a rate near 0 % means the state was always heading "
        "for the surface when it was off it.")

FIGURE_NOTES = {
    "tracking.png": "joint angles against the reference (top) and the errors in mrad (bottom)",
    "xy_path.png": "left: the tip path, where desired and actual overlap at this scale; right: "
                   "the tip error alone (desired − actual, mm), coloured by time",
    "torque_kfuzz.png": "commanded torques, the fuzzy gain kfuzz and the sliding variables",
    "timing.png": "controller timing: wake lateness, period between wakes, feedback → torque "
                  "latency at the plant",
    "busload.png": "bus load per message from the recorded bus log, for two bit rates",
    "fuzzy_surface.png": "the fuzzy tuner's control surface kfuzz(s, s')",
}


def _bus_text(bus: Any) -> str:
    if not isinstance(bus, dict):
        return html.escape(str(bus))
    parts = [str(bus.get(k)) for k in ("interface", "channel") if bus.get(k)]
    if bus.get("bitrate"):
        parts.append(f"{bus['bitrate']:,} bit/s")
    if bus.get("fd"):
        parts.append("CAN FD")
    return html.escape(" ".join(parts) or "-")


def _timing_section(summary: dict[str, Any]) -> str:
    c, p = summary.get("controller", {}), summary.get("plant", {})
    t = c.get("timing_us", {})
    lockstep = summary.get("mode") == "lockstep"
    rows = []
    for name, st in [("wake lateness", t.get("wake_lateness")), ("period", t.get("period")),
                     ("exec", t.get("exec")), ("read", t.get("read")),
                     ("law update", t.get("update")), ("write", t.get("write")),
                     ("feedback age", t.get("feedback_age")),
                     ("encoder → torque latency", p.get("encoder_to_torque_latency_us"))]:
        if st and st.get("n"):
            rows.append([name] + [float(st.get(k, float("nan"))) for k in
                                  ("p50", "p90", "p99", "p99.9", "max")] + [int(st["n"])])
    note = ("<p><b>Lockstep: not real-time timing.</b> The plant waits for every torque "
            "frame, so there are no deadlines (lateness is 0 by construction); the period "
            "is the time one exchange took on this machine, and the latency is how long the "
            "plant waited for the controller's answer.  Use a real-time run to judge "
            "timing.</p>") if lockstep else ""
    return ("<h2>Timing [µs]</h2>" + note +
            _table(rows, ["", "p50", "p90", "p99", "p99.9", "max", "n"]) +
            f"<p>cycles {_cell(c.get('cycles', 0))}, missed "
            f"{_cell(c.get('overruns_missed_cycles', 0))}; real-time: "
            + html.escape(", ".join(f"{k} {v}" for k, v in (c.get("realtime") or {}).items())
                          or "-") + "</p>")


def _or_dash(value: Any) -> float | str:
    """A metric that may be absent (an older run, or one too short for it)."""
    return "-" if value is None else float(value)


def _tracking_section(tr: dict[str, Any]) -> str:
    def joints(key: str, scale: float = 1.0) -> list[float]:
        v = tr.get(key) or [float("nan")] * 2
        return [float(v[0]) * scale, float(v[1]) * scale]

    rows: list[list[Any]] = [
        ["tracking error [%] (RMS e / RMS reference motion, joints pooled)", "", "",
         float(tr["percent_tracking_error"])],
        ["RMS error [mrad]", *joints("rms_error_rad", 1e3), ""],
        ["max |error| [mrad]", *joints("max_error_rad", 1e3), ""],
        [f"max |error| after {STEADY_AFTER_S:g} s [mrad]", *joints("max_error_steady_rad", 1e3),
         ""],
        ["torque RMS [N m]", *joints("torque_rms_nm"), ""],
        ["torque peak [N m]", *joints("torque_peak_nm"), ""],
        ["torque total variation [N m/s] (chattering)", "", "",
         float(tr["chattering_tv_nm_per_s"])],
        [f"torque total variation after {STEADY_AFTER_S:g} s [N m/s]", "", "",
         _or_dash(tr.get("chattering_tv_steady_nm_per_s"))],
        ["torque power above 50 Hz [%]", "", "", 100 * float(tr["torque_hf_power_fraction"])],
    ]
    return "<h2>Tracking</h2>" + _table(rows, ["", "joint 1", "joint 2", "both"])


def _lyapunov_section(lyap: dict[str, Any]) -> str:
    checked, violations = int(lyap.get("checked", 0)), int(lyap.get("violations", 0))
    rate = 100.0 * violations / checked if checked else 0.0
    return ("<h2>Eq. 27 (reaching condition) violations</h2>" +
            _table([["joint-steps checked (|s| above the band)", checked],
                    ["violations (s·s' > −η|s|)", violations],
                    ["violation rate [%]", rate]], ["", ""]) + f"<p>{html.escape(EQ27)}</p>")


def _frames_section(summary: dict[str, Any]) -> str:
    c, p = summary.get("controller", {}), summary.get("plant", {})
    fr = c.get("frames", {})
    rejected = [[f"controller {k}", int(v)] for k, v in fr.get("rejected", {}).items() if v]
    rejected += [[f"plant {k}", int(v)] for k, v in p.get("rejected", {}).items() if v]
    rej = _table(rejected, ["rejected", "frames"]) if rejected else \
        "<p>no frame rejected by either node (every reason: 0)</p>"
    return ("<h2>Frames</h2>" + _table(
        [[k, int(v)] for k, v in summary.get("frames_on_bus", {}).items()],
        ["message", "frames"]) + rej)


def _faults_section(summary: dict[str, Any]) -> str:
    injected = summary.get("faults_injected", {}) or {}
    rows: list[list[Any]] = [["active", ", ".join(summary.get("faults_active", [])) or "none"],
                             ["controller's nominal error [±%]",
                              100 * float(summary.get("nominal_error",
                                                      summary.get("model_error", 0.0)))]]
    rows += [[f"injected: {k.replace('_', ' ')}", int(v)] for k, v in injected.items()]
    return "<h2>Faults</h2>" + _table(rows, ["", ""])


def _paper_section(run: Path) -> str:
    """The paper folder's tables (``uwarm-hil paper``), one per plant, as HTML."""
    experiment = _read(run / "experiment.json")
    tables = {"paper": _read(run / "table.json"),
              "cylinder": experiment.get("cylinder") or _read(run / "table_cylinder.json")}
    reported = experiment.get("paper_reported_percent", {})
    parts = [f"<h2>The paper's table ({sig3(float(experiment.get('duration_s', 0)))} s, "
             f"{html.escape(str(experiment.get('measurement', '')))} measurement)</h2>",
             f"<p>{html.escape(str(experiment.get('definition', '')))}</p>"]
    for plant, table in tables.items():
        if not table:
            continue
        rows = []
        for law, m in table.items():
            checked = m.get("lyapunov_checked")
            violations = m.get("lyapunov_violations")
            rows.append([law, float(m["percent_tracking_error"]),
                         float(reported[law]) if law in reported else "-",
                         1e3 * m["rms_error_rad"][0], 1e3 * m["rms_error_rad"][1],
                         1e3 * m["max_error_rad"][0], 1e3 * m["max_error_rad"][1],
                         float(m["torque_rms_nm"][0]), float(m["torque_rms_nm"][1]),
                         float(m["chattering_tv_nm_per_s"]),
                         _or_dash(m.get("chattering_tv_steady_nm_per_s")),
                         100 * float(m["torque_hf_power_fraction"]),
                         int(violations) if violations is not None else "-",
                         int(checked) if checked is not None else "-",
                         100 * float(m["lyapunov_violation_rate"])])
        parts.append(f"<h3>{html.escape(plant)} plant</h3>" + _table(rows, [
            "law", "tracking error [%]", "paper reports [%]", "RMS e1 [mrad]",
            "RMS e2 [mrad]", "max e1 [mrad]", "max e2 [mrad]", "torque RMS 1 [N m]",
            "torque RMS 2 [N m]", "torque TV [N m/s]",
            f"torque TV after {STEADY_AFTER_S:g} s [N m/s]", "power > 50 Hz [%]",
            "Eq. 27 violations", "Eq. 27 checked", "Eq. 27 violation rate [%]"]))
    parts.append(f"<p>{html.escape(EQ27)}</p>")
    return "".join(parts)


class NotAReportFolder(ValueError):
    """The folder is not one `uwarm-hil run` or `paper` wrote; the message is one line."""


def folder_kind(run: Path) -> str:
    """'run' (the summary.json `uwarm-hil run` writes, or its survivor's: "ok" and
    "problems") or 'paper' (`uwarm-hil paper`'s table.json and experiment.json); anything
    else is refused, so a report never embeds other programs' files."""
    summary = _read(run / "summary.json")
    if {"ok", "problems"} <= summary.keys():
        return "run"
    if (run / "table.json").is_file() and (run / "experiment.json").is_file():
        return "paper"
    raise NotAReportFolder(f"{run}: not a run folder (no summary.json of `uwarm-hil run`) nor a "
                           "paper folder (no table.json + experiment.json of `uwarm-hil "
                           "paper`); expected the folder one of them wrote")


def _paper_run_figures(folder: Path) -> list[Path]:
    """The per-run figures `uwarm-hil paper` draws, in <plant>/<law>/ for its own plants
    and laws only."""
    laws = list(_read(folder / "table.json"))
    return sorted(q for plant in MODELS for law in laws
                  for q in (folder / plant / law).glob("*.png"))


def render(run: Path) -> Path:
    run = run.resolve()
    kind = folder_kind(run)
    parts = [f"<h1>uwarm-hil report: {html.escape(run.name)}</h1>",
             '<p id="image-check">images loaded: (script did not run)</p>']
    summary = _read(run / "summary.json")
    if summary:
        c = summary.get("controller", {})
        ok = summary.get("ok")
        problems = "; ".join(summary.get("problems", []))
        parts.append(f"<p>mode <b>{summary.get('mode')}</b>, law <b>{summary.get('law')}</b>, "
                     f"plant <b>{summary.get('plant_model')}</b>, bus "
                     f"{_bus_text(summary.get('bus'))}; final state "
                     f"<b>{c.get('final_state')}</b> (fault {c.get('fault')}); "
                     f"<span class={'ok' if ok else 'bad'}>{'ok' if ok else 'NOT ok'}</span>"
                     + (f" ({html.escape(problems)})" if problems else "") + "</p>")
        tr = summary.get("tracking")
        if tr:
            parts.append(_tracking_section(tr))
        if c.get("lyapunov"):
            parts.append(_lyapunov_section(c["lyapunov"]))
        parts.append(_timing_section(summary))
        parts.append(_frames_section(summary))
        parts.append(_faults_section(summary))
    if (run / "table.json").exists():
        parts.append(_paper_section(run))
    lockstep = bool(summary) and summary.get("mode") == "lockstep"
    if summary and summary.get("law") and not (run / "tracking.png").exists():
        run_figures(run, str(summary["law"]), lockstep)  # a run made with --no-report
    bus = summary.get("bus") if summary else None
    load = bus_load_figure(run, float(summary.get("duration_s") or 0) or None
                           if lockstep else None,
                           (bus.get("data_bitrate") or None) if isinstance(bus, dict) else None)
    images = sorted(run.glob("*.png"))
    if load and load not in images:
        images.append(load)
    images += _paper_run_figures(run) if kind == "paper" else []
    if images:
        parts.append("<h2>Figures</h2>")
        parts += [_img(i, f"{i.relative_to(run)}: {FIGURE_NOTES[i.name]}"
                       if i.name in FIGURE_NOTES else str(i.relative_to(run))) for i in images]
    for cfg_name in ("controller_summary.json", "plant_summary.json", "experiment.json"):
        data = _read(run / cfg_name)
        cfg = data.get("config", data if cfg_name == "experiment.json" else None)
        if cfg:
            parts.append(f"<h2>Config ({cfg_name})</h2><details><summary>show</summary><pre>"
                         f"{html.escape(json.dumps(cfg, indent=2))}</pre></details>")
    page = (f"<!doctype html><html><head><meta charset='utf-8'><title>uwarm-hil {run.name}"
            f"</title><style>{CSS}</style></head><body>{''.join(parts)}{CHECK_SCRIPT}"
            "</body></html>")
    out = run / "report.html"
    tmp = out.with_suffix(".html.tmp")
    tmp.write_text(page)
    tmp.replace(out)
    return out


