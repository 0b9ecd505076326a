"""``uwarm-hil export RUN --format csv|mf4|mcap``: a run's bus, decoded, for other tools.

Every frame of ``RUN/bus.log`` is decoded as a passive node decodes it (the DBC codec: CRC,
DLC and ranges; the 1 kHz streams synchronised on the nodes' challenge frames, as the replay
does); frames that fail are left out and counted.  One table per DBC message, its signals
with the DBC's names and units, the frames' bus times in seconds:

- ``csv``: ``RUN/export/<MESSAGE>.csv`` (a header line ``t [s],<signal> [<unit>],...``);
- ``mf4``: ``RUN/export/bus.mf4``, ASAM MDF 4.10 (asammdf): one channel group per message,
  opened by asammdf's GUI, CANape and other MDF readers;
- ``mcap``: ``RUN/export/bus.mcap``: one JSON channel per message (``/can/<MESSAGE>``, its
  JSON schema with the units), opened by Foxglove and Lichtblick.

asammdf and mcap come with the ``export`` extra (mcap is in ``dev`` too; asammdf is not:
python-can imports it, when installed, on every ``import can``).  CiA 402 and secured runs are
not exported yet (their PDO / secured DBCs): one line, exit 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from uwarm_hil.reporting.export import FORMATS, WRITERS, decode_log


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", help="a run folder (with bus.log)")
    p.add_argument("--format", choices=FORMATS, default="csv")
    p.add_argument("--out", help="folder for the files (default RUN/export)")


def main(args: argparse.Namespace) -> int:
    from uwarm_hil.replay.cia402 import is_cia402_log
    from uwarm_hil.replay.fd import is_secured_log

    run = Path(args.run)
    log = run / "bus.log"
    if not log.is_file():
        print(f"error: {run}: no bus.log; expected a run folder of `uwarm-hil run` (candump "
              "log)", file=sys.stderr)
        return 2
    if is_cia402_log(log) or is_secured_log(log):
        print(f"error: {log}: a CiA 402 or secured run; export reads the DBC profile's runs "
              "only (for now)", file=sys.stderr)
        return 2
    try:
        writer = WRITERS[args.format]
        if args.format != "csv":
            __import__("asammdf" if args.format == "mf4" else "mcap")
    except ImportError as exc:
        print(f"error: --format {args.format} needs {exc.name}: pip install "
              "'uwarm-hil[export]'", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else run / "export"
    out.mkdir(parents=True, exist_ok=True)
    d = decode_log(log)
    paths = writer(d, out)
    kept = sum(len(t.times) for t in d.tables.values())
    print(f"exported {kept} of {d.frames} frames ({len(d.tables)} messages) to "
          f"{', '.join(str(p) for p in paths[:3])}{' ...' if len(paths) > 3 else ''}"
          + (f"; left out: {json.dumps(d.left_out)}" if d.left_out else ""))
    return 0
