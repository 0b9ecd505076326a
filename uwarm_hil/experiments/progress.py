"""A progress line on stderr for the commands that take minutes: bar, count, elapsed time
and ETA, rewritten in place on a terminal.  Standard library only."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """``only_on_tty``: silent when stderr is not a terminal (a log file wants no bars);
    otherwise a plain line per step there."""

    def __init__(self, total: int, what: str = "scenarios", stream: TextIO | None = None,
                 width: int = 30, only_on_tty: bool = False) -> None:
        self.total, self.what, self.width = max(total, 1), what, width
        self.stream = sys.stderr if stream is None else stream
        self.t0 = time.monotonic()
        self.done = 0
        self.tty = self.stream.isatty()
        self.quiet = only_on_tty and not self.tty

    @staticmethod
    def _hms(s: float) -> str:
        s = int(round(s))
        return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"

    def add(self, k: int = 1) -> None:
        self.done += k
        if self.quiet:
            return
        elapsed = time.monotonic() - self.t0
        frac = min(self.done / self.total, 1.0)
        eta = elapsed * (1 - frac) / frac if frac > 0 else float("nan")
        bar = "#" * int(self.width * frac) + "." * (self.width - int(self.width * frac))
        line = (f"[{bar}] {self.done}/{self.total} {self.what} {100 * frac:3.0f} %  "
                f"elapsed {self._hms(elapsed)}  ETA {self._hms(eta) if frac < 1 else '0:00:00'}")
        self.stream.write(("\r" + line) if self.tty else line + "\n")
        if self.tty and self.done >= self.total:
            self.stream.write("\n")
        self.stream.flush()
