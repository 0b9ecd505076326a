"""`uwarm-hil export`: CSV, MF4 and MCAP read back with their own readers (asammdf, mcap),
signal for signal equal to cantools' decode of the same bus.log.

asammdf is not in the dev venv (python-can imports it, when installed, on every
`import can`: ~1 s per node start here), so the MF4 test installs it aside, once per
machine, into a folder of its own (only what the venv lacks: pip resolves against the venv,
then installs those exact versions there, no dependencies), and runs the export and the
read-back in subprocesses with that folder first on their path; nothing else sees it.
"""

from __future__ import annotations

import json
import os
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
ASAMMDF = "asammdf>=8"  # the export extra's requirement (pyproject.toml)
# asammdf's read-back, in the subprocess: every channel group as (message, signal) -> arrays
READ_MF4 = """
import json, sys
import asammdf
import numpy as np
mdf = asammdf.MDF(sys.argv[1])
out, units = {}, {}
for i, group in enumerate(mdf.groups):
    name = group.channel_group.acq_name
    for ch in group.channels:
        if ch.name == "time":
            continue
        sig = mdf.get(ch.name, group=i)
        out[name + "/t"] = sig.timestamps
        out[name + "/" + ch.name] = sig.samples.astype(float)
        units[name + "/" + ch.name] = sig.unit
mdf.close()
np.savez(sys.argv[2], **out)
print(json.dumps({"units": units, "version": asammdf.__version__}))
"""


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


def asammdf_aside() -> Path:
    """A folder holding asammdf and what of its dependencies this venv lacks (installed once
    per machine and Python; later runs find it); skipped if the package registry cannot be
    reached, except in CI, where it fails."""
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    target = cache / "uwarm-hil" / f"asammdf-py{sys.version_info[0]}{sys.version_info[1]}"
    if (target / "asammdf").is_dir() and (target / ".complete").exists():
        return target
    wanted: list[str] = []
    report = target.with_suffix(".report.json")
    report.parent.mkdir(parents=True, exist_ok=True)
    pip = [PY, "-m", "pip", "--disable-pip-version-check", "-q"]
    r = subprocess.run([*pip, "install", "--dry-run", "--report", str(report), ASAMMDF],
                       capture_output=True, text=True, timeout=600)
    if r.returncode == 0:
        wanted = [f"{i['metadata']['name']}=={i['metadata']['version']}"
                  for i in json.loads(report.read_text())["install"]]
        r = subprocess.run([*pip, "install", "--no-deps", "--upgrade", "--target", str(target),
                            *wanted], capture_output=True, text=True, timeout=600)
    if r.returncode != 0:
        why = f"asammdf could not be installed aside: {r.stderr.strip().splitlines()[-1:]}"
        if os.environ.get("CI"):
            pytest.fail(why)
        pytest.skip(why)
    (target / ".complete").write_text("\n".join(wanted) + "\n")
    return target


def test_mf4_reads_back_with_asammdf(run_dir, reference, tmp_path) -> None:
    aside = asammdf_aside()
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(aside), *filter(None, [os.environ.get("PYTHONPATH")])]))
    r = subprocess.run([PY, "-m", "uwarm_hil.cli", "export", str(run_dir), "--format", "mf4"],
                       capture_output=True, text=True, timeout=300, env=env)
    assert r.returncode == 0, r.stderr
    arrays = tmp_path / "mf4.npz"
    r = subprocess.run([PY, "-c", READ_MF4, str(run_dir / "export" / "bus.mf4"), str(arrays)],
                       capture_output=True, text=True, timeout=300, env=env)
    assert r.returncode == 0, r.stderr
    read = json.loads(r.stdout)
    assert read["units"]["TORQUE_COMMAND/TorqueCmd_Joint1"] == "N.m"  # the DBC's unit
    got: dict[str, dict[str, np.ndarray]] = defaultdict(dict)
    with np.load(arrays) as npz:
        for key in npz.files:
            name, sig = key.split("/")
            got[name][sig] = npz[key]
    check_equal(reference, dict(got))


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
