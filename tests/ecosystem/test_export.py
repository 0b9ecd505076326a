"""`uwarm-hil export`: CSV, MF4 and MCAP read back with their own readers (asammdf, mcap),
signal for signal equal to cantools' decode of the same bus.log."""

from __future__ import annotations

import json
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import can
import cantools
import numpy as np
import pytest

from uwarm_common.codec import DBC_PATH

PY = sys.executable


@pytest.fixture(scope="module")
def run_dir(isolated, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("export") / "run"
    r = isolated([PY, "-m", "uwarm_hil.cli", "run", "--lockstep", "-i", "udp_multicast",
                  "--duration", "1", "--out", str(out), "--quiet", "--no-realtime",
                  "--no-report"])
    assert r.returncode == 0, r.stdout + r.stderr
    return out


@pytest.fixture(scope="module")
def reference(run_dir) -> dict[str, dict[str, np.ndarray]]:
    """cantools' decode of every frame: message -> {"t": times, signal: values}."""
    db = cantools.database.load_file(str(DBC_PATH))
    cols: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    with can.LogReader(str(run_dir / "bus.log")) as reader:
        for msg in sorted(reader, key=lambda m: m.timestamp):
            m = db.get_message_by_frame_id(msg.arbitration_id)
            values = m.decode(msg.data, decode_choices=False)
            cols[m.name]["t"].append(msg.timestamp)
            for k, v in values.items():
                if not k.endswith("_CRC"):
                    cols[m.name][k].append(float(v))
    return {name: {k: np.array(v) for k, v in c.items()} for name, c in cols.items()}


def export(run_dir: Path, fmt: str) -> str:
    r = subprocess.run([PY, "-m", "uwarm_hil.cli", "export", str(run_dir), "--format", fmt],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return r.stdout


def check_equal(ref: dict[str, dict[str, np.ndarray]],
                got: dict[str, dict[str, np.ndarray]]) -> None:
    assert set(got) == set(ref)
    for name, cols in ref.items():
        assert set(got[name]) == set(cols), name
        for sig, values in cols.items():
            np.testing.assert_allclose(got[name][sig], values, rtol=0, atol=1e-9,
                                       err_msg=f"{name}.{sig}")


def test_csv_equals_cantools(run_dir, reference) -> None:
    line = export(run_dir, "csv")
    total = sum(len(c["t"]) for c in reference.values())
    assert line.startswith(f"exported {total} of {total} frames")  # a clean run: all of them
    got = {}
    for path in (run_dir / "export").glob("*.csv"):
        head = path.read_text().splitlines()[0].split(",")
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
        names = ["t" if h == "t [s]" else h.split(" [")[0] for h in head]
        got[path.stem] = {n: data[:, i] for i, n in enumerate(names)}
    check_equal(reference, got)
    head = (run_dir / "export" / "TORQUE_COMMAND.csv").read_text().splitlines()[0]
    assert "TorqueCmd_Joint1 [N.m]" in head  # the DBC's unit


def test_mf4_reads_back_with_asammdf(run_dir, reference) -> None:
    asammdf = pytest.importorskip(
        "asammdf", reason="asammdf is the export extra, not in dev (python-can imports it on "
                          "every `import can`): pip install -e '.[export]'")
    export(run_dir, "mf4")
    mdf = asammdf.MDF(str(run_dir / "export" / "bus.mf4"))
    try:
        got: dict[str, dict[str, np.ndarray]] = {}
        for i, group in enumerate(mdf.groups):
            name = group.channel_group.acq_name
            sigs = [ch.name for ch in group.channels if ch.name != "time"]
            cols = {s: mdf.get(s, group=i) for s in sigs}
            first = next(iter(cols.values()))
            got[name] = {"t": first.timestamps, **{s: v.samples.astype(float)
                                                  for s, v in cols.items()}}
            assert cols["TorqueCmd_Joint1"].unit == "N.m" if name == "TORQUE_COMMAND" else True
    finally:
        mdf.close()
    check_equal(reference, got)


def test_mcap_reads_back_with_the_mcap_reader(run_dir, reference) -> None:
    reader_mod = pytest.importorskip("mcap.reader")
    export(run_dir, "mcap")
    cols: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    with (run_dir / "export" / "bus.mcap").open("rb") as fh:
        reader = reader_mod.make_reader(fh)
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            body = json.loads(message.data)
            assert channel.topic == f"/can/{schema.name}"
            for k, v in body.items():
                cols[schema.name][k].append(v)
            assert message.log_time == round(body["t"] * 1e9)
    got = {n: {k: np.array(v) for k, v in c.items()} for n, c in cols.items()}
    check_equal(reference, got)
