"""Network speed on this machine, side by side in one run: training step time of each variant (ic vs
fc, cr vs qr) at the presets asked for, throughput at batch 1, 4 and 8 at `fast`, and the latency of
one pick-and-place with each recipe's model and inference (`p3.recipes`, the recipes' preset), the
baseline recipe's first. Inference runs in fp32 (no autocast), with torch's threads.

    python benchmarks/bench_networks.py                      # fast and cpu presets, the recipes' latency
    python benchmarks/bench_networks.py --presets fast,cpu,paper
"""

from __future__ import annotations

import argparse
import time

import torch

from p3 import recipes
from p3.config import InferenceConfig, ModelConfig, TrainConfig
from p3.inference import predict
from p3.model import Transporter
from p3.training import Batch, attention_loss, transport_loss


def batch_of(cfg: ModelConfig, b: int, g: torch.Generator) -> Batch:
    h, w = cfg.image_shape
    return Batch(
        obs=torch.rand(b, 4, h, w, generator=g),
        pick_px=torch.stack([torch.randint(h, (b,), generator=g), torch.randint(w, (b,), generator=g)], 1),
        place_px=torch.stack([torch.randint(h, (b,), generator=g), torch.randint(w, (b,), generator=g)], 1),
        pick_theta=torch.rand(b, generator=g) * 3.14,
        place_theta=torch.rand(b, generator=g) * 6.28,
    )


def step_time(cfg: ModelConfig, method: str, b: int, repeats: int) -> tuple[float, float]:
    """Seconds per training step of the attention and of the transport module."""
    g = torch.Generator().manual_seed(0)
    model = Transporter.new(cfg)
    tc = TrainConfig(method=method)
    out = []
    for loss in (attention_loss, transport_loss):
        batch = batch_of(cfg, b, g)
        loss(model, batch, tc, g).backward()  # warm up
        t0 = time.perf_counter()
        for _ in range(repeats):
            loss(model, batch, tc, g).backward()
        out.append((time.perf_counter() - t0) / repeats)
    return out[0], out[1]


def inference_time(cfg: ModelConfig, inference: InferenceConfig, repeats: int) -> float:
    model = Transporter.new(cfg).eval()
    obs = batch_of(cfg, 1, torch.Generator().manual_seed(1)).obs
    predict(model, obs, inference)
    t0 = time.perf_counter()
    for _ in range(repeats):
        predict(model, obs, inference)
    return (time.perf_counter() - t0) / repeats


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--presets", default="fast,cpu", help="presets of the step-time table (fast, cpu, paper)")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, fp32")
    print("| preset | variant | training | batch | attention step | transport step | samples/s (both) |")
    print("|---|---|---|---|---|---|---|")
    for preset in args.presets.split(","):
        repeats = args.repeats if preset == "fast" else 1
        for att, tr in (("ic", "cr"), ("fc", "cr"), ("ic", "qr"), ("fc", "qr")):
            cfg = ModelConfig.preset(preset, attention=att, transport=tr)
            for method in ("discrete", "exact"):
                for b in ((1, 4, 8) if preset == "fast" and method == "discrete" else (1,)):
                    ta, tt = step_time(cfg, method, b, repeats)
                    print(f"| {preset} | {att}-{tr} | {method} | {b} | {ta * 1e3:.0f} ms | {tt * 1e3:.0f} ms | {b / (ta + tt):.1f} |", flush=True)
    print()
    print("| recipe | preset | model | inference | latency per pick-and-place | against the baseline recipe |")
    print("|---|---|---|---|---|---|")
    rows = [(name, r, r.inference) for name, r in sorted(recipes.RECIPES.items(), key=lambda kv: kv[0] != "baseline")]
    p3 = recipes.get("p3")
    rows.append(("p3's model, the paper's search, one view (the p3 recipe's inference before the four views)", p3, InferenceConfig.iterative(4, 4)))
    base = None
    for name, recipe, inference in rows:
        cfg = recipe.model_config()
        seconds = inference_time(cfg, inference, args.repeats)
        base = base or seconds
        search = "discrete" if inference.pick.method == "discrete" else "iterative"
        view = ", four views" if inference.quarter_views else ", turned view" if inference.turned_view else ""
        print(f"| {name} | {recipe.preset} | {cfg.attention}-{cfg.transport} | {search}{view} | {seconds * 1e3:.0f} ms | {seconds / base:.2f}x |", flush=True)


if __name__ == "__main__":
    main()
