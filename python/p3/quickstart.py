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
from .inference import predict_pick, predict_place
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
    pick, pick_logits = predict_pick(model, x, inference.pick, inference.subpixel, inference.turned_view)
    place, place_logits = predict_place(model, x, pick, inference.place, inference.subpixel, inference.turned_view)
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


def run(
    out: str = "p3-quickstart",
    demos: int = 10,
    steps: int | None = None,
    baseline_steps: int = 300,
    preset: str = "cpu",
    test: int = 20,
) -> dict:
    """The `p3-fast` recipe for `steps` (None: its 1000) and the `baseline` recipe for
    `baseline_steps` (`p3.recipes`). The baseline's short run takes the p3 recipe's learning rate and
    weight average (at the paper's 1e-4 it gets nowhere in a few hundred steps; with them it stays at
    15-25% from 1000 to 4000 steps, RESULTS.md); the p3 recipe reaches about 50% after 1000 steps
    (75-80% with the turned view). Both at 1000 steps do not fit ten minutes."""
    root = Path(out)
    ours, baseline = recipes.get("p3-fast"), recipes.get("baseline")
    steps = ours.train_config().steps if steps is None else steps
    t0 = time.perf_counter()
    _log(
        f"p3 quickstart: {TASK}, {demos} demonstrations, {baseline_steps} training steps for the baseline and {steps} for the "
        f"p3-fast recipe, preset {preset!r}, writing to {root}/"
    )
    train_dir = generate(TASK, demos, "train", root / "demos-train", render="cameras", progress=False)
    test_dir = generate(TASK, test, "test", root / "demos-test", render="cameras", progress=False)
    _log(f"  demonstrations written ({time.perf_counter() - t0:.0f} s)")
    short = {"lr": ours.train_config().lr, "ema": ours.train_config().ema}
    # name -> (recipe, training overrides, inference, directory); the p3 recipe is evaluated without
    # and then with its turned view, to show what the second look adds.
    runs = {
        f"baseline (ic-cr, discrete training and inference), {baseline_steps} steps": (baseline, {**short, "steps": baseline_steps}, baseline.inference, "discrete"),
        f"p3-fast recipe (ic-qr, exact training, iterative inference s=4), {steps} steps": (ours, {"steps": steps}, ours.inference_config(turned_view=False), "exact"),
    }
    results = {}
    for name, (recipe, overrides, inference, method) in runs.items():
        model_cfg, train_cfg = recipe.model_config(preset), recipe.train_config(**overrides)
        ckpt = train(train_dir, root / f"model-{method}", model_cfg, train_cfg, progress=sys.stderr.isatty(), recipe=recipe.name, inference=inference)
        model, _ = load_checkpoint(ckpt)
        _log(f"  trained {name} ({time.perf_counter() - t0:.0f} s)")
        result = evaluate(model, test_dir, inference, progress=False)
        write_results(result, root / f"eval-{method}")
        results[name] = result
        if method == "exact":
            heatmap_png(model, Demonstrations(test_dir), inference, root / "heatmaps.png")
            # The same weights with p3's turned view: twice the inference, no more training.
            turned = dataclasses.replace(inference, turned_view=True)
            result = evaluate(model, test_dir, turned, progress=False)
            write_results(result, root / f"eval-{method}-turned")
            results["the same + p3's turned view (scene turned by 180 degrees, logits added)"] = result
    table = format_table(results)
    atomic_write(root / "comparison.md", lambda p: p.write_text(table + "\n"))
    _log("")
    _log(table)
    _log("")
    _log(f"translations in mm, rotations in degrees; {test} test episodes. Heatmaps: {root / 'heatmaps.png'}")
    _log(f"done in {time.perf_counter() - t0:.0f} s")
    return results
