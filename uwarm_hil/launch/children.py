"""The two nodes' command lines, as the launcher will start them, checked here first: the
law and model each will run, the safety limits (flag, else config, else the demo's) and the
operator key each checks commands with."""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

from uwarm_common.bus import bus_flags
from uwarm_common.codec import DbcError, load_codec
from uwarm_common.config import ConfigError, load_toml
from uwarm_common.secoc import KEY_ENV
from uwarm_hil.launch.bus_policy import Refused

NODE_DEFAULT_LIMITS = {"feedback_timeout_periods": 3, "watchdog_ms": 20.0}
# The demo's limits where neither a flag nor a node config sets one.  Measured: at the
# nodes' own limits a 10 s run at load 5 faulted FEEDBACK_STALE after 0.2 s ACTIVE on plant
# stalls of 2-3 ms (the controller's own stalls no longer count as plant silence, and the
# plant's own stalls no longer count as controller silence; what is left is one node
# running while the other does not, which a shared 2-core VM does for a few ms).
DEMO_LIMITS = {"feedback_timeout_periods": 50, "watchdog_ms": 50.0}
# the plant runs from before the controller is ACTIVE until after it stopped: room in its
# logs for the run and about this much around it (a longer start only grows a log then)
PLANT_LOG_MARGIN_S = 5.0


def child_commands(args: argparse.Namespace, bus_cfg: dict[str, Any], run_dir: Path
                   ) -> tuple[list[str], list[str]]:
    common = [*bus_flags(bus_cfg), "--run-dir", str(run_dir)]
    if args.no_realtime:
        common.append("--no-realtime")
    # limits: a flag given here, else the node's config file, else the node's default
    # a flag given here, else the node's config file, else the demo's default
    # (resolve_law_and_model): the law and model are passed unless a config names them
    ctrl = [*(["--law", args.law] if _passed(args, "law") else []), "--enable-on-start",
            *common]
    plant = [*(["--model", args.model] if _passed(args, "model") else []), *common]
    feedback_timeout, watchdog_ms = args.feedback_timeout, args.watchdog_ms
    if feedback_timeout is None and not _sets(args.controller_config,
                                              "feedback_timeout_periods"):
        feedback_timeout = DEMO_LIMITS["feedback_timeout_periods"]
    if watchdog_ms is None and not _sets(args.plant_config, "watchdog_ms"):
        watchdog_ms = DEMO_LIMITS["watchdog_ms"]
    if feedback_timeout is not None:
        ctrl += ["--feedback-timeout", str(feedback_timeout)]
    if watchdog_ms is not None:
        plant += ["--watchdog-ms", str(watchdog_ms)]
    if args.lockstep:  # the plant ends the run; in real time the launcher does
        ctrl.append("--lockstep")
        plant += ["--lockstep", "--duration", str(args.duration)]
    else:  # room in its logs before its loop: the run, its start and its stop
        plant += ["--log-room-s", str(args.duration + PLANT_LOG_MARGIN_S)]
    if args.no_phase_lock:
        ctrl.append("--no-phase-lock")
    if args.profile != "dbc":
        ctrl += ["--profile", args.profile]
        plant += ["--profile", args.profile]
    if args.profile == "cia402":  # the drives start after the controller: within our bound
        ctrl += ["--boot-timeout", str(args.startup_timeout)]
    if args.key_file:  # a path: the key itself is never on a command line (ps shows those)
        key_file = str(Path(args.key_file).resolve())
        ctrl += ["--key-file", key_file]
        plant += ["--key-file", key_file]
    if args.fd_key_file:
        ctrl += ["--fd-key-file", args.fd_key_file]
        plant += ["--fd-key-file", args.fd_key_file]
    if getattr(args, "secured_classic", False):
        ctrl.append("--secured-classic")
        plant.append("--secured-classic")
    if args.nominal_error is not None:
        ctrl += ["--nominal-error", str(args.nominal_error)]
    if args.drop_rate is not None:
        plant += ["--drop-rate", str(args.drop_rate)]
    if args.current is not None:
        plant += ["--current", str(args.current)]
    if args.controller_config:
        ctrl += ["--config", args.controller_config]
    if args.plant_config:
        plant += ["--config", args.plant_config]
    return ctrl, plant


def resolve_law_and_model(args: argparse.Namespace) -> None:
    """``args.law`` / ``args.model`` as the nodes will run them: the flag, else the node's
    config (``[law] law``, ``[plant] model``), else the demo's default.  A config's law was
    silently overridden by the flag's default before."""
    args.law_from = "flag" if args.law else None
    args.model_from = "flag" if args.model else None
    if not args.law:
        law = _value(args.controller_config, "law", "law")
        args.law, args.law_from = (law, "controller config") if isinstance(law, str) \
            else ("sm_pidfc_exp", "default")
    if not args.model:
        model = _value(args.plant_config, "plant", "model")
        args.model, args.model_from = (model, "plant config") if isinstance(model, str) \
            else ("cylinder", "default")


def _passed(args: argparse.Namespace, name: str) -> bool:
    return bool(getattr(args, name)) and getattr(args, f"{name}_from", "flag") != \
        f"{'controller' if name == 'law' else 'plant'} config"


def _value(config: str | None, section: str, key: str) -> object:
    """``[section] key`` of a node's TOML, or None (a bad file is refused by check_children)."""
    if not config:
        return None
    try:
        table = load_toml(config).get(section)
    except ConfigError:
        return None
    return table.get(key) if isinstance(table, dict) else None


def _sets(config: str | None, key: str) -> bool:
    """Whether a node's TOML sets ``key`` (then it, not the demo, decides)."""
    if not config:
        return False
    try:
        return key in load_toml(config)
    except ConfigError:
        return False  # refused with its reason by check_children


def limits_line(limits: dict[str, Any]) -> str:
    """The limits a run uses, and how they stand against the nodes' defaults."""
    ft, wd = limits["feedback_timeout_periods"], limits["watchdog_ms"]
    d_ft, d_wd = NODE_DEFAULT_LIMITS.values()
    notes = [f"{what} {'looser' if v > d else 'stricter'} than the node default {d:g}"
             for what, v, d in (("feedback timeout", ft, d_ft), ("watchdog", wd, d_wd))
             if v is not None and v != d]
    return (f"safety limits: controller feedback timeout {ft} periods, plant watchdog "
            f"{wd:g} ms" + (f"  ({'; '.join(notes)})" if notes else "  (the nodes' defaults)"))


def check_children(ctrl: list[str], plant: list[str]) -> dict[str, Any]:
    """Parse and configure both nodes here exactly as they will: a mistake is refused
    before any bus is opened, not found in a child's log.  Returns the safety limits they
    will use."""
    from controller import cli as controller_cli
    from plant_emulator import cli as plant_cli

    cfgs = []
    for module, argv in ((controller_cli, ctrl), (plant_cli, plant)):
        ns = module.build_parser().parse_args(argv)  # exits 2 itself on a bad flag
        try:
            cfg = module.configure(ns)
            if cfg.dbc:
                load_codec(cfg.dbc)
        except (ConfigError, DbcError) as exc:
            raise Refused(str(exc)) from None
        except ValueError as exc:
            raise Refused(f"invalid setting: {exc}") from None
        cfgs.append(cfg)
    env_key = os.environ.get(KEY_ENV, "")
    return {"feedback_timeout_periods": getattr(cfgs[0], "feedback_timeout_periods", None),
            "watchdog_ms": getattr(cfgs[1], "watchdog_ms", None),
            # the operator key each node checks commands with: --key-file, else its
            # config's key_file, else $UWARM_KEY_FILE (as the nodes choose)
            "operator_key": {role: (str(Path(k).resolve()) if k else None) for role, k in (
                ("controller", getattr(cfgs[0], "key_file", "") or env_key),
                ("plant", getattr(cfgs[1], "key_file", "") or env_key))}}


def keys_line(keys: dict[str, str | None]) -> str:
    """Which operator key the nodes check ENABLE/RESET with (none: anyone on the bus can)."""
    if len(set(keys.values())) == 1:
        key = next(iter(keys.values()))
        return (f"operator commands: authenticated (key {key}, both nodes)" if key else
                "operator commands: unauthenticated (no --key-file, key_file or "
                f"${KEY_ENV}): anyone on the bus can ENABLE and RESET")
    return "operator commands: " + ", ".join(
        f"{role} {'key ' + k if k else 'unauthenticated'}" for role, k in keys.items())
