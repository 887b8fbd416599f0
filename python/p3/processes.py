"""p3's process pools: demonstrations recorded in parallel, sweep and benchmark units, the quickstart's
second training. Workers are fresh interpreters ("spawn", not forks: the parent may hold rayon's and
torch's threads) sized by the cores this process may use, and they end with their parent, so that a
killed `p3 sweep` or `p3 benchmark` leaves no training running on (its units resume from their
checkpoints when the command is run again)."""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor

__all__ = ["spawn_pool", "usable_cores"]


def usable_cores() -> int:
    """The cores this process may run on (its affinity, which a container or `taskset` may limit), not
    the host's: the default number of workers, and the threads they split between them."""
    try:
        return len(os.sched_getaffinity(0)) or 1
    except AttributeError:  # no affinity on macOS and Windows
        return os.cpu_count() or 1


def _end_with_parent(parent: int, initializer: Callable | None, initargs: tuple) -> None:
    """A worker's first call: ask Linux to send SIGTERM when the parent dies (prctl's
    PR_SET_PDEATHSIG), and end at once if it already has; then the pool's own initializer."""
    if sys.platform.startswith("linux"):
        import ctypes

        pr_set_pdeathsig = 1
        ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM, 0, 0, 0)
        if os.getppid() != parent:  # orphaned before the request was made
            os._exit(1)
    if initializer is not None:
        initializer(*initargs)


def spawn_pool(workers: int, initializer: Callable | None = None, initargs: tuple = ()) -> ProcessPoolExecutor:
    """A process pool of `workers` fresh interpreters that end with this process."""
    context = multiprocessing.get_context("spawn")
    return ProcessPoolExecutor(workers, mp_context=context, initializer=_end_with_parent, initargs=(os.getpid(), initializer, initargs))
