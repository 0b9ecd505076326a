"""A secured CAN FD run's bus.log (``uwarm-hil run --fd``) for ``replay``.

Its two 1 kHz streams are 16-byte FD frames (dbc/uwarm_fd_secoc.dbc): the classic 8 bytes
(E2E CRC, alive counter, signals), a freshness value and a truncated CMAC.  Without the key
the replay checks what anyone can: the E2E CRC and the ranges (a forged frame with a valid
CRC would pass).  With it (``--fd-key-file`` or $UWARM_FD_KEY_FILE) every frame's MAC and
freshness are verified as the receiving node did, the freshness judged against the frame's
recorded time instead of today's clock (the 1 s window of a live receiver would refuse
every frame of a log).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import can

from uwarm_common.codec import Codec, load_codec
from uwarm_common.secoc import KeyFileError, load_key
from uwarm_common.secured import FD_DBC_PATH, FRAME_KEY_ENV, SECURED_MESSAGES

SNIFF_FRAMES = 2000  # a run's first FD frame comes within the first few cycles


def is_secured_log(path: Path) -> bool:
    """The controller's record says so (``secured_fd``); without one, an FD frame among the
    log's first frames."""
    summary = path.parent / "controller_summary.json"
    if summary.exists():
        record = json.loads(summary.read_text())
        if "secured_fd" in record:
            return bool(record["secured_fd"])
    with can.LogReader(str(path)) as reader:
        for i, msg in enumerate(reader):
            if msg.is_fd:
                return True
            if i >= SNIFF_FRAMES:
                break
    return False


def secured_codec() -> Codec:
    return load_codec(FD_DBC_PATH)


def replay_key(flag: str | None, secured: bool) -> tuple[bytes | None, str]:
    """(key, where it came from): the flag, else $UWARM_FD_KEY_FILE; (None, "") without one.
    The flag on a classic run is a mistake (KeyFileError); the variable is then ignored, as
    it may be set for every command of a shell."""
    if flag and not secured:
        raise KeyFileError("--fd-key-file verifies the secured CAN FD profile's frames, but "
                           "this log is of a classic-profile run")
    path = flag or (os.environ.get(FRAME_KEY_ENV, "") if secured else "")
    return (load_key(path), path) if path else (None, "")


class LogClock:
    """The freshness clock of a log's reader: the recorded time of the frame being judged."""

    def __init__(self) -> None:
        self.now_us = 0

    def at(self, timestamp_s: float) -> None:
        self.now_us = round(timestamp_s * 1e6)

    def __call__(self) -> int:
        return self.now_us


def frame_check(key_file: str) -> str:
    """What the replay could verify, in words for replay.json."""
    streams = " and ".join(SECURED_MESSAGES)
    if key_file:
        return (f"{streams}: E2E CRC, freshness (against each frame's recorded time) and "
                f"MAC, with the key in {key_file}")
    return (f"{streams}: E2E CRC and ranges only (no key: a forged frame with a valid CRC "
            f"would pass; give --fd-key-file or ${FRAME_KEY_ENV} to verify the MACs)")
