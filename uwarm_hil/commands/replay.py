"""``uwarm-hil replay RUN/bus.log``: a run rebuilt from its frames alone.

Decodes the candump log with the DBC codec (CRC and counters checked, rejects counted; a
CiA 402 run's PDOs with ``dbc/uwarm_cia402_pdo.dbc``, see ``replay.cia402``; a secured CAN FD
run's streams with ``dbc/uwarm_fd_secoc.dbc``, their MACs verified given the key, see
``replay.fd``) into
the joint angles the plant reported, the torques the controller commanded, and the
encoder -> torque latency as the bus saw it (torque frame time minus the time of the encoder
frame it echoes).  With ``--rerun`` the controller runs open loop against the recorded
feedback, with the run's law or another (``--law``), and the new torques are compared with
the recorded ones: a law change checked offline, no plant and no bus needed.  A real-time
run's periods between samples come from the log's frame times, as the controller counts
them from arrival times; the command latency its model observer was told is not in the log
(the re-run uses none), so there the re-run is close, not bit-exact.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from controller.laws import LAWS
from uwarm_common.cli_support import fail
from uwarm_common.runlog import write_json
from uwarm_common.secoc import KeyFileError
from uwarm_common.timing import percentiles
from uwarm_hil.replay.cia402 import is_cia402_log
from uwarm_hil.replay.fd import frame_check, is_secured_log, replay_key, secured_codec
from uwarm_hil.replay.log import (
    FEEDBACK_COLUMNS,
    TORQUE_COLUMNS,
    first_responses,
    read_log,
    rerun,
    run_config,
)
from uwarm_hil.reporting.outdir import writable_folder


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", help="a bus log (candump bus.log; .asc, .blf, .csv)")
    p.add_argument("--rerun", action="store_true", help="run the controller open loop on it")
    p.add_argument("--law", choices=LAWS, help="law for --rerun (default: the run's)")
    p.add_argument("--out", help="write replay.json and CSVs here (default: next to the log)")
    p.add_argument("--fd-key-file", metavar="FILE",
                   help="a secured CAN FD run's key (default $UWARM_FD_KEY_FILE): verify its "
                        "frames' MACs and freshness; without it only their E2E CRC is checked")


def _unreadable(log: Path, exc: Exception) -> NoReturn:
    reason = (str(exc).splitlines() or [type(exc).__name__])[0]
    fail(f"{log}: not a readable CAN log ({reason}); expected a bus log written by "
         "`uwarm-hil run` (candump .log, .asc, .blf or .csv)")


def main(args: argparse.Namespace) -> int:
    log = Path(args.log)
    if not log.is_file():
        fail(f"{log}: no such log file; expected a bus log (bus.log, .asc, .blf, .csv)")
    out = writable_folder(args.out or log.parent, "--out" if args.out else "replay: folder")
    try:
        secured = not is_cia402_log(log) and is_secured_log(log)
        key, key_file = replay_key(args.fd_key_file, secured)
    except KeyFileError as exc:
        fail(f"{log}: {exc}")
    except Exception as exc:  # python-can's readers raise many types for a non-log file
        _unreadable(log, exc)
    try:
        r = read_log(log, secured_codec() if secured else None, key)
    except Exception as exc:  # python-can's readers raise many types for a non-log file
        _unreadable(log, exc)
    if r.frames == 0:
        fail(f"{log}: no CAN frames in it; expected a bus log written by `uwarm-hil run`")
    bad_mac = sum(n for k, n in r.rejected.items() if k.endswith(":BAD_MAC"))
    if key is not None and bad_mac and not (len(r.feedback) or len(r.torque)):
        fail(f"{log}: no secured frame verified with the key in {key_file} ({bad_mac} failed "
             "their MAC): not this run's key")
    first = first_responses(r)
    result: dict[str, Any] = {
        "frames": r.frames, "feedback_frames": len(r.feedback), "torque_frames": len(r.torque),
        "rejected": r.rejected,
        "latency_us_bus": percentiles(first[:, 6]) if len(first) else {"n": 0},
    }
    if secured:  # only then: a classic run's replay.json keeps its keys
        result["secured_fd"] = {"frames_checked": frame_check(key_file),
                                "mac_verified": key is not None}
    np.savetxt(out / "replay_feedback.csv", r.feedback, delimiter=",", fmt="%.17g",
               header=",".join(FEEDBACK_COLUMNS), comments="")
    np.savetxt(out / "replay_torque.csv", r.torque, delimiter=",", fmt="%.17g",
               header=",".join(TORQUE_COLUMNS), comments="")
    if args.rerun:
        cfg = run_config(log)
        if args.law:
            cfg = replace(cfg, law=replace(cfg.law, law=args.law))
        new = rerun(r, cfg)
        old = first[(first[:, 5] > 0.5) & (first[:, 7] >= 0)][:, 3:5]
        n = min(len(new), len(old))
        diff = new[:n] - old[:n]
        result["rerun"] = {"law": cfg.law.law, "steps": n,
                           "max_abs_diff_nm": float(np.abs(diff).max()) if n else None,
                           "rms_diff_nm": [float(v) for v in np.sqrt(np.mean(diff**2, axis=0))]
                           if n else None}
    write_json(out / "replay.json", result)
    print(json.dumps(result, indent=2))
    print(f"wrote {out}/replay.json, replay_feedback.csv and replay_torque.csv",
          file=sys.stderr)
    return 0
