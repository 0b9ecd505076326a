"""A secured CAN FD run's folder (``uwarm-hil run --fd``) read back: replay and the report.

One short lockstep run on the isolated bus; its bus.log holds 16-byte FD frames on the two
1 kHz IDs, classic frames on the others."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.unit.test_report_busload import CLASSIC_8, FD_16_DATA, FD_16_NOMINAL
from uwarm_hil.replay.fd import secured_codec
from uwarm_hil.replay.log import first_responses, read_log, rerun, run_config
from uwarm_hil.reporting.busload_figure import read_bus_load
from uwarm_hil.reporting.report import render

PY = sys.executable
pytestmark = pytest.mark.netns
DURATION_S = 2.0
FD_MESSAGES = ("TORQUE_COMMAND", "ENCODER_FEEDBACK")


@pytest.fixture(scope="module")
def fd_run(isolated, tmp_path_factory) -> tuple[Path, Path]:
    """(run folder, key file) of one ``--fd --lockstep`` run."""
    base = tmp_path_factory.mktemp("fdlog")
    key = base / "fd.key"
    key.write_bytes(bytes(range(16)))
    key.chmod(0o600)
    out = base / "run"
    r = isolated([PY, "-m", "uwarm_hil.cli", "run", "--lockstep", "-i", "udp_multicast",
                  "--fd", "--fd-key-file", str(key), "--duration", str(DURATION_S),
                  "--out", str(out), "--quiet", "--no-realtime"])
    assert r.returncode == 0, r.stdout + r.stderr
    assert json.loads((out / "controller_summary.json").read_text())["secured_fd"]
    return out, key


def _plant_trace(run: Path) -> np.ndarray:
    return np.loadtxt(run / "plant_trace.csv", delimiter=",", skiprows=1)


def _applied_torques(rep) -> np.ndarray:  # type: ignore[no-untyped-def]
    cmd = first_responses(rep)
    return cmd[cmd[:, 5] > 0.5]


def test_an_fd_run_replays_from_its_log_alone(fd_run) -> None:
    """Without the key (E2E CRC only), as the classic replay: the torques are the applied
    ones, the angles the plant's within one count, a re-run of the law gives the torques."""
    run, _ = fd_run
    a = _plant_trace(run)
    rep = read_log(run / "bus.log")
    assert rep.rejected == {}
    assert len(rep.feedback) >= len(a) and len(rep.torque) >= len(a)
    cmd = _applied_torques(rep)[: len(a)]
    assert np.array_equal(cmd[:, 3:5], a[:, 6:8])
    fb = rep.feedback[rep.feedback[:, 6] == 0][: len(a)]
    assert np.abs(fb[:, 4:6] - a[:, 2:4]).max() <= 2 * np.pi / rep.counts_per_rev
    again = rerun(rep, run_config(run / "bus.log"))[: len(a)]
    assert np.abs(again - a[:, 6:8]).max() <= 0.001 + 1e-9  # the DBC's half LSB


def _forge_one_torque(src: Path, dst: Path) -> None:
    """Copy the run's log with the 1000th TORQUE_COMMAND's joint-1 torque raised by 5 N m and
    its E2E CRC made valid again (what a node without the key can do)."""
    codec = secured_codec()["TORQUE_COMMAND"]
    tag = f" {codec.frame_id:03X}##"
    lines = (src / "bus.log").read_text().splitlines(keepends=True)
    seen = 0
    for i, line in enumerate(lines):
        if tag in line:
            seen += 1
            if seen == 1000:
                head, rest = line.split(tag)
                flags, payload = rest[0], rest[1:].split()[0]
                values = [0.0] * len(codec.signals)
                assert codec.decode(bytes.fromhex(payload), values) == 0
                values[codec.index("TorqueCmd_Joint1")] += 5.0
                forged = bytearray(codec.length)
                codec.encode(values, forged)
                lines[i] = f"{head}{tag}{flags}{forged.hex().upper()} R\n"
                break
    dst.mkdir()
    (dst / "bus.log").write_text("".join(lines))
    shutil.copy(src / "controller_summary.json", dst)


def test_with_the_key_every_frame_verifies_and_a_forged_one_does_not(fd_run,
                                                                      tmp_path) -> None:
    run, key_file = fd_run
    key = key_file.read_bytes()
    plain, verified = read_log(run / "bus.log"), read_log(run / "bus.log", key=key)
    assert verified.rejected == {}
    assert np.array_equal(verified.torque, plain.torque)
    assert np.array_equal(verified.feedback, plain.feedback)
    forged = tmp_path / "forged"
    _forge_one_torque(run, forged)
    crc_only = read_log(forged / "bus.log")
    assert crc_only.rejected == {}  # the CRC is public: without the key the forgery passes
    changed = np.flatnonzero(np.any(crc_only.torque[:, 3:5] != plain.torque[:, 3:5], axis=1))
    assert changed.tolist() == [999]
    assert crc_only.torque[999, 3] == pytest.approx(plain.torque[999, 3] + 5.0)
    with_key = read_log(forged / "bus.log", key=key)
    assert with_key.rejected == {"torque:BAD_MAC": 1}
    assert len(with_key.torque) == len(plain.torque) - 1
    assert np.array_equal(np.delete(plain.torque, 999, axis=0), with_key.torque)


def _replay_cli(*args: str, env: dict[str, str] | None = None
                ) -> subprocess.CompletedProcess[str]:
    return subprocess.run([PY, "-m", "uwarm_hil.cli", "replay", *args], capture_output=True,
                          text=True, timeout=300,
                          env={**os.environ, **(env or {})})


def test_the_replay_command_verifies_an_fd_run_with_its_key(fd_run, tmp_path) -> None:
    run, key_file = fd_run
    r = _replay_cli(str(run / "bus.log"), "--rerun", "--fd-key-file", str(key_file),
                    "--out", str(tmp_path / "a"))
    assert r.returncode == 0, r.stderr
    result = json.loads((tmp_path / "a" / "replay.json").read_text())
    assert result["secured_fd"]["mac_verified"] is True and result["rejected"] == {}
    assert result["torque_frames"] >= 2000 and result["rerun"]["steps"] >= 2000
    assert result["rerun"]["max_abs_diff_nm"] <= 0.001 + 1e-9
    # the key from $UWARM_FD_KEY_FILE, as the nodes take it
    r = _replay_cli(str(run / "bus.log"), "--out", str(tmp_path / "b"),
                    env={"UWARM_FD_KEY_FILE": str(key_file)})
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "b" / "replay.json").read_text())["secured_fd"][
        "mac_verified"] is True
    # without a key: the CRC only, and replay.json says so
    r = _replay_cli(str(run / "bus.log"), "--out", str(tmp_path / "c"),
                    env={"UWARM_FD_KEY_FILE": ""})
    assert r.returncode == 0, r.stderr
    checked = json.loads((tmp_path / "c" / "replay.json").read_text())["secured_fd"]
    assert checked["mac_verified"] is False and "CRC and ranges only" in checked[
        "frames_checked"]


def test_the_replay_command_refuses_another_key_in_one_line(fd_run, tmp_path) -> None:
    run, _ = fd_run
    other = tmp_path / "other.key"
    other.write_bytes(bytes(range(1, 17)))
    other.chmod(0o600)
    r = _replay_cli(str(run / "bus.log"), "--fd-key-file", str(other), "--out", str(tmp_path))
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "not this run's key" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "replay.json").exists()


def test_the_report_costs_an_fd_run_s_frames_by_their_format(fd_run) -> None:
    """The load per message from the log, against frame counts the launcher's monitor made
    (summary.json) times bit counts written out by hand, per simulated second."""
    run, _ = fd_run
    render(run)
    assert (run / "busload.png").stat().st_size > 10_000
    counts = json.loads((run / "summary.json").read_text())["frames_on_bus"]
    load = read_bus_load(run, DURATION_S)
    assert load is not None
    assert load.fd_frames == sum(counts[m] for m in FD_MESSAGES)
    assert set(load.messages) == set(counts)
    for name, n in counts.items():
        nominal, data = (FD_16_NOMINAL, FD_16_DATA) if name in FD_MESSAGES else (CLASSIC_8, 0)
        for rate in (5e5, 1e6):
            expected = 100 * n * (nominal / rate + data / 2e6) / DURATION_S
            assert load.percent(name, rate) == pytest.approx(expected, rel=1e-12), name
