"""A run's bus decoded as a passive node decodes it, and written to CSV, MF4 or MCAP."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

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


