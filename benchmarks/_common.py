"""Shared helpers of the benchmarks: timing by the best of several repeats, and the numpy references
that live in the test suite (the same code the Rust results are checked against)."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import numpy_metrics  # noqa: E402
import numpy_reference  # noqa: E402
import scenes  # noqa: E402

__all__ = ["best_time", "numpy_metrics", "numpy_reference", "oracle_episode", "report", "scenes"]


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
