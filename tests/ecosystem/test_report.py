"""The HTML report renders in headless Chromium with every image loaded."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys

import pytest

from uwarm_hil.reporting.report import render

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


@pytest.fixture(scope="module")
def run_dir(isolated, tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "run"
    r = isolated([sys.executable, "-m", "uwarm_hil.cli", "run", "--lockstep", "-i",
                  "udp_multicast", "--duration", "1", "--out", str(out), "--quiet",
                  "--no-realtime"])
    assert r.returncode == 0, r.stdout + r.stderr
    return out


def test_report_has_every_section(run_dir) -> None:
    page = render(run_dir).read_text()
    for section in ("Tracking", "Eq. 27", "Timing [µs]", "Frames", "Faults", "Figures",
                    "Config"):
        assert f"<h2>{section}" in page
    # a control engineer's table, not a dump: mrad, three figures, no Python lists or dicts
    assert "RMS error [mrad]" in page and "rms_error_rad" not in page.split("<h2>Config")[0]
    assert "Lockstep: not real-time timing" in page
    assert not re.search(r"<td>\s*[\[{(]", page), "a raw list or dict in a table cell"
    assert page.count("data:image/png;base64,") >= 5  # tracking, xy, torques, timing, load
    assert (run_dir / "busload.png").stat().st_size > 0


@pytest.mark.skipif(CHROMIUM is None, reason="no chromium (CI installs Debian's chromium)")
def test_report_renders_in_headless_chromium_with_all_images(run_dir, tmp_path) -> None:
    page = render(run_dir)
    profile = tmp_path / "profile"
    dom = subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={profile}", "--dump-dom",
                          page.as_uri()], capture_output=True, text=True, timeout=120)
    loaded = re.search(r'data-loaded="(\d+)"', dom.stdout)
    total = re.search(r'data-total="(\d+)"', dom.stdout)
    assert loaded and total, dom.stdout[-2000:] + dom.stderr[-2000:]
    assert int(total.group(1)) >= 5 and int(loaded.group(1)) == int(total.group(1))
    shot = tmp_path / "report.png"
    subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={profile}", f"--screenshot={shot}",
                    "--window-size=1400,3000", page.as_uri()], capture_output=True,
                   timeout=120)
    assert shot.exists() and shot.stat().st_size > 20_000


def test_bus_log_replays_with_python_can_player(run_dir) -> None:
    """python-can's own player reads our candump log and sends every frame back out."""
    log = run_dir / "bus.log"
    n = sum(1 for line in log.read_text().splitlines() if line.startswith("("))
    r = subprocess.run([sys.executable, "-m", "can.player", "-i", "virtual", "-c", "replay",
                        "--ignore-timestamps", "-v", str(log)], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    played = [ln for ln in r.stdout.splitlines() if "ID:" in ln]
    assert len(played) == n > 1000
