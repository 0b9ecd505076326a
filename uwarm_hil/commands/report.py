"""``uwarm-hil report RUN_DIR``: one self-contained HTML page of a run (or of a paper folder).

Images are embedded (data URIs) so the page can be mailed or archived alone; the PNGs stay
in the folder too.  A small script marks, after load, how many images decoded, which the
headless-browser test reads.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from uwarm_hil.reporting.outdir import writable_folder
from uwarm_hil.reporting.report import NotAReportFolder, folder_kind, render


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dir")


def main(args: argparse.Namespace) -> int:
    run = Path(args.run_dir)
    if not run.is_dir():
        print(f"error: {run}: not a folder", file=sys.stderr)
        return 2
    try:
        folder_kind(run)
    except NotAReportFolder as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    writable_folder(run, "report: run folder")  # report.html and any figures go there
    print(render(run))
    return 0
