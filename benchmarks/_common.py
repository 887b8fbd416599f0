"""Shared helpers of the benchmarks: timing by the best of several repeats, and the numpy references
that live in the test suite (the same code the Rust results are checked against)."""

from __future__ import annotations

import argparse
import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import numpy_metrics  # noqa: E402
import numpy_reference  # noqa: E402
import scenes  # noqa: E402

__all__ = ["best_time", "check_models_and_workers", "machine", "numpy_metrics", "numpy_reference", "oracle_episode", "report", "scenes", "side_by_side"]


def best_time(fn: Callable[[], object], repeats: int = 7, min_time: float = 0.2) -> float:
    """Best wall time of one call, in seconds, over `repeats` rounds of enough calls to last `min_time`."""
    fn()  # warm up
    t0 = time.perf_counter()
    fn()
    once = max(time.perf_counter() - t0, 1e-9)
    calls = max(1, int(min_time / once))
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - t0) / calls)
    return best


def check_models_and_workers(parser: argparse.ArgumentParser, args: argparse.Namespace, models: dict) -> None:
    """The checks shared by the result scripts: `--models` (comma-separated) names known models and
    `--workers` is at least 1; otherwise the parser's usage error."""
    if args.workers < 1:
        parser.error(f"--workers must be at least 1, got {args.workers}")
    unknown = sorted(set(args.models.split(",")) - set(models))
    if unknown:
        parser.error(f"unknown models {unknown}; choose from {list(models)}")


def machine() -> str:
    """The processor and the vector instructions torch uses on it, e.g. "AMD EPYC (AVX2)": a timing
    means little without it (bf16 training is fast only where the CPU has AMX or AVX-512 BF16)."""
    import platform

    import torch

    name = platform.processor() or platform.machine()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():
        names = [line.split(":", 1)[1].strip() for line in cpuinfo.read_text().splitlines() if line.startswith("model name")]
        name = names[0] if names else name
    return f"{name} ({torch.backends.cpu.get_cpu_capability()})"


def report(name: str, p3_s: float, baseline_s: float, extra: str = "") -> str:
    """Prints and returns one markdown row: name, p3 time, baseline time, speed-up[, extra]."""
    line = f"| {name} | {p3_s * 1e3:.3f} ms | {baseline_s * 1e3:.3f} ms | {baseline_s / p3_s:.1f}x |"
    if extra:
        line += f" {extra} |"
    print(line, flush=True)
    return line


def oracle_episode(env, seed: int) -> None:
    """One episode of `env` (a p3.Env) driven by the oracle: reset, then pick-and-places until done."""
    import p3

    env.reset(seed)
    for k in range(env.max_steps):
        oracle = p3.Oracle(env.scene, seed=k)
        i, pick = oracle.sample_pick()
        if env.step(pick, oracle.sample_place(i, pick)).done:
            break


def _set_threads(threads: int) -> None:
    import torch

    torch.set_num_threads(threads)


def side_by_side(fn: Callable[..., object], units: list[tuple], workers: int) -> Iterator[object]:
    """`fn(*unit)` for every unit, yielded as each finishes: here when `workers` is 1, otherwise in
    `workers` fresh processes ("spawn": the parent holds torch's threads) with the cores split between
    them. On 2 cores, two batch-1 trainings of one thread each make 1.3x the steps of one training of
    two threads (BENCHMARKS.md, `bench_training.py --side-by-side`)."""
    if workers == 1:
        yield from (fn(*unit) for unit in units)
        return
    threads = max(1, (os.cpu_count() or 1) // workers)
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=context, initializer=_set_threads, initargs=(threads,)) as pool:
        for future in as_completed([pool.submit(fn, *unit) for unit in units]):
            yield future.result()
