"""`p3 quickstart`: the whole pipeline in a few minutes on a CPU. Demonstrations of cube insertion, a
short training of the baseline (discrete training and inference, ic-cr) and of the paper's method
(exact training, iterative inference with step scaling 4), the evaluation of both, the comparison
table and a picture of the pick and place heatmaps. It runs on the `fast` preset (12.5 mm pixels) to
fit its budget, which is too coarse and too short for a policy that succeeds; RESULTS.md has what the
`cpu` preset reaches."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import torch

from .config import InferenceConfig, ModelConfig, TrainConfig
from .data import Demonstrations, generate
from .files import atomic_write
from .evaluation import evaluate, format_table, write_results
from .inference import predict_pick, predict_place
from .model import Transporter, load_checkpoint, prepare_observations
from .training import train

__all__ = ["heatmap_png", "run"]

TASK = "block-insertion-cube"


def _log(msg: str) -> None:
    print(msg, flush=True)


def heatmap_png(model: Transporter, demos: Demonstrations, inference: InferenceConfig, out: Path) -> Path:
    """Observation, pick heatmap and place heatmap (best rotation per pixel) of the first test episode."""
    from PIL import Image

    ep = demos[0]
    x = prepare_observations(ep.height[:1], ep.color[:1], model.cfg.downsample)
    pick, pick_logits = predict_pick(model, x, inference.pick)
    _, place_logits = predict_place(model, x, pick, inference.place)

    def heat(logits: torch.Tensor) -> np.ndarray:
        p = torch.softmax(logits.reshape(-1), 0).reshape(logits.shape).numpy()
        t = p / max(float(p.max()), 1e-12)
        rgb = np.stack([255 * t, 255 * np.sqrt(t) * 0.6, 255 * (1 - t) * 0.5], axis=-1)
        return rgb.astype(np.uint8)

    scale = 4 * model.cfg.downsample
    color = np.repeat(np.repeat(ep.color[0], 4, 0), 4, 1)
    pick_img = np.repeat(np.repeat(heat(pick_logits), scale, 0), scale, 1)
    place_img = np.repeat(np.repeat(heat(place_logits.max(dim=0).values), scale, 0), scale, 1)
    gap = np.full((color.shape[0], 8, 3), 255, np.uint8)
    canvas = np.concatenate([color, gap, pick_img, gap, place_img], axis=1)
    atomic_write(out, lambda tmp: Image.fromarray(canvas).save(tmp, format="PNG"))
    return out


def run(out: str = "p3-quickstart", demos: int = 10, steps: int = 500, preset: str = "fast", lr: float = 1e-3) -> dict:
    root = Path(out)
    t0 = time.perf_counter()
    _log(f"p3 quickstart: {TASK}, {demos} demonstrations, {steps} training steps per model, preset {preset!r}, writing to {root}/")
    train_dir = generate(TASK, demos, "train", root / "demos-train", render="cameras", progress=False)
    test_dir = generate(TASK, demos, "test", root / "demos-test", render="cameras", progress=False)
    _log(f"  demonstrations written ({time.perf_counter() - t0:.0f} s)")
    # A short run needs a larger step than the paper's 1e-4 to get anywhere in a few hundred steps.
    runs = {
        "baseline (discrete training, discrete inference, ic-cr)": ("discrete", InferenceConfig.discrete()),
        "paper (exact training, iterative inference s=4, ic-cr)": ("exact", InferenceConfig.iterative(4, 4)),
    }
    results = {}
    for name, (method, inference) in runs.items():
        model_cfg = ModelConfig.preset(preset, attention="ic", transport="cr")
        ckpt = train(train_dir, root / f"model-{method}", model_cfg, TrainConfig(method=method, steps=steps, lr=lr), progress=sys.stderr.isatty())
        model, _ = load_checkpoint(ckpt)
        _log(f"  trained {name} ({time.perf_counter() - t0:.0f} s)")
        result = evaluate(model, test_dir, inference, progress=False)
        write_results(result, root / f"eval-{method}")
        results[name] = result
        if method == "exact":
            heatmap_png(model, Demonstrations(test_dir), inference, root / "heatmaps.png")
    table = format_table(results)
    atomic_write(root / "comparison.md", lambda p: p.write_text(table + "\n"))
    _log("")
    _log(table)
    _log("")
    _log(f"translations in mm, rotations in degrees; {demos} test episodes. Heatmaps: {root / 'heatmaps.png'}")
    _log(f"done in {time.perf_counter() - t0:.0f} s")
    return results

