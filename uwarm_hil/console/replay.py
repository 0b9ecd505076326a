"""``uwarm-hil monitor --replay RUN/bus.log``: a recorded bus played into the same page.

A thread feeds the log's frames (in the order of their receive stamps) to the same model
the live console reads the bus into, at the log's own pace times ``--speed``; the page can
pause it, step it (``--step`` seconds of the log a click) and change the speed.  The model
and the page run on the log's clock (``ReplayClock.now``): rates, bus load and the plots'
time axis are the recorded run's.  The replay starts when the first page connects (so the
page sees it from its first frame) and stays at the log's end when it is played out.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import can

from uwarm_hil.console.worker import Worker

SPEEDS = (0.1, 0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 50.0)  # the page's choices (any is accepted)


class ReplayClock:
    """Log time: ``at`` when paused, else advancing at ``speed`` from where it was."""

    def __init__(self, start: float, end: float, speed: float) -> None:
        self.start, self.end, self.speed = start, end, speed
        self._lock = threading.Lock()
        self._at = start  # log time when last anchored
        self._wall: float | None = None  # wall time of that anchor; None: paused
        self.started = False

    def now(self) -> float:
        with self._lock:
            return self._now()

    def _now(self) -> float:
        if self._wall is None:
            return self._at
        return min(self.end, self._at + (time.monotonic() - self._wall) * self.speed)

    @property
    def paused(self) -> bool:
        return self._wall is None

    def run(self) -> None:
        with self._lock:
            self.started = True
            if self._wall is None:
                self._wall = time.monotonic()

    def pause(self) -> None:
        with self._lock:
            self._at, self._wall = self._now(), None

    def step(self, seconds: float) -> None:
        """Paused ``seconds`` further on (a running replay is paused first)."""
        with self._lock:
            self.started = True
            self._at, self._wall = min(self.end, self._now() + seconds), None

    def set_speed(self, speed: float) -> None:
        with self._lock:
            if self._wall is not None:
                self._at, self._wall = self._now(), time.monotonic()
            self.speed = speed


class Replayer(Worker):
    """The log's frames to ``feed`` as the clock reaches their stamps, in a thread."""

    name = "console-replay"

    def __init__(self, messages: list[can.Message], feed: Any, speed: float,
                 step_s: float) -> None:
        self.messages, self.feed, self.step_s = messages, feed, step_s
        t0 = messages[0].timestamp if messages else 0.0
        t1 = messages[-1].timestamp if messages else 0.0
        self.clock = ReplayClock(t0, t1, speed)
        self.fed = 0
        super().__init__()

    def _run(self) -> None:
        msgs, n = self.messages, len(self.messages)
        while not self._stop.is_set():
            now = self.clock.now()
            while self.fed < n and msgs[self.fed].timestamp <= now:
                self.feed(msgs[self.fed])
                self.fed += 1
            self._stop.wait(0.002)

    def control(self, action: str, value: float | None = None) -> None:
        """The page's replay buttons: play, pause, step, speed (ValueError if unknown)."""
        if action == "play":
            self.clock.run()
        elif action == "pause":
            self.clock.pause()
        elif action == "step":
            self.clock.step(self.step_s)
        elif action == "speed" and value is not None and 0.01 <= value <= 1000:
            self.clock.set_speed(float(value))
        else:
            raise ValueError(f"unknown replay action {action!r} (play, pause, step, "
                             "speed 0.01..1000)")

    def state(self) -> dict[str, Any]:
        c = self.clock
        at = c.now()
        return {"at_s": round(at - c.start, 3), "length_s": round(c.end - c.start, 3),
                "speed": c.speed, "paused": c.paused, "started": c.started,
                "frames": self.fed, "of": len(self.messages),
                "done": self.fed >= len(self.messages)}

