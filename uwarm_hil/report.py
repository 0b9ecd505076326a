"""``uwarm-hil report RUN_DIR``: one self-contained HTML page of a run (or of a paper folder).

Images are embedded (data URIs) so the page can be mailed or archived alone; the PNGs stay
in the folder too.  A small script marks, after load, how many images decoded, which the
headless-browser test reads.
"""

from __future__ import annotations

import argparse
import base64
import html
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from uwarm_common.cli_support import add_version
from uwarm_common.codec import load_codec
from uwarm_hil.busload import frame_bits_worst_case

CSS = """
body{font-family:system-ui,sans-serif;margin:24px;max-width:1500px;color:#222}
h1{font-size:1.5em} h2{font-size:1.15em;margin-top:1.6em;border-bottom:1px solid #ddd}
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


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="HTML report of a run folder (HIL, lockstep or paper)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_version(p)
    p.add_argument("run_dir")
    p.set_defaults(func=main)


def _img(path: Path, caption: str = "") -> str:
    data = base64.b64encode(path.read_bytes()).decode()
    cap = f"<div>{html.escape(caption)}</div>" if caption else ""
    return f'<figure><img alt="{html.escape(path.name)}" src="data:image/png;base64,{data}">' \
           f"{cap}</figure>"


def _table(rows: list[list[Any]], header: list[str]) -> str:
    def cell(v: Any) -> str:
        if isinstance(v, float):
            return f"{v:.4g}" if abs(v) < 1e5 else f"{v:.3e}"
        return html.escape(str(v))

    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{cell(v)}</td>" for v in r) + "</tr>" for r in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def _read(path: Path) -> dict[str, Any]:
    try:
        return dict(json.loads(path.read_text()))
    except (OSError, ValueError):
        return {}


def bus_load_figure(run: Path) -> Path | None:
    """Bus load per message from bus.log, at 500 kbit/s and 1 Mbit/s (worst-case stuffing)."""
    log = run / "bus.log"
    if not log.exists():
        return None
    import can
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    codec = load_codec()
    counts: dict[str, int] = {}
    bits: dict[str, int] = {}
    first = last = None
    with can.LogReader(str(log)) as reader:
        for msg in reader:
            name = codec.by_id[msg.arbitration_id].name if msg.arbitration_id in codec.by_id \
                else f"0x{msg.arbitration_id:03X}"
            counts[name] = counts.get(name, 0) + 1
            bits[name] = bits.get(name, 0) + frame_bits_worst_case(len(msg.data),
                                                                   msg.is_extended_id)
            first = msg.timestamp if first is None else first
            last = msg.timestamp
    if not counts or first is None or last is None or last <= first:
        return None
    span = last - first
    names = sorted(bits, key=lambda k: -bits[k])
    load = np.array([bits[n] / span for n in names])
    fig, ax = plt.subplots(figsize=(9, 3.8))
    ax.barh(names, 100 * load / 1e6, label="% of 1 Mbit/s")
    ax.barh(names, 100 * load / 5e5, alpha=0.35, label="% of 500 kbit/s")
    ax.set(xlabel=f"bus load [%] (mean over {span:.1f} s, worst-case stuffing); total "
                  f"{100 * load.sum() / 1e6:.1f} % of 1 Mbit/s", title="bus load by message")
    ax.legend(fontsize=8)
    ax.invert_yaxis()
    fig.tight_layout()
    out = run / "busload.png"
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def render(run: Path) -> Path:
    run = run.resolve()
    parts = [f"<h1>uwarm-hil report: {html.escape(run.name)}</h1>",
             '<p id="image-check">images loaded: (script did not run)</p>']
    summary = _read(run / "summary.json")
    if summary:
        c, p = summary.get("controller", {}), summary.get("plant", {})
        ok = summary.get("ok")
        parts.append(f"<p>mode <b>{summary.get('mode')}</b>, law <b>{summary.get('law')}</b>, "
                     f"plant <b>{summary.get('plant_model')}</b>, bus "
                     f"{html.escape(str(summary.get('bus')))}; final state "
                     f"<b>{c.get('final_state')}</b> (fault {c.get('fault')}); "
                     f"<span class={'ok' if ok else 'bad'}>{'ok' if ok else 'NOT ok'}</span></p>")
        t = c.get("timing_us", {})
        rows = []
        for name, st in [("wake lateness", t.get("wake_lateness")), ("period", t.get("period")),
                         ("exec", t.get("exec")), ("read", t.get("read")),
                         ("law update", t.get("update")), ("write", t.get("write")),
                         ("feedback age", t.get("feedback_age")),
                         ("encoder->torque latency", p.get("encoder_to_torque_latency_us"))]:
            if st and st.get("n"):
                rows.append([name] + [st.get(k, float("nan")) for k in
                                      ("p50", "p90", "p99", "p99.9", "max")] + [st["n"]])
        parts.append("<h2>Timing [us]</h2>" + _table(rows, ["", "p50", "p90", "p99", "p99.9",
                                                             "max", "n"]))
        parts.append(f"<p>cycles {c.get('cycles')}, missed {c.get('overruns_missed_cycles')}; "
                     f"real-time: {html.escape(str(c.get('realtime')))}</p>")
        tr = summary.get("tracking")
        if tr:
            parts.append("<h2>Tracking</h2>" + _table([[k, json.dumps(v)] for k, v in
                                                       tr.items()], ["metric", "value"]))
        fr = c.get("frames", {})
        rej = [[f"controller {k}", v] for k, v in fr.get("rejected", {}).items()]
        rej += [[f"plant {k}", v] for k, v in p.get("rejected", {}).items()]
        parts.append("<h2>Frames</h2>" + _table(
            [[k, v] for k, v in summary.get("frames_on_bus", {}).items()], ["message", "frames"])
            + _table(rej, ["rejected", "count"]))
        parts.append("<h2>Faults</h2>" + _table(
            [["active", ", ".join(summary.get("faults_active", [])) or "none"],
             ["injected", json.dumps(summary.get("faults_injected", {}))],
             ["model error", summary.get("model_error", 0.0)]], ["", ""]))
    for name in ("table.md",):
        if (run / name).exists():
            parts.append(f"<h2>{name}</h2><pre>{html.escape((run / name).read_text())}</pre>")
    load = bus_load_figure(run)
    images = sorted(run.glob("*.png"))
    if load and load not in images:
        images.append(load)
    images += sorted(q for q in run.glob("*/**/*.png"))
    if images:
        parts.append("<h2>Figures</h2>")
        parts += [_img(i, str(i.relative_to(run))) for i in images]
    for cfg_name in ("controller_summary.json", "plant_summary.json", "experiment.json"):
        data = _read(run / cfg_name)
        cfg = data.get("config", data if cfg_name == "experiment.json" else None)
        if cfg:
            parts.append(f"<h2>Config ({cfg_name})</h2><pre>"
                         f"{html.escape(json.dumps(cfg, indent=2))}</pre>")
    page = (f"<!doctype html><html><head><meta charset='utf-8'><title>uwarm-hil {run.name}"
            f"</title><style>{CSS}</style></head><body>{''.join(parts)}{CHECK_SCRIPT}"
            "</body></html>")
    out = run / "report.html"
    tmp = out.with_suffix(".html.tmp")
    tmp.write_text(page)
    tmp.replace(out)
    return out


def main(args: argparse.Namespace) -> int:
    run = Path(args.run_dir)
    if not run.is_dir():
        print(f"error: {run}: not a folder", file=sys.stderr)
        return 2
    print(render(run))
    return 0
