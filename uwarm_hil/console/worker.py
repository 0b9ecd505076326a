"""A daemon thread with a stop flag: the console's bus reader and its replayer."""

from __future__ import annotations

import threading


class Worker:
    """``_run`` in a thread of its own until ``stop()`` (it checks ``self._stop``)."""

    name = "console-worker"

    def __init__(self) -> None:
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def _run(self) -> None:
        raise NotImplementedError
