"""``uwarm-hil results``: recompute RESULTS.md's key numbers and rewrite them, or check them.

Every number registered in ``uwarm_hil.reporting.key_numbers`` is recomputed by the simulation that
produces it (in-process, deterministic, one process), and every table registered in
``uwarm_hil.reporting.key_tables`` is rendered again from its runs (the compare tables, the fair
comparison at its tuned knobs, the spread campaign from its rows after a spot check).  Without
``--check`` the file is rewritten in place with the new numbers; with it the file is left
alone and the command exits 1 naming each stale number (old -> new).  ``--fast``: only the
entries the test suite recomputes.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from uwarm_hil.reporting.key_numbers import KEY_NUMBERS, Runs, check, rewrite
from uwarm_hil.reporting.key_tables import KEY_TABLES, check_tables, rewrite_tables


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--check", action="store_true",
                   help="do not write: exit 1 if a number in the file is stale")
    p.add_argument("--fast", action="store_true",
                   help="only the entries the test suite recomputes (seconds)")
    p.add_argument("--file", default="RESULTS.md",
                   help="the results file; its folder holds configs/ (default: RESULTS.md)")


def main(args: argparse.Namespace) -> int:
    path = Path(args.file)
    if not path.is_file():
        print(f"results: {path} is not a file (run from the project's root or give --file)",
              file=sys.stderr)
        return 2
    entries = tuple(e for e in KEY_NUMBERS if e.fast or not args.fast)
    tables = tuple(e for e in KEY_TABLES if e.fast or not args.fast)
    text = path.read_text()
    runs = Runs(path.resolve().parent)
    findings = check(text, runs, entries) + check_tables(text, runs, tables)
    for f in findings:
        print(f"{'ok   ' if not f.problem else 'STALE'} {f.name}"
              + (f": {f.problem}" if f.problem else ""))
    bad = [f for f in findings if f.problem]
    if args.check:
        print(f"{len(findings) - len(bad)} of {len(findings)} key numbers current",
              file=sys.stderr)
        return 1 if bad else 0
    unplaced = [f for f in bad if not f.problem.startswith("stale")]
    if unplaced:
        print("results: not written: an entry's text is not in the file once", file=sys.stderr)
        return 1
    if any(f.problem.startswith("stale: ") and ": draw " in f.problem for f in bad):
        print("results: not written: the spread campaign's stored rows are not what the code "
              "gives now; run tools/spread_campaign.py again", file=sys.stderr)
        return 1
    new = rewrite_tables(rewrite(text, runs, entries), runs, tables)
    if new != text:
        path.write_text(new)
    print(f"rewrote {len(bad)} of {len(findings)} entries in {path}", file=sys.stderr)
    return 0
