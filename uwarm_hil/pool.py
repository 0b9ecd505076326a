"""Worker pools that Ctrl-C stops at once: the workers ignore SIGINT (a terminal sends it to
the whole process group; each worker would print its own traceback), and the parent, on
KeyboardInterrupt, cancels every job not started instead of waiting for all of them."""

from __future__ import annotations

import signal
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextmanager
def interruptible_pool(workers: int) -> Iterator[ProcessPoolExecutor]:
    pool = ProcessPoolExecutor(max_workers=workers, initializer=_ignore_sigint)
    try:
        yield pool
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)  # the running jobs end on their own
        raise
    pool.shutdown()
