"""The run folder: its default name (what runs/ says about a run) and its exclusive claim."""

from __future__ import annotations

import argparse
import datetime as dt
import os
import secrets
from pathlib import Path

from uwarm_common.cli_support import probe_writable
from uwarm_hil.launch.bus_policy import Refused


def run_dir_path(args: argparse.Namespace) -> Path:
    """--out, or a new folder under runs/.  The default name carries this process's id and a
    random suffix after the time: two runs started in the same millisecond differ (the id),
    and so does a later run that happens to get a recycled id (the suffix)."""
    if args.out:
        return Path(args.out).resolve()
    stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    # 32 random bits: 50 names drawn in one process in the same second collided in CI with
    # 16 (the birthday bound: 1.9 %); mkdir's exclusive claim is what keeps runs apart
    unique = f"{os.getpid()}-{secrets.token_hex(4)}"
    return Path(f"runs/{stamp}-{run_kind(args)}-{unique}").resolve()


def run_kind(args: argparse.Namespace) -> str:
    """The law, the profile where it is not the DBC's (cia402, fd, secured-classic) and the
    mode: what a folder name in runs/ says about its run."""
    profile = getattr(args, "profile", "dbc")
    if profile == "dbc":
        profile = "fd" if getattr(args, "fd", False) else \
            "secured-classic" if getattr(args, "secured_classic", False) else ""
    mode = "lockstep" if args.lockstep else "realtime"
    return "-".join(p for p in (args.law, profile, mode) if p)


def prepare_run_dir(run_dir: Path, *, fresh: bool) -> None:
    """Create the run folder; ``fresh`` (the default name): it must not exist yet, so no
    run ever writes into another's folder (mkdir is the exclusive claim)."""
    try:
        if fresh:
            run_dir.parent.mkdir(parents=True, exist_ok=True)
            try:
                run_dir.mkdir()  # the exclusive claim
            except FileExistsError:
                raise Refused(f"run folder {run_dir}: already exists (another run made it); "
                              "start again, or name one with --out") from None
        else:
            run_dir.mkdir(parents=True, exist_ok=True)
        probe_writable(run_dir)
    except OSError as exc:
        raise Refused(f"run folder {run_dir}: not writable ({exc.strerror or exc}); expected a "
                      "writable directory (--out)") from None
