"""Demonstration generation as `p3 demos` does it (simulate, compress, write atomically): the serial
loop (`--workers 1`, the baseline) against the process pool (`--workers 2`, this machine's cores), side
by side in one run, with the ortho render; and one camera-rendered insertion episode on one core.

    python benchmarks/bench_demos.py
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from p3.data import generate

N = 600  # episodes per measurement

CAMERA_EPISODE = """
import sys, time
sys.path.insert(0, sys.argv[1])
from _common import oracle_episode
import p3
env = p3.make_env("block-insertion-cube", render="cameras")
oracle_episode(env, 0)
best = float("inf")
for _ in range(3):
    t = time.perf_counter()
    for s in range(20):
        oracle_episode(env, 2 * s)
    best = min(best, (time.perf_counter() - t) / 20)
print(best)
"""


def rate(workers: int, root: Path) -> float:
    start = time.perf_counter()
    generate("block-insertion-cube", N, "train", root, render="ortho", progress=False, workers=workers)
    return N / (time.perf_counter() - start)


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        serial = rate(1, Path(tmp) / "serial")
        parallel = rate(2, Path(tmp) / "parallel")
        same = all(
            (Path(tmp) / "serial" / p.name).read_bytes() == p.read_bytes() for p in (Path(tmp) / "parallel").glob("episode_*.npz")
        )
    print("| measurement | p3 | baseline | speed-up |")
    print("|---|---|---|---|")
    print(f"| `p3 demos --render ortho`, insertion episodes/s, 2 workers vs 1 | {parallel:.0f} | {serial:.0f} | {parallel / serial:.1f}x |")
    print(f"files identical to the serial run's: {same}")
    env = dict(os.environ, RAYON_NUM_THREADS="1")
    here = str(Path(__file__).resolve().parent)
    seconds = float(subprocess.run([sys.executable, "-c", CAMERA_EPISODE, here], env=env, capture_output=True, text=True, check=True).stdout)
    print(f"| camera-rendered insertion episode on one core, ms | {seconds * 1e3:.1f} | | |")


if __name__ == "__main__":
    main()
