"""Network speed on this machine, side by side in one run: training step time of each variant (ic vs
fc, cr vs qr) at both presets, throughput at batch 1, 4 and 8, and iterative against discrete inference.

    python benchmarks/bench_networks.py            # add --skip-paper to leave out the full-size preset
"""

from __future__ import annotations

import argparse
import time

import torch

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
    parser.add_argument("--skip-paper", action="store_true")
    args = parser.parse_args()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    print("| preset | variant | training | batch | attention step | transport step | samples/s (both) |")
    print("|---|---|---|---|---|---|---|")
    presets = [("fast", 3)] + ([] if args.skip_paper else [("paper", 1)])
    for preset, repeats in presets:
        for att, tr in (("ic", "cr"), ("fc", "cr"), ("ic", "qr"), ("fc", "qr")):
            cfg = ModelConfig.preset(preset, attention=att, transport=tr)
            for method in ("discrete", "exact"):
                for b in ((1, 4, 8) if preset == "fast" and method == "discrete" else (1,)):
                    ta, tt = step_time(cfg, method, b, repeats)
                    print(f"| {preset} | {att}-{tr} | {method} | {b} | {ta * 1e3:.0f} ms | {tt * 1e3:.0f} ms | {b / (ta + tt):.1f} |", flush=True)
    print()
    print("| preset | variant | inference | latency per pick-and-place |")
    print("|---|---|---|---|")
    for preset, repeats in presets:
        for att, tr in (("ic", "cr"), ("ic", "qr")):
            cfg = ModelConfig.preset(preset, attention=att, transport=tr)
            for name, inf in (("discrete 18 / 36", InferenceConfig.discrete()), ("iterative 3 x 6 / 3 x 12", InferenceConfig.iterative())):
                print(f"| {preset} | {att}-{tr} | {name} | {inference_time(cfg, inf, repeats) * 1e3:.0f} ms |", flush=True)


if __name__ == "__main__":
    main()
