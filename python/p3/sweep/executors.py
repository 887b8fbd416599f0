"""Where units run: a local process pool (the default) or Ray tasks (`--ray`), both yielding
(unit, `run(grid_dict, unit_dict, out, threads)`) as units finish."""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, wait
from dataclasses import asdict
from pathlib import Path

from .._core import P3Error
from .._validate import int_at_least
from ..processes import spawn_pool, usable_cores
from .grid import Unit


def check_pool(workers: int | None, threads: int | None) -> None:
    """Refuses worker and thread counts below one before anything runs."""
    for name, value in (("workers", workers), ("threads per worker", threads)):
        if value is not None:
            int_at_least(value, name, 1)


def _run_pool(run: Callable, grid_dict: dict, todo: list[Unit], out: Path, workers: int, threads: int | None = None):
    """Yields (unit, result) as the units finish on a local process pool. Each worker runs torch on
    `threads` threads, by default the cores split between the workers; a smaller number leaves cores
    to another sweep or benchmark running beside this one."""
    if not todo:
        return
    workers = min(workers, len(todo))
    threads = threads or max(1, usable_cores() // workers)
    with spawn_pool(workers) as pool:
        futures = {pool.submit(run, grid_dict, asdict(u), str(out), threads): u for u in todo}
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in finished:
                yield futures[f], f.result()


def _run_ray(run: Callable, grid_dict: dict, todo: list[Unit], out: Path, address: str | None):
    """Yields (unit, result) as Ray tasks finish, each declaring the CPUs (or GPU) it needs."""
    try:
        import ray
    except ImportError:
        raise P3Error("--ray needs Ray: pip install 'p3[sweep]'") from None
    if not todo:
        return
    ray.init(address=address, ignore_reinit_error=True, log_to_driver=False)
    try:
        import torch

        gpus = 1 if torch.cuda.is_available() else 0
        task = ray.remote(num_cpus=1, num_gpus=gpus)(run)
        refs = {task.remote(grid_dict, asdict(u), str(out.resolve()), 1): u for u in todo}
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for r in ready:
                yield refs[r], ray.get(r)
    finally:
        ray.shutdown()

