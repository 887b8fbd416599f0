"""Attention error of 10^6 predicted picks in a five-object kit scene, and transport error of 10^6
predicted places: p3 against the plain numpy implementation of the same rule (tests/numpy_metrics.py),
side by side in one run.

    python benchmarks/bench_metrics.py
"""

from __future__ import annotations

import numpy as np
from _common import best_time, numpy_metrics, report, scenes

import p3

N = 1_000_000
CHUNK = 100_000  # the numpy version needs (N, segments) arrays; chunks keep them in memory


def numpy_attention(segments, picks):
    return [numpy_metrics.attention_error(segments, picks[i : i + CHUNK]) for i in range(0, len(picks), CHUNK)]


def numpy_transport(valid, places):
    return [numpy_metrics.transport_error(valid, places[i : i + CHUNK]) for i in range(0, len(places), CHUNK)]


def main() -> None:
    rng = np.random.default_rng(0)
    # Two cubes and their two targets: a cube pick has 2 targets x 4 turns = 8 valid places.
    scene = scenes.grid_scene(rng, ["cube", "cube", "t", "cross", "u"])
    segments = scene.grasp_segments()
    picks = scenes.picks_near(rng, scene, N)

    i = 0
    pick = next(s for s in segments if s.object_index == i).pose_at(0.3)
    valid = np.array([p.as_array() for p in scene.place_poses(i, pick)])
    places = np.c_[valid[rng.integers(0, len(valid), N), :2] + rng.normal(0, 0.01, (N, 2)), rng.uniform(-4, 4, N)]

    ours = p3.metrics.attention_error(scene, picks[:CHUNK])
    theirs = numpy_metrics.attention_error(segments, picks[:CHUNK])
    np.testing.assert_allclose(ours[0], theirs[0], atol=1e-7)

    print(f"scene: 5 objects, {len(segments)} grasp segments; {len(valid)} valid places for the picked object")
    print("| operation | p3 | numpy | speed-up | p3 evaluations/s |")
    print("|---|---|---|---|---|")
    for name, ours_fn, theirs_fn in [
        ("attention error, 10^6 picks", lambda: p3.metrics.attention_error(scene, picks), lambda: numpy_attention(segments, picks)),
        (
            "transport error, 10^6 places",
            lambda: p3.metrics.transport_error(scene, i, pick, places),
            lambda: numpy_transport(valid, places),
        ),
    ]:
        t_p3 = best_time(ours_fn, repeats=20)
        t_np = best_time(theirs_fn, repeats=3, min_time=0.0)
        report(name, t_p3, t_np, f"{N / t_p3 / 1e6:.1f} M")


if __name__ == "__main__":
    main()
