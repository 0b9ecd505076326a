"""``uwarm-hil campaign``: spec checks, reproducibility, outputs, --only, Dask = local."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from uwarm_common.config import ConfigError
from uwarm_hil.cli import main
from uwarm_hil.experiments.campaigns import outputs
from uwarm_hil.experiments.campaigns.runner import chunks, run_chunk, run_dask, run_scalar
from uwarm_hil.experiments.campaigns.spec import load_spec, parse_spec

SPEC = """
[campaign]
name = "t"
seed = 4
n = 6
duration_s = 0.3
failure_threshold_percent = 5.0
[law]
law = {choice = ["smc", "sm_pidfc_sign", "sm_pidfc_exp"]}
gain_scale = {dist = "loguniform", low = 0.5, high = 2.0}
[plant]
m1 = {dist = "uniform", low = 0.7, high = 1.3}
cd2 = {dist = "normal", mean = 1.0, sd = 0.2}
[current]
speed = {dist = "uniform", low = 0.0, high = 0.3}
gm_sigma = 0.05
[encoder]
bits = {choice = [12, 20]}
noise_counts = {dist = "uniform", low = 0.0, high = 2.0}
[bus]
drop_rate = {dist = "uniform", low = 0.0, high = 0.05}
[trajectory]
period = {dist = "uniform", low = 5.0, high = 12.0}
"""


@pytest.fixture
def spec_file(tmp_path: Path) -> Path:
    p = tmp_path / "spec.toml"
    p.write_text(SPEC)
    return p


def test_a_scenario_depends_only_on_seed_and_index(spec_file: Path) -> None:
    import tomllib

    data = tomllib.loads(SPEC)
    small = parse_spec(data)
    data["campaign"]["n"] = 5000
    big = parse_spec(data)
    assert small.draw(3) == big.draw(3)
    assert small.draw(3) != small.draw(4)
    data["campaign"]["seed"] = 5
    assert parse_spec(data).draw(3) != small.draw(3)
    p = small.draw(2)
    assert 0.7 <= p["plant.m1"] <= 1.3 and p["encoder.bits"] in (12, 20)
    assert p["plant.m2"] == 1.0  # not in the spec: the nominal value


@pytest.mark.parametrize("bad, message", [
    ("[plant]\nmass = 1.0", "unknown parameter 'mass'"),
    ("[plant]\nm1 = {dist = \"uniform\", low = 1.3, high = 0.7}", "low must be < high"),
    ("[bus]\ndrop_rate = 2.0", "outside the allowed range"),
    ("[law]\nlaw = \"pid\"", "unknown law 'pid'"),
    ("[campaign]\nn = 0", "n = 0: expected 1.."),
    ("[sea]\nx = 1", "unknown section [sea]"),
    ("[plant]\nm1 = {dist = \"beta\", low = 0, high = 1}", "dist = 'beta'"),
])
def test_a_bad_spec_is_one_line_and_exit_2(tmp_path: Path, bad: str, message: str,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(bad + "\n")
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("]", r"\]")):
        load_spec(p)
    assert main(["campaign", str(p)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_campaign_writes_its_folder_and_only_reproduces_a_row(
        spec_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "camp"
    # the plain-Python engine: a worker process compiling the numba kernels cost 141 s of a
    # loaded CI host; the engines' agreement is tested on its own below
    assert main(["campaign", str(spec_file), "--out", str(out), "--workers", "1",
                 "--engine", "python", "--chunk", "3"]) == 0
    rows = outputs.read_table(out)
    assert rows is not None and [r["index"] for r in rows] == list(range(6))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n"] == 6 and len(summary["worst"]) == 6
    assert summary["worst"][0]["command"].endswith(f"--only {summary['worst'][0]['index']}")
    worst = max(r["percent_tracking_error"] for r in rows)
    assert summary["worst"][0]["percent_tracking_error"] == worst
    assert summary["percentiles"]["all"]["percent_tracking_error"]["max"] == worst
    for name in ("distributions.png", "error_vs_tv.png", "sensitivity.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG"
    page = (out / "report.html").read_text()
    assert page.count("data:image/png;base64,") == 3 and "--only" in page
    assert "http" not in page.replace("http-equiv", "")  # self-contained
    capsys.readouterr()
    k = summary["worst"][0]["index"]
    assert main(["campaign", str(spec_file), "--out", str(out), "--only", str(k)]) == 0
    assert "matches the campaign row" in capsys.readouterr().err


def test_scalar_rerun_equals_batch_rows(spec_file: Path) -> None:
    spec = load_spec(spec_file)
    rows = run_chunk(spec, 0, 6).rows
    assert any(r["bus.drop_rate"] > 0 for r in rows)
    for row in rows:
        alone = run_scalar(spec, row["index"])
        for key, v in alone.items():
            if key == "percent_tracking_error":  # accumulated vs pairwise sums
                assert math.isclose(v, row[key], rel_tol=1e-9)
            else:
                assert v == row[key], key


def test_all_five_laws_both_engines_and_the_scalar_rerun_agree() -> None:
    import tomllib

    from uwarm_hil.simulation.batch import jit

    data = tomllib.loads(SPEC)
    data["law"]["law"] = {"choice": ["smc", "sm_pidfc_sign", "sm_pidfc_exp", "smc_boundary",
                                     "sm_pidfc_fixed"]}
    data["campaign"]["n"] = 12
    spec = parse_spec(data)
    rows = run_chunk(spec, 0, spec.n, "python").rows
    assert {r["law.law"] for r in rows} == {"smc", "sm_pidfc_sign", "sm_pidfc_exp",
                                           "smc_boundary", "sm_pidfc_fixed"}
    if jit.AVAILABLE:
        assert run_chunk(spec, 0, spec.n, "numba").rows == rows
    for row in rows:
        if row["law.law"] in ("smc_boundary", "sm_pidfc_fixed"):
            alone = run_scalar(spec, row["index"])
            assert alone["chattering_tv_nm_per_s"] == row["chattering_tv_nm_per_s"]
            assert math.isclose(alone["percent_tracking_error"], row["percent_tracking_error"],
                                rel_tol=1e-9)
            assert alone["max_error_rad"] == row["max_error_rad"]


def test_dask_local_cluster_equals_the_local_run(spec_file: Path) -> None:
    pytest.importorskip("distributed")
    spec = load_spec(spec_file)
    parts = chunks(spec.n, 2, 2)
    local = sorted((r for a, b in parts for r in run_chunk(spec, a, b).rows),
                   key=lambda r: r["index"])
    # processes=False: two in-process workers (spawning worker processes costs seconds here)
    remote = sorted((r for part in run_dask(spec, parts, None, 2, processes=False)
                     for r in part.rows), key=lambda r: r["index"])
    assert remote == local


def test_csv_table_without_pyarrow(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(outputs, "have_pyarrow", lambda: False)
    rows = [{"index": 1, "law.law": "smc", "plant.m1": 0.75, "encoder.bits": 20,
             "percent_tracking_error": math.nan, "diverged": True},
            {"index": 0, "law.law": "sm_pidfc_exp", "plant.m1": 1.25, "encoder.bits": -3,
             "percent_tracking_error": 0.123456789012345, "diverged": False}]
    assert outputs.write_table(rows, tmp_path).name == "scenarios.csv"
    back = outputs.read_table(tmp_path)
    assert back is not None and [r["index"] for r in back] == [0, 1]
    assert back[0] == rows[1]
    assert math.isnan(back[1].pop("percent_tracking_error"))
    assert back[1] == {k: v for k, v in rows[0].items() if k != "percent_tracking_error"}


def test_the_summary_does_not_depend_on_the_order_chunks_finish(
        spec_file: Path, tmp_path: Path) -> None:
    from uwarm_hil.commands.campaign import _report

    out = tmp_path / "camp"
    assert main(["campaign", str(spec_file), "--out", str(out), "--workers", "1",
                 "--engine", "python", "--chunk", "3"]) == 0
    rows = outputs.read_table(out)
    assert rows is not None
    spec = load_spec(spec_file)
    summaries = []
    for name, order in (("in_order", rows), ("reversed", rows[::-1]),
                        ("interleaved", rows[1::2] + rows[::2])):
        folder = tmp_path / name
        folder.mkdir()
        _report(folder, order, spec, str(spec_file), {})
        summaries.append((folder / "summary.json").read_text())
    assert summaries[0] == summaries[1] == summaries[2]
