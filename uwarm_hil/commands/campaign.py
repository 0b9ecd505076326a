"""``uwarm-hil campaign SPEC.toml``: Monte Carlo robustness over many drawn scenarios.

Every scenario is drawn from (spec, seed, index) alone and simulated by the vectorised batch
simulator, in chunks: on all local cores by default, or as Dask tasks (``--dask local:N``
for a local cluster, ``--scheduler tcp://HOST:PORT`` for a running one; needs the
``campaign`` extra).  The folder gets scenarios.parquet (CSV without pyarrow), summary.json,
PNG plots and report.html.  ``--only K`` re-runs scenario K alone through the ordinary
scalar simulation and compares it with the campaign's row.  See campaign.example.toml.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

from uwarm_common.cli_support import number
from uwarm_common.config import ConfigError
from uwarm_common.runlog import write_json
from uwarm_hil.experiments.campaigns import outputs
from uwarm_hil.experiments.campaigns.runner import (
    chunks,
    default_workers,
    run_dask,
    run_local,
    run_scalar,
)
from uwarm_hil.experiments.campaigns.spec import Spec, load_spec
from uwarm_hil.experiments.progress import Progress
from uwarm_hil.reporting.outdir import writable_folder
from uwarm_hil.simulation.batch.sim import resolve_engine

WORKERS = number(1, 4096, integer=True)
CHUNK = number(1, 10**8, integer=True)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", help="campaign spec (TOML)")
    p.add_argument("--out", help="campaign folder (default results/campaigns/<name>)")
    p.add_argument("--n", type=int, help="override the spec's number of scenarios")
    p.add_argument("--seed", type=int, help="override the spec's seed")
    p.add_argument("--only", type=int, metavar="K",
                   help="re-run scenario K alone through the scalar simulation")
    p.add_argument("--workers", type=WORKERS, help="local processes (default: all cores)")
    p.add_argument("--chunk", type=CHUNK, help="scenarios per task (default: spec/auto)")
    p.add_argument("--engine", choices=("auto", "numba", "python", "numpy"), default="auto",
                   help="batch inner loop: compiled (numba) or the same code as plain Python "
                        "(slow; 'numpy' is read as 'python'; default: numba if installed)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--dask", metavar="local:N", help="run on a local Dask cluster of N workers")
    where.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on this Dask scheduler")
    p.add_argument("--report-only", action="store_true",
                   help="rebuild plots and report.html from the folder's table")


def _spec(args: argparse.Namespace) -> Spec:
    from dataclasses import replace

    spec = load_spec(args.spec)
    if args.n is not None:
        if args.n < 1:
            raise ConfigError("--n must be >= 1")
        spec = replace(spec, n=args.n)
    if args.seed is not None:
        if args.seed < 0:
            raise ConfigError("--seed must be >= 0")
        spec = replace(spec, seed=args.seed)
    return spec


def _where(args: argparse.Namespace) -> tuple[str, str | None, int]:
    """('local', None, workers) or ('dask', address or None, local workers)."""
    if args.dask is not None:
        kind, _, count = args.dask.partition(":")
        if kind != "local" or not count.isdigit() or int(count) < 1:
            raise ConfigError(f"--dask {args.dask!r}: expected local:N with N >= 1")
        return "dask", None, int(count)
    if args.scheduler is not None:
        if not args.scheduler.startswith(("tcp://", "tls://", "inproc://")):
            raise ConfigError(f"--scheduler {args.scheduler!r}: expected tcp://HOST:PORT")
        return "dask", args.scheduler, 0
    return "local", None, args.workers or default_workers()


def _reachable(address: str) -> None:
    """A TCP connection to the scheduler's port, before any work is announced."""
    import socket
    from urllib.parse import urlsplit

    if address.startswith("inproc://"):
        return
    where = urlsplit(address)
    try:
        with socket.create_connection((where.hostname or "", where.port or 8786), timeout=10):
            pass
    except (OSError, ValueError) as exc:
        raise ConfigError(f"--scheduler {address}: cannot connect ({exc}); expected a running "
                          "Dask scheduler (or --dask local:N)") from None


def _need_dask() -> None:
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise ConfigError("Dask is not installed: pip install -e '.[campaign]'") from None


def _only(spec: Spec, k: int, folder: Path) -> int:
    row = run_scalar(spec, k)
    print(json.dumps(row, indent=1))
    table = outputs.read_table(folder)
    stored = next((r for r in table if r["index"] == k), None) if table else None
    if stored is None:
        print(f"no campaign row {k} in {folder} to compare with", file=sys.stderr)
        return 0
    worst, worst_key = 0.0, ""
    for key, v in row.items():
        s = stored.get(key)
        if isinstance(v, float) and isinstance(s, int | float):
            if math.isnan(v) and math.isnan(s):
                continue
            d = abs(v - s) / max(abs(v), 1e-300) if v != s else 0.0
            if d > worst:
                worst, worst_key = d, key
        elif v != s:
            print(f"scenario {k}: {key} differs: scalar {v!r}, campaign {s!r}", file=sys.stderr)
            return 1
    same = worst <= 1e-9
    print(f"scenario {k}: scalar run {'matches' if same else 'DIFFERS from'} the campaign row "
          f"(largest relative difference {worst:.2e}{' in ' + worst_key if worst_key else ''})",
          file=sys.stderr)
    return 0 if same else 1


def _report(folder: Path, rows: list[dict[str, Any]], spec: Spec, spec_path: str,
            run_info: dict[str, Any]) -> dict[str, Any]:
    # chunks finish in any order: the means and sensitivities are sums over the rows, so
    # they are taken in scenario order (two runs on 2 workers differed in the last bit of
    # a mean and in a Spearman coefficient, -0.024 against -0.057)
    rows = sorted(rows, key=lambda r: r["index"])
    summary = outputs.summarise(rows, spec, spec_path, run_info)
    from uwarm_hil.experiments.campaigns import plots  # the plots extra, only when drawing

    plots.distributions(rows, folder / "distributions.png")
    plots.error_vs_tv(rows, folder / "error_vs_tv.png")
    summary["sensitivity_spearman"] = plots.sensitivity(rows, spec.varying(),
                                                        folder / "sensitivity.png")
    write_json(folder / "summary.json", summary)
    outputs.render_html(folder, summary)
    return summary


def main(args: argparse.Namespace) -> int:
    try:
        spec = _spec(args)
        kind, address, workers = _where(args)
        if kind == "dask":
            _need_dask()
        if address is not None:
            _reachable(address)
        engine = resolve_engine(args.engine)
        folder = Path(args.out or f"results/campaigns/{spec.name}")
        if args.only is None:  # the others write the table, plots and report there
            writable_folder(folder)
    except (ConfigError, ValueError) as exc:
        print(f"uwarm-hil campaign: {exc}", file=sys.stderr)
        return 2
    if args.only is not None:
        if not 0 <= args.only < spec.n:
            print(f"uwarm-hil campaign: --only {args.only}: expected 0..{spec.n - 1}",
                  file=sys.stderr)
            return 2
        return _only(spec, args.only, folder)
    if args.report_only:
        stored = outputs.read_table(folder)
        if not stored:
            print(f"uwarm-hil campaign: no scenario table in {folder}", file=sys.stderr)
            return 2
        old = json.loads((folder / "summary.json").read_text()).get("run", {}) \
            if (folder / "summary.json").exists() else {}
        _report(folder, stored, spec, args.spec, old)
        print(f"wrote {folder}/report.html", file=sys.stderr)
        return 0
    parts = chunks(spec.n, max(workers, 2) if kind == "dask" else workers,
                   args.chunk or spec.chunk_size)
    where = (f"{workers} local processes" if kind == "local" else
             f"Dask LocalCluster of {workers} workers" if address is None else f"Dask {address}")
    print(f"campaign {spec.name}: {spec.n} scenarios x {spec.duration_s:g} s in {len(parts)} "
          f"chunks on {where} ({engine} engine)", file=sys.stderr)
    t0 = time.monotonic()
    progress = Progress(spec.n)
    stream = (run_local(spec, parts, workers, engine) if kind == "local"
              else run_dask(spec, parts, address, workers, engine=engine))
    rows: list[dict[str, Any]] = []
    cpu = 0.0
    try:
        for part in stream:
            rows.extend(part.rows)
            cpu += part.cpu_s
            progress.add(len(part.rows))
    except OSError as exc:  # distributed's connect timeout, a refused connection
        if kind != "dask":
            raise
        print(f"uwarm-hil campaign: {where}: {(str(exc).splitlines() or [''])[0]}; expected a "
              "running Dask scheduler (or --dask local:N)", file=sys.stderr)
        return 2
    wall = time.monotonic() - t0
    table = outputs.write_table(rows, folder)
    info = {"where": where, "engine": engine, "chunks": len(parts),
            "chunk_size": parts[0][1] - parts[0][0],
            "wall_time_s": wall, "scenarios_per_s": spec.n / wall,
            "worker_cpu_time_s": cpu, "cpu_s_per_scenario": cpu / spec.n}
    summary = _report(folder, rows, spec, args.spec, info)
    fail = summary["failure"]["all"]
    print(f"{spec.n} scenarios in {wall:.1f} s; failures {fail['failures']} "
          f"({100 * fail['rate']:.1f} %, threshold {spec.failure_threshold_percent:g} %); "
          f"wrote {table}, summary.json, report.html", file=sys.stderr)
    return 0
