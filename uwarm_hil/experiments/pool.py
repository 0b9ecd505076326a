"""Worker pools that Ctrl-C stops at once: the workers ignore SIGINT (a terminal sends it to
the whole process group; each worker would print its own traceback), and the parent, on
KeyboardInterrupt, cancels every job not started and ends the workers still running one (at
its exit Python joined them: a campaign's Ctrl-C came back after 37 s, its chunks' time)."""

from __future__ import annotations

import signal
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from typing import TypeVar

from uwarm_hil.experiments.progress import Progress

J = TypeVar("J")
R = TypeVar("R")


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextmanager
def interruptible_pool(workers: int) -> Iterator[ProcessPoolExecutor]:
    pool = ProcessPoolExecutor(max_workers=workers, initializer=_ignore_sigint)
    try:
        yield pool
    except BaseException:
        # the running jobs' results are not wanted: their workers go now (the executor
        # keeps them in ``_processes`` until shutdown; 3.14 has ``terminate_workers``)
        running = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in running:
            proc.terminate()
        raise
    pool.shutdown()


def map_with_progress(pool: ProcessPoolExecutor, fn: Callable[[J], R], jobs: Sequence[J],
                      what: str = "simulations") -> list[R]:
    """``pool.map(fn, jobs)`` as a list, in order, with a progress line on a terminal."""
    progress = Progress(len(jobs), what, only_on_tty=True)
    futures = [pool.submit(fn, job) for job in jobs]
    for done in as_completed(futures):
        done.result()  # a failed job fails the command now, not after the others
        progress.add()
    return [f.result() for f in futures]
