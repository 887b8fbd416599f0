"""`p3 quickstart`: the whole pipeline in about ten minutes on a 2-core CPU. Demonstrations of cube
insertion, a short training at the `cpu` preset (3.125 mm pixels, the paper's resolution) of the
baseline (the `baseline` recipe: ic-cr, discrete training and inference, plain argmax; 300 steps) and
of the `p3-fast` recipe (the paper's method, ic-qr with exact training and iterative inference, with
p3's additions; 1000 steps with a cosine learning rate), both with a moving average of their weights, the evaluation of both in the
simulator (the p3 recipe without and with its turned view), the comparison table and a picture of the
pick and place heatmaps. RESULTS.md has what it reaches and what longer training reaches."""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
import torch

from . import recipes
from .config import InferenceConfig
from .data import Demonstrations, generate
from .files import atomic_write
from .grid import to_continuous
from .evaluation import evaluate, format_table, write_results
from .inference import infer_pick, infer_place
from .model import Transporter, load_checkpoint, prepare_observations
from .training import train

__all__ = ["heatmap_png", "run"]

TASK = "block-insertion-cube"


def _log(msg: str) -> None:
    print(msg, flush=True)


def _draw_gripper(ax, pose, ws, colour: str, label: str) -> None:
    """A 2-jaw gripper at `pose` on an image of the workspace (x along columns, y along rows): the
    closing axis as a line between two jaw ticks, and its centre."""
    row, col = (v - 0.5 for v in to_continuous(pose.x, pose.y, ws.bounds, ws.pixel_size))  # imshow: integers are centres
    half = 0.035 / ws.pixel_size  # half of a 70 mm opening, in pixels
    dc, dr = half * np.cos(pose.theta), half * np.sin(pose.theta)
    ax.plot([col - dc, col + dc], [row - dr, row + dr], color=colour, lw=2, label=label)
    for sign in (-1, 1):
        jc, jr = col + sign * dc, row + sign * dr
        tick = 0.4 * half
        ax.plot([jc - tick * np.sin(pose.theta), jc + tick * np.sin(pose.theta)], [jr + tick * np.cos(pose.theta), jr - tick * np.cos(pose.theta)], color=colour, lw=2)
    ax.plot([col], [row], marker="o", color=colour, ms=3)


def heatmap_png(model: Transporter, demos: Demonstrations, inference: InferenceConfig, out: Path, zoom_px: int = 24) -> Path:
    """The first test episode: on top, its observation with the predicted and the demonstrated pick and
    place drawn on it, the pick heatmap and the place heatmap (best rotation per pixel), with colour
    bars; below, the same three zoomed to `zoom_px` pixels either side of the predicted pick and place,
    where the millimetres that decide success can be seen."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    from ._core import SE2

    ep = demos[0]
    x = prepare_observations(ep.height[:1], ep.color[:1], model.cfg.downsample)
    pick, pick_logits = infer_pick(model, x, inference)
    place, place_logits = infer_place(model, x, pick, inference)
    full = model.cfg.data_workspace
    rows, cols = full.shape

    def probability(logits: torch.Tensor) -> np.ndarray:
        return torch.softmax(logits.reshape(-1).float(), 0).reshape(logits.shape).numpy()

    def centre(pose) -> tuple[float, float]:
        row, col = to_continuous(pose.x, pose.y, full.bounds, full.pixel_size)
        return col - 0.5, row - 0.5  # (column, row) of imshow, whose integers are pixel centres

    def observation(ax) -> None:
        ax.imshow(ep.color[0])
        _draw_gripper(ax, SE2(*ep.pick[0]), full, "white", "demonstrated pick")
        _draw_gripper(ax, SE2(*ep.place[0]), full, "cyan", "demonstrated place")
        _draw_gripper(ax, pick, full, "orange", "predicted pick")
        _draw_gripper(ax, place, full, "magenta", "predicted place")

    # A crop-anchored transport's map locates the crop's centre (cut at the pick's pixel), not the gripper.
    of = "\nof the crop's centre" if model.cfg.place_anchor == "crop" else ""
    maps = ((probability(pick_logits), "pick probability"), (probability(place_logits).max(axis=0), f"place probability{of}, best rotation"))
    fig, axes = plt.subplots(2, 3, figsize=(10, 9.5), constrained_layout=True, height_ratios=(2, 1))
    observation(axes[0, 0])
    axes[0, 0].legend(loc="lower left", fontsize=7, framealpha=0.7)
    axes[0, 0].set_title(f"observation (seed {ep.seed})")
    for ax, (p, title) in zip(axes[0, 1:], maps):
        im = ax.imshow(p, cmap="magma", extent=(-0.5, cols - 0.5, rows - 0.5, -0.5))  # on the observation's pixels
        ax.set_title(title)
        fig.colorbar(im, ax=ax, shrink=0.6)
    # Zooms: the observation at the pick and at the place, and the place heatmap at the place on a log
    # scale (a trained model puts most of the mass on one or two pixels).
    zooms = ((axes[1, 0], pick, zoom_px, "pick, zoomed"), (axes[1, 1], place, zoom_px, "place, zoomed"), (axes[1, 2], place, zoom_px // 3, f"log10 place probability{of}, zoomed"))
    for ax, pose, half, title in zooms:
        if ax is axes[1, 2]:
            log_p = np.log10(np.maximum(maps[1][0], 1e-12))
            im = ax.imshow(log_p, cmap="magma", vmin=max(log_p.max() - 6, -12), extent=(-0.5, cols - 0.5, rows - 0.5, -0.5))
            fig.colorbar(im, ax=ax, shrink=0.8)
            ax.plot(*centre(SE2(*ep.place[0])), marker="+", color="cyan", ms=14, mew=1.5, label="demonstrated")
            ax.plot(*centre(place), marker="o", mfc="none", color="lime", ms=10, mew=1.5, label="predicted")
            ax.legend(loc="lower left", fontsize=7, framealpha=0.7)
        else:
            observation(ax)
        c, r = centre(pose)
        ax.set_xlim(c - half, c + half)
        ax.set_ylim(r + half, r - half)
        ax.set_title(title)
    for ax in axes[0]:
        ax.set_xlim(-0.5, cols - 0.5)
        ax.set_ylim(rows - 0.5, -0.5)
    for ax in axes.flat:
        ax.set_xlabel(f"column (x), {1000 * full.pixel_size:g} mm")
        ax.set_ylabel("row (y)")
    atomic_write(out, lambda tmp: fig.savefig(tmp, format="png", dpi=90))
    plt.close(fig)
    return out


def _train_and_evaluate(recipe_name: str, overrides: dict, inference: dict, preset: str, train_dir: str, test_dir: str, run_dir: str, threads: int | None) -> dict:
    """One model of the comparison, trained and evaluated: the baseline's, in this process or in a
    worker process on one thread beside the p3-fast recipe's training."""
    if threads is not None:
        torch.set_num_threads(threads)
    recipe = recipes.get(recipe_name)
    inference_cfg = InferenceConfig.from_dict(inference)
    ckpt = train(train_dir, run_dir, recipe.model_config(preset), recipe.train_config(**overrides), progress=False, recipe=recipe.name, inference=inference_cfg)
    model, _ = load_checkpoint(ckpt)
    return evaluate(model, test_dir, inference_cfg, progress=False)


def run(
    out: str = "p3-quickstart",
    demos: int = 10,
    steps: int | None = None,
    baseline_steps: int = 300,
    preset: str = "cpu",
    test: int = 20,
    side_by_side: bool | None = None,
) -> dict:
    """The `p3-fast` recipe for `steps` (None: its 1000) and the `baseline` recipe for
    `baseline_steps` (`p3.recipes`). The baseline's short run takes the p3 recipe's learning rate and
    weight average (at the paper's 1e-4 it gets nowhere in a few hundred steps; with them it stays at
    15-25% from 1000 to 4000 steps, RESULTS.md).

    `side_by_side` (default: with two or more threads) trains the baseline in a worker process on one
    thread while the p3-fast recipe trains here on one thread, and gives this process every thread
    again once the baseline is done: two one-thread trainings get more out of two cores than two
    two-thread trainings one after the other (BENCHMARKS.md, "The quickstart's two trainings"). The
    thread count changes float rounding, not the recipe: the two orders agree to rounding, not to
    the bit."""
    from .processes import spawn_pool

    root = Path(out)
    ours, baseline = recipes.get("p3-fast"), recipes.get("baseline")
    steps = ours.train_config().steps if steps is None else steps
    threads = torch.get_num_threads()
    if side_by_side is None:
        side_by_side = threads >= 2
    t0 = time.perf_counter()
    _log(
        f"p3 quickstart: {TASK}, {demos} demonstrations, {baseline_steps} training steps for the baseline and {steps} for the "
        f"p3-fast recipe, preset {preset!r}, {'side by side' if side_by_side else 'one after the other'}, writing to {root}/"
    )
    train_dir = generate(TASK, demos, "train", root / "demos-train", render="cameras", progress=False)
    test_dir = generate(TASK, test, "test", root / "demos-test", render="cameras", progress=False)
    _log(f"  demonstrations written ({time.perf_counter() - t0:.0f} s)")
    short = {"lr": ours.train_config().lr, "ema": ours.train_config().ema}
    names = {
        "discrete": f"baseline (ic-cr, discrete training and inference), {baseline_steps} steps",
        "exact": f"p3-fast recipe (ic-qr, exact training, iterative inference, pick among candidates), {steps} steps",
    }
    baseline_job = ("baseline", {**short, "steps": baseline_steps}, baseline.inference.to_dict(), preset, str(train_dir), str(test_dir), str(root / "model-discrete"))
    results = {}

    def finish_baseline(result: dict) -> None:
        write_results(result, root / "eval-discrete")
        results[names["discrete"]] = result
        _log(f"  trained and evaluated {names['discrete']} ({time.perf_counter() - t0:.0f} s)")

    pool = pending = None
    if side_by_side:
        pool = spawn_pool(1)
        pending = pool.submit(_train_and_evaluate, *baseline_job, 1)
        torch.set_num_threads(1)
    else:
        finish_baseline(_train_and_evaluate(*baseline_job, None))

    def take_the_cores_back(step: int, total: int, *_losses: float) -> None:
        if pending is not None and torch.get_num_threads() != threads and pending.done():
            torch.set_num_threads(threads)  # the baseline is done: this training gets every thread
            _log(f"  the baseline's worker is done at step {step} of {total} of the p3-fast recipe; {threads} threads from here")

    try:
        ours_inference = ours.inference_config(turned_view=False, quarter_views=False)
        ckpt = train(
            train_dir, root / "model-exact", ours.model_config(preset), ours.train_config(steps=steps), progress=sys.stderr.isatty(),
            on_step=take_the_cores_back, recipe=ours.name, inference=ours.inference,  # what `p3 eval` of the model uses: the recipe's views
        )
        _log(f"  trained {names['exact']} ({time.perf_counter() - t0:.0f} s)")
        if pending is not None:
            finish_baseline(pending.result())  # raises what the worker raised
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
        torch.set_num_threads(threads)
    model, _ = load_checkpoint(ckpt)
    result = evaluate(model, test_dir, ours_inference, progress=False)
    write_results(result, root / "eval-exact")
    heatmap_png(model, Demonstrations(test_dir), ours_inference, root / "heatmaps.png")
    # The same weights with p3's turned view: twice the inference, no more training.
    turned_result = evaluate(model, test_dir, dataclasses.replace(ours_inference, turned_view=True), progress=False)
    write_results(turned_result, root / "eval-exact-turned")
    results = {
        names["discrete"]: results[names["discrete"]],
        names["exact"]: result,
        "the same + p3's turned view (scene turned by 180 degrees, logits added)": turned_result,
    }
    table = format_table(results)
    atomic_write(root / "comparison.md", lambda p: p.write_text(table + "\n"))
    _log("")
    _log(table)
    _log("")
    _log(f"translations in mm, rotations in degrees; {test} test episodes. Heatmaps: {root / 'heatmaps.png'}")
    _log(f"done in {time.perf_counter() - t0:.0f} s")
    return results
