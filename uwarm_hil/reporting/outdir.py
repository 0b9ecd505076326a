"""Output folders, checked before any work starts: a command that cannot write its results
says so in one line (exit 2) instead of failing with a traceback after minutes of work."""

from __future__ import annotations

import os
from pathlib import Path

from uwarm_common.config import ConfigError


def writable_folder(path: str | Path, what: str = "--out") -> Path:
    """``path`` created if missing and proven writable (a file made and removed in it)."""
    folder = Path(path)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f".write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise ConfigError(f"{what} {folder}: not writable ({exc.strerror or exc}); expected a "
                          "writable directory") from None
    return folder
