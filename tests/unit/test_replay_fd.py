"""``uwarm-hil replay``'s reading of the secured CAN FD profile, on logs written here."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from uwarm_common.secoc import KeyFileError
from uwarm_common.secured import SecuredTransmitter
from uwarm_hil.replay.fd import is_secured_log, replay_key, secured_codec
from uwarm_hil.replay.log import read_log

KEY = bytes(range(16))
T0_US = 1_797_226_254_000_000


def _write_fd_log(path: Path, n: int = 20, shift_us: int = 0) -> None:
    """``n`` encoder frames of the secured profile, 1 ms apart, each logged ``shift_us``
    after its sender's clock said it was sent."""
    codec = secured_codec()["ENCODER_FEEDBACK"]
    now = [T0_US]
    tx = SecuredTransmitter(codec, KEY, clock_us=lambda: now[0])
    lines = []
    for k in range(n):
        now[0] = T0_US + 1000 * k
        data = tx.pack()
        t = (now[0] + shift_us) / 1e6
        lines.append(f"({t:.6f}) vcan0 {codec.frame_id:03X}##1{data.hex().upper()} R\n")
    path.write_text("".join(lines))


def test_a_log_without_a_summary_is_recognised_by_its_fd_frames(tmp_path: Path) -> None:
    fd, classic = tmp_path / "fd.log", tmp_path / "classic.log"
    _write_fd_log(fd)
    classic.write_text("(1000.000000) vcan0 101#0011223344556677 R\n")
    assert is_secured_log(fd) and not is_secured_log(classic)


def test_freshness_is_judged_at_the_frame_s_recorded_time(tmp_path: Path) -> None:
    """A day-old log verifies (a live receiver's 1 s window would refuse all of it); a frame
    logged more than the window away from its freshness does not."""
    on_time, late = tmp_path / "on_time.log", tmp_path / "late.log"
    _write_fd_log(on_time, shift_us=300)
    _write_fd_log(late, shift_us=1_500_000)
    ok = read_log(on_time, secured_codec(), KEY)
    assert ok.rejected == {} and len(ok.feedback) == 20
    refused = read_log(late, secured_codec(), KEY)
    assert refused.rejected == {"encoder:REPLAYED": 20} and len(refused.feedback) == 0
    assert len(read_log(late, secured_codec()).feedback) == 20  # CRC only: no freshness check


def test_the_key_flag_on_a_classic_run_is_refused_the_variable_ignored(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    key = tmp_path / "k"
    key.write_bytes(KEY)
    key.chmod(0o600)
    with pytest.raises(KeyFileError, match="classic-profile run"):
        replay_key(str(key), secured=False)
    monkeypatch.setenv("UWARM_FD_KEY_FILE", str(key))
    assert replay_key(None, secured=False) == (None, "")
    assert replay_key(None, secured=True) == (KEY, str(key))


@pytest.mark.parametrize("case", ["classic", "world-readable"])
def test_the_replay_command_refuses_a_bad_key_in_one_line(tmp_path: Path, case: str) -> None:
    key = tmp_path / "k"
    key.write_bytes(KEY)
    key.chmod(0o644 if case == "world-readable" else 0o600)
    log = tmp_path / "bus.log"
    if case == "classic":
        log.write_text("(1000.000000) vcan0 101#0011223344556677 R\n")
        (tmp_path / "controller_summary.json").write_text(json.dumps({"secured_fd": False}))
    else:
        _write_fd_log(log)
    r = subprocess.run([sys.executable, "-m", "uwarm_hil.cli", "replay", str(log),
                        "--fd-key-file", str(key)], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert ("classic-profile run" if case == "classic" else "chmod 600") in r.stderr
