"""The HTML report's numbers and the paper table, without a bus (a synthetic folder)."""

from __future__ import annotations

import json
import re
from pathlib import Path

from uwarm_hil.reporting.numfmt import sig3
from uwarm_hil.reporting.report import render


def test_three_significant_figures_without_exponents() -> None:
    assert [sig3(v) for v in (12.04, 0.1223, 37120.0, 1137.0, 0.0, -3.456, 0.00012345)] == \
        ["12.0", "0.122", "37,100", "1,140", "0", "-3.46", "0.000123"]
    assert sig3(float("nan")) == "-"


def _metrics(error: float, tv: float, violations: int, checked: int) -> dict[str, object]:
    return {"percent_tracking_error": error, "rms_error_rad": [3.05e-4, 2.69e-3],
            "max_error_rad": [4.87e-4, 1.34e-2], "torque_rms_nm": [15.67, 3.18],
            "torque_peak_nm": [20.7, 5.49], "chattering_tv_nm_per_s": tv,
            "torque_hf_power_fraction": 0.9486, "lyapunov_violation_rate": violations / checked,
            "lyapunov_checked": checked, "lyapunov_violations": violations}


def test_paper_folder_renders_its_table_as_html_with_eq27_counts(tmp_path: Path) -> None:
    table = {"smc": _metrics(0.8285, 15393.7, 7, 153),
             "sm_pidfc_exp": _metrics(1.347, 5.55, 1645, 6607)}
    (tmp_path / "table.json").write_text(json.dumps(table))
    (tmp_path / "experiment.json").write_text(json.dumps({
        "definition": "percent_tracking_error = ...", "duration_s": 4.0,
        "measurement": "ideal", "paper_reported_percent": {"smc": 10.0, "sm_pidfc_exp": 0.8},
        "cylinder": table}))
    page = render(tmp_path).read_text()
    assert page.count("<h3>") == 2  # paper and cylinder plants
    rows = re.findall(r"<tr><td>smc</td>(.*?)</tr>", page)
    cells = re.findall(r"<td>(.*?)</td>", rows[0])
    # error %, paper's %, RMS e1/e2 [mrad], ..., TV, TV after 2 s (absent in a table made
    # before it existed: '-'), HF %, violations, checked, rate %
    assert cells[:4] == ["0.829", "10.0", "0.305", "2.69"]
    assert cells[-6:] == ["15,400", "-", "94.9", "7", "153", "4.58"]
    assert "Lyapunov reaching condition" in page
