"""``uwarm-hil operator``: the OPERATOR node's side of the contract (OPERATOR_COMMAND).

With a key (``--key-file`` or $UWARM_KEY_FILE) a command that can move the arm is answered to
the node's current challenge: read the nonce from its *_CHALLENGE frame, send the MAC'd
command, then wait for the node's *_VERDICT frame about that nonce, whose MAC (the operator
key's) shows it is the node's answer: its refusal, and the controller's state.  Challenge
and status frames are E2E only (anyone can forge them), so they never decide the verdict.  A
verdict frame about our nonce that fails its MAC is reported as forged; without a verified
verdict the tool exits 1 (0 only for a verified acceptance).  Without a key the command goes
out unauthenticated, as before, and the state is printed if the controller reports one in
time (unverified).
"""

from __future__ import annotations

import argparse
import os
import sys

from uwarm_common.bus import add_bus_arguments
from uwarm_common.cli_support import COUNT, add_key_file_argument, open_bus_or_exit
from uwarm_common.codec import load_codec
from uwarm_common.law_ids import LAW_WIRE_IDS
from uwarm_common.secoc import KEY_ENV, KeyFileError, load_key
from uwarm_hil.bus.operator import COMMANDS, OperatorLink, execute


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_bus_arguments(p)
    p.add_argument("command", choices=sorted(COMMANDS))
    p.add_argument("--law", choices=sorted(LAW_WIRE_IDS), default="smc",
                   help="for select-law (the controller accepts it outside ACTIVE only)")
    p.add_argument("--repeat", type=COUNT, default=1, help="unauthenticated: send it this many "
                                                         "times (new counter each; lossy buses)")
    add_key_file_argument(p, default=os.environ.get(KEY_ENV))
    p.add_argument("--timeout", type=float, default=1.0,
                   help="seconds to wait for a challenge and for the verdict (default 1)")


def main(args: argparse.Namespace) -> int:
    command, law = COMMANDS[args.command], LAW_WIRE_IDS[args.law]
    try:
        key = load_key(args.key_file) if args.key_file else None
    except KeyFileError as exc:
        print(f"uwarm-hil operator: {exc}", file=sys.stderr)
        return 2
    bus = open_bus_or_exit(args)
    try:
        return execute(OperatorLink(bus, load_codec(), key), command, law, args.timeout,
                       args.repeat)
    finally:
        bus.shutdown()
