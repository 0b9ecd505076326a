"""Fuzz the inputs a user hands the project: configs, campaign specs, DBC files.

    .venv/bin/python tools/fuzz_inputs.py [--n-values 3] [--seed 1] [--no-runtime]

Each input is a one-key mutation of an example (every numeric key gets inf, -inf, nan, a
huge value, a negative one, a huge integer, a wrong type: a seeded choice of them), a
pathologically nested file, or a DBC edit.  It goes through what a node does with it
(configure, load the DBC, construct the node), what ``uwarm-hil run`` checks before it opens a
bus, and, when accepted, a short run: both nodes in lockstep in one process, then each node
alone as its own process (``-i virtual``, 0.2 s of its real-time loop without privileges;
the config's [realtime] privileges are acquired in a child that exits at once).
Outcome per input:

* ``refused``: a one-line refusal (the node's exit 2) at some stage;
* ``traceback``: anything else raised, or "Traceback" in a node's stderr;
* ``late_refusal``: the launcher's pre-check passed but the node refused (``uwarm-hil run``
  would open the bus and start the nodes, then fail with exit 1);
* ``accepted_bad``: a non-finite or out-of-type value taken silently;
* ``accepted``: the rest (a legal value).

Prints one JSON line per input with ``--verbose`` and a table of counts at the end; runs on
any checkout (put it first on PYTHONPATH to measure an older one).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import subprocess
import sys
import tempfile
from collections import Counter
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
HUGE_INT = 10**18
VALUES: list[tuple[str, Any, bool]] = [  # (label, value, is bad whatever the key)
    ("inf", math.inf, True), ("-inf", -math.inf, True), ("nan", math.nan, True),
    ("huge", 1e308, False), ("-huge", -1e308, False), ("negative", -1.0, False),
    ("huge_int", HUGE_INT, False), ("string", "x", True), ("array", [1.0], True),
]


# ------------------------------------------------------------------ a tiny TOML writer
def toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def dump_toml(data: dict[str, Any], prefix: str = "") -> str:
    plain = {k: v for k, v in data.items() if not isinstance(v, dict) or prefix == "!inline"}
    tables = {k: v for k, v in data.items() if isinstance(v, dict)}
    out = [f"{k} = {toml_value(v)}" for k, v in plain.items()]
    for k, v in tables.items():
        name = f"{prefix}.{k}" if prefix else k
        if any(not isinstance(x, dict) for x in v.values()) or not v:
            out.append(f"\n[{name}]")
        out.append(dump_toml(v, name))
    return "\n".join(out) + "\n"


def numeric_paths(data: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    if isinstance(data, dict):
        return [p for k, v in data.items() for p in numeric_paths(v, (*path, k))]
    if isinstance(data, list):
        return [p for i, v in enumerate(data[:1]) for p in numeric_paths(v, (*path, i))]
    if isinstance(data, bool) or not isinstance(data, int | float):
        return []
    return [path]


def mutated(data: Any, path: tuple[Any, ...], value: Any) -> Any:
    data = json.loads(json.dumps(data))  # deep copy of plain data
    node = data
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return data


# ------------------------------------------------------------------ stages
class Refused(Exception):
    """A one-line refusal (what a node turns into exit 2)."""


def guarded(step: Callable[[], Any]) -> Any:
    from uwarm_common.codec import DbcError
    from uwarm_common.config import ConfigError

    try:
        return step()
    except (ConfigError, DbcError, ValueError) as exc:  # as cli_support.config_guard
        raise Refused(str(exc).splitlines()[0] if str(exc) else type(exc).__name__) from None


def launcher_precheck(ctrl_argv: list[str], plant_argv: list[str]) -> str:
    """'' if ``uwarm-hil run``'s pre-check passes (the checkout's own one)."""
    from uwarm_hil.launch.bus_policy import Refused
    from uwarm_hil.launch.precheck import check_nodes  # the checkout's launcher's own check

    try:
        check_nodes(ctrl_argv, plant_argv, Refused)
    except Refused as exc:
        return str(exc)
    except SystemExit:
        return "argparse"
    return ""


def build_node(role: str, argv: list[str]) -> tuple[Any, Any]:
    """configure + DBC + constructor on a private virtual bus, as the node; (cfg, codec)."""
    import uuid

    import can

    from controller import cli as ccli
    from plant_emulator import cli as pcli
    from uwarm_common.codec import load_codec

    module = ccli if role == "controller" else pcli
    args = module.build_parser().parse_args(argv)
    args.run_dir = None
    cfg = guarded(lambda: module.configure(args))
    codec = guarded(lambda: load_codec(cfg.dbc or None))
    bus = can.Bus(interface="virtual", channel=uuid.uuid4().hex)
    try:
        guarded(lambda: module.make_node(args, cfg, codec, bus))
    finally:
        bus.shutdown()
    return cfg, codec


def lockstep_pair(ctrl_cfg: Any, plant_cfg: Any) -> None:
    from uwarm_hil.simulation.inprocess import run_lockstep_virtual

    _, pnode = run_lockstep_virtual(ctrl_cfg, plant_cfg, 0.05, timeout=60)
    if not all(math.isfinite(v) for v in pnode.plant.x):
        raise Refused("diverged")


def node_alone(role: str, config: Path, work: Path) -> str:
    """The node as its own process, 0.2 s of its real-time loop on a virtual bus, without
    real-time privileges (no lock needed; ``realtime_privileges`` is tried separately):
    its stderr."""
    module = "controller.cli" if role == "controller" else "plant_emulator.cli"
    argv = [sys.executable, "-m", module, "-i", "virtual", "--duration", "0.2", "--run-dir",
            str(work / f"run-{role}"), "--config", str(config), "--no-realtime"]
    r = subprocess.run(argv, capture_output=True, text=True, timeout=120, cwd=work)
    return r.stderr


def privileges_alone(cfg: object) -> None:
    """``acquire_realtime`` with the config's [realtime], in a child that exits at once (as
    root it gets SCHED_FIFO for a moment only): raises what it raised."""
    import multiprocessing

    from uwarm_common.timing import acquire_realtime

    def child(q: Any) -> None:
        try:
            acquire_realtime(cfg.realtime)  # type: ignore[attr-defined]
            q.put("")
        except BaseException as exc:
            q.put(f"{type(exc).__name__}: {exc}")

    ctx = multiprocessing.get_context("fork")
    q = ctx.Queue()
    p = ctx.Process(target=child, args=(q,))
    p.start()
    p.join(30)
    err = q.get(timeout=5) if not q.empty() else ""
    if err:
        raise RuntimeError(err)


# ------------------------------------------------------------------ one input
def _refusal(precheck: str, build: Callable[[], object]) -> str | None:
    """Who refused an input: the launcher's check (``precheck``: its refusal, if any) and
    the node's own build; None when both took it."""
    try:
        build()
    except (Refused, SystemExit):
        return "refused" if precheck else "late_refusal"
    return "refused" if precheck else None


def judge_node_config(role: str, path: Path, bad: bool, work: Path, runtime: bool) -> str:
    from controller.config import ControllerConfig
    from plant_emulator.node import PlantNodeConfig

    flag = ["--config", str(path)]
    ctrl_argv = flag if role == "controller" else []
    plant_argv = flag if role == "plant" else []
    built: list[Any] = []
    verdict = _refusal(launcher_precheck(ctrl_argv, plant_argv),
                       lambda: built.append(build_node(role, flag)[0]))
    if verdict:
        return verdict
    cfg = built[0]
    # the launcher would start the nodes now
    if runtime:
        try:
            if role == "controller":
                lockstep_pair(cfg, PlantNodeConfig())
            else:
                lockstep_pair(ControllerConfig(), cfg)
        except Refused:
            return "accepted_bad"  # diverged silently
        privileges_alone(cfg)
        err = node_alone(role, path, work)
        if "Traceback" in err:
            return "traceback"
        if err.strip().startswith("error:") or "\nerror:" in err:
            return "late_refusal"
    return "accepted_bad" if bad else "accepted"


def judge_spec(path: Path, bad: bool, runtime: bool) -> str:
    from uwarm_hil.experiments.campaigns.spec import load_spec

    try:
        spec = guarded(lambda: load_spec(path))
    except Refused:
        return "refused"
    if runtime:
        from uwarm_hil.experiments.campaigns.runner import run_chunk

        for i in range(min(spec.n, 3)):
            spec.case(i)
        run_chunk(replace(spec, duration_s=0.05), 0, min(spec.n, 2), engine="python")
    return "accepted_bad" if bad else "accepted"


def judge_dbc(path: Path, bad: bool, work: Path, runtime: bool) -> str:
    from controller.config import ControllerConfig
    from plant_emulator.node import PlantNodeConfig

    flag = ["--dbc", str(path)]
    verdict = _refusal(launcher_precheck(flag, flag),
                       lambda: (build_node("controller", flag), build_node("plant", flag)))
    if verdict:
        return verdict
    if runtime:
        try:
            lockstep_pair(ControllerConfig(dbc=str(path)), PlantNodeConfig(dbc=str(path)))
        except Refused:
            return "accepted_bad"
    return "accepted_bad" if bad else "accepted"


def outcome(judge: Callable[[], str]) -> tuple[str, str]:
    try:
        return judge(), ""
    except BaseException as exc:  # the point: anything a user would see as a traceback
        if isinstance(exc, KeyboardInterrupt):
            raise
        return "traceback", f"{type(exc).__name__}: {str(exc)[:120]}"


# ------------------------------------------------------------------ the inputs
def config_inputs(rng: random.Random, n_values: int) -> list[tuple[str, str, dict[str, Any] | str,
                                                                   bool]]:
    """(kind, label, data or raw text, is bad whatever the key)."""
    import tomllib

    out: list[tuple[str, str, dict[str, Any] | str, bool]] = []
    bases = {"controller": tomllib.loads((ROOT / "controller.example.toml").read_text()),
             "plant": tomllib.loads((ROOT / "plant.example.toml").read_text()),
             "campaign": tomllib.loads((ROOT / "campaign.example.toml").read_text())}
    bases["plant"]["plant"]["arm"].update(r1=0.04, rho=1025.0, cd1=1.1, kc1=0.2, kv1=0.3,
                                          g=9.81, added_mass_scale=1.0)
    bases["plant"]["plant"]["torque_limit"] = 0.0
    bases["controller"].update(velocity_start_bandwidth_hz=0.0, velocity_start_s=0.2,
                               command_latency_us=240.0)
    bases["controller"]["nominal"].update(m1=5.0, l1=0.5)
    bases["campaign"]["campaign"].update(chunk_size=0)
    bases["campaign"]["plant"]["l1"] = {"dist": "uniform", "low": 0.9, "high": 1.1}
    for kind, base in bases.items():
        for path in numeric_paths(base):
            for label, value, bad in rng.sample(VALUES, n_values):
                name = ".".join(map(str, path))
                out.append((kind, f"{name} = {label}", mutated(base, path, value), bad))
    # inputs only the node's constructor refuses (keys, DBC against the profile or limits)
    open_key = Path(tempfile.gettempdir()) / "uwarm-fuzz-open.key"
    open_key.write_bytes(bytes(range(16)))
    open_key.chmod(0o644)
    fd_dbc = ROOT / "dbc" / "uwarm_fd_secoc.dbc"
    for kind in ("controller", "plant"):
        out.append((kind, "key_file missing", 'key_file = "/nonexistent/uwarm.key"\n', True))
        out.append((kind, "key_file mode 644", f'key_file = "{open_key}"\n', True))
        out.append((kind, "dbc = the FD profile's, no --fd", f'dbc = "{fd_dbc}"\n', True))
        out.append((kind, "key_file = a directory", 'key_file = "/tmp"\n', True))
    out.append(("controller", "tau_max above the DBC range",
                "[law]\ntau_max = [70.0, 70.0]\n", True))
    deep = "x = " + "[" * 3000 + "]" * 3000 + "\n"
    for kind in ("controller", "plant", "campaign"):
        out.append((kind, "3000-deep array", deep, True))
        out.append((kind, "40-deep array", "x = " + "[" * 40 + "]" * 40 + "\n", True))
    return out


def dbc_inputs(rng: random.Random, n_random: int) -> list[tuple[str, str, bool]]:
    """(label, DBC text, is bad)."""
    text = (ROOT / "dbc" / "uwarm.dbc").read_text()
    t1 = 'SG_ TorqueCmd_Joint1 : 16|16@1- (0.002,0) [-60|60]'
    e1 = 'SG_ Encoder_Joint1 : 16|24@1- (1,0) [-8388607|8388607]'
    edits = [
        ("torque range +-40 < tau_max 50", t1, t1.replace("[-60|60]", "[-40|40]")),
        ("off-grid range end", t1, t1.replace("[-60|60]", "[-60.001|60]")),
        ("off-grid range end (inner)", t1, t1.replace("[-60|60]", "[-59.9999|60]")),
        ("negative scale", t1, t1.replace("(0.002,0)", "(-0.002,0)")),
        ("negative encoder scale", e1, e1.replace("(1,0)", "(-1,0)")),
        ("scale 0", t1, t1.replace("(0.002,0)", "(0,0)")),
        ("range wider than the field", t1, t1.replace("[-60|60]", "[-70|70]")),
        ("signal beyond the DLC", t1, t1.replace("16|16@1-", "60|16@1-")),
        ("overlapping signals", t1, t1.replace("16|16@1-", "8|16@1-")),
        ("big-endian", t1, t1.replace("@1-", "@0-")),
        ("min > max", t1, t1.replace("[-60|60]", "[60|-60]")),
        ("no E2EDataID", 'BA_DEF_ BO_ "E2EDataID" INT 0 65535;',
         'BA_DEF_ BO_ "E2EDataIX" INT 0 65535;'),
        ("no counts per rev", 'BA_DEF_ SG_ "EncoderCountsPerRev"', 'BA_DEF_ SG_ "EncoderCPR"'),
        ("missing TorqueCmd_Enable", "TorqueCmd_Enable", "TorqueCmd_On"),
        ("DLC 9", "BO_ 256 TORQUE_COMMAND: 8", "BO_ 256 TORQUE_COMMAND: 9"),
    ]
    out = []
    for label, old, new in edits:
        if old in text:
            out.append((label, text.replace(old, new, 1), True))
    body = text.encode()
    for i in range(n_random):
        b = bytearray(body)
        for _ in range(rng.randint(1, 4)):
            pos = rng.randrange(len(b))
            b[pos] = rng.choice(b"0123456789-.|@()[]+,; ")
        out.append((f"random edit {i}", b.decode(errors="replace"), False))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n-values", type=int, default=3, help="mutations per numeric key (3)")
    ap.add_argument("--n-random-dbc", type=int, default=40)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--no-runtime", action="store_true", help="no runs, only the checks")
    ap.add_argument("--verbose", action="store_true")
    args = ap.parse_args()
    import logging

    logging.getLogger("can").setLevel(logging.ERROR)
    rng = random.Random(args.seed)
    counts: Counter[tuple[str, str]] = Counter()
    tracebacks: list[str] = []
    runtime = not args.no_runtime
    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        os.environ.pop("UWARM_KEY_FILE", None)
        import contextlib
        import io

        cases: list[tuple[str, str, Callable[[], str]]] = []
        for i, (kind, label, data, bad) in enumerate(config_inputs(rng, args.n_values)):
            path = work / f"in{i}.toml"
            path.write_text(data if isinstance(data, str) else dump_toml(data))
            if kind == "campaign":
                cases.append((kind, label, lambda p=path, b=bad: judge_spec(p, b, runtime)))
            else:
                cases.append((kind, label, lambda k=kind, p=path, b=bad:
                              judge_node_config(k, p, b, work, runtime)))
        for i, (label, text, bad) in enumerate(dbc_inputs(rng, args.n_random_dbc)):
            path = work / f"in{i}.dbc"
            path.write_text(text)
            cases.append(("dbc", label, lambda p=path, b=bad: judge_dbc(p, b, work, runtime)))
        for kind, label, judge in cases:
            with contextlib.redirect_stderr(io.StringIO()):
                result, why = outcome(judge)
            counts[(kind, result)] += 1
            if result == "traceback":
                tracebacks.append(f"{kind}: {label}: {why}")
            if args.verbose:
                print(json.dumps({"kind": kind, "input": label, "outcome": result, "why": why}),
                      flush=True)
    kinds = sorted({k for k, _ in counts})
    results = ("refused", "traceback", "late_refusal", "accepted_bad", "accepted")
    print(f"| input | {' | '.join(results)} | total |\n|---|{'---|' * (len(results) + 1)}")
    for k in kinds:
        row = [counts[(k, r)] for r in results]
        print(f"| {k} | {' | '.join(map(str, row))} | {sum(row)} |")
    tot = [sum(counts[(k, r)] for k in kinds) for r in results]
    print(f"| all | {' | '.join(map(str, tot))} | {sum(tot)} |")
    for t in tracebacks:
        print("traceback:", t)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
