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
from dataclasses import dataclass, field
from pathlib import Path

from uwarm_common.cli_support import add_version

FORMATS = ("csv", "mf4", "mcap")


@dataclass
class Table:
    name: str
    signals: tuple[str, ...]
    units: tuple[str, ...]
    times: list[float] = field(default_factory=list)
    rows: list[list[float]] = field(default_factory=list)


@dataclass
class Decoded:
    tables: dict[str, Table]
    frames: int
    left_out: dict[str, int]  # "MESSAGE:REASON" (or "unknown ID") -> frames


def decode_log(log: Path) -> Decoded:
    from uwarm_common.codec import Status, load_codec
    from uwarm_common.observer import StreamObserver
    from uwarm_hil.bus.buslog import messages_in_stamp_order
    from uwarm_hil.replay.fd import LogClock

    codec = load_codec()
    clock = LogClock()
    obs = StreamObserver(codec, None, clock)
    tables = {m.name: Table(m.name, m.signal_names, tuple(s.unit for s in m.signals))
              for m in codec.messages.values()}
    streams = {obs.feedback_id: obs.rx_feedback, obs.torque_id: obs.rx_torque}
    left: dict[str, int] = {}
    frames = 0
    for msg in messages_in_stamp_order(log):
        frames += 1
        clock.at(msg.timestamp)
        mc = codec.by_id.get(msg.arbitration_id)
        if mc is None or msg.is_error_frame or msg.is_remote_frame:
            left["unknown ID or not a data frame"] = left.get(
                "unknown ID or not a data frame", 0) + 1
            continue
        rx = streams.get(msg.arbitration_id)
        if rx is not None:
            before = list(rx.rejected)
            obs.accept(msg)
            bad = [i for i, (a, b) in enumerate(zip(before, rx.rejected, strict=True)) if b > a]
            values = None if bad else list(rx.values)
            status = Status(bad[0]) if bad else Status.OK
        else:
            obs.accept(msg)  # the challenge frames synchronise the streams
            values = [0.0] * len(mc.signal_names)
            status = Status(mc.decode(msg.data, values))
        if status != Status.OK or values is None:
            k = f"{mc.name}:{status.name}"
            left[k] = left.get(k, 0) + 1
            continue
        t = tables[mc.name]
        t.times.append(msg.timestamp)
        t.rows.append(values)
    return Decoded({k: t for k, t in tables.items() if t.times}, frames, left)


def write_csv(d: Decoded, out: Path) -> list[Path]:
    paths = []
    for t in d.tables.values():
        path = out / f"{t.name}.csv"
        head = ["t [s]", *(f"{s} [{u}]" if u else s for s, u in zip(t.signals, t.units,
                                                                    strict=True))]
        lines = [",".join(head)]
        lines += [",".join(repr(v) for v in (ts, *row)) for ts, row in zip(t.times, t.rows,
                                                                           strict=True)]
        path.write_text("\n".join(lines) + "\n")
        paths.append(path)
    return paths


def write_mf4(d: Decoded, out: Path) -> list[Path]:
    import numpy as np
    from asammdf import MDF, Signal

    mdf = MDF(version="4.10")
    for t in d.tables.values():
        times = np.array(t.times)
        data = np.array(t.rows).reshape(len(t.times), len(t.signals))
        mdf.append([Signal(data[:, i], times, name=s, unit=u)
                    for i, (s, u) in enumerate(zip(t.signals, t.units, strict=True))],
                   acq_name=t.name, comment=f"{t.name} decoded from the run's bus.log")
    path = out / "bus.mf4"
    mdf.save(path, overwrite=True)
    mdf.close()
    return [path]


def write_mcap(d: Decoded, out: Path) -> list[Path]:
    from mcap.writer import Writer

    path = out / "bus.mcap"
    with path.open("wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="uwarm-hil export")
        for t in d.tables.values():
            schema = {"type": "object", "title": t.name, "properties": {
                "t": {"type": "number", "description": "bus time [s]"},
                **{s: {"type": "number", "description": f"[{u}]" if u else ""}
                   for s, u in zip(t.signals, t.units, strict=True)}}}
            sid = w.register_schema(name=t.name, encoding="jsonschema",
                                    data=json.dumps(schema).encode())
            cid = w.register_channel(topic=f"/can/{t.name}", message_encoding="json",
                                     schema_id=sid)
            for seq, (ts, row) in enumerate(zip(t.times, t.rows, strict=True)):
                body = {"t": ts, **dict(zip(t.signals, row, strict=True))}
                ns = round(ts * 1e9)
                w.add_message(channel_id=cid, log_time=ns, publish_time=ns, sequence=seq,
                              data=json.dumps(body).encode())
        w.finish()
    return [path]


WRITERS = {"csv": write_csv, "mf4": write_mf4, "mcap": write_mcap}


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="a run's bus decoded to CSV, MF4 (asammdf) or MCAP",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_version(p)
    p.add_argument("run", help="a run folder (with bus.log)")
    p.add_argument("--format", choices=FORMATS, default="csv")
    p.add_argument("--out", help="folder for the files (default RUN/export)")
    p.set_defaults(func=main)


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
