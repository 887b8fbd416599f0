"""Latency of one action, side by side in one run: `p3.Policy.act` against the plain `predict` it wraps
(which includes preparing the observation), per preset, model, search, views (1: the scene; 2: with the
turned view; 4: with the quarter views too) and precision. Random
weights (latency does not depend on them); one camera-rendered cube observation.

    python benchmarks/bench_policy.py                                  # cpu preset, ic-qr and fc-qr
    python benchmarks/bench_policy.py --presets cpu,paper --repeats 3
    python benchmarks/bench_policy.py --models ic-qr --searches iterative --precisions fp32
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

import p3
from p3.config import InferenceConfig, ModelConfig
from p3.inference import predict
from p3.model import Transporter, prepare_observations
from p3.training import bf16_supported


def median_seconds(fn, repeats: int) -> float:
    fn()  # warm-up: the first call builds the kernels
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--presets", default="cpu")
    parser.add_argument("--models", default="ic-qr,fc-qr")
    parser.add_argument("--searches", default="discrete,iterative")
    parser.add_argument("--precisions", default=None, help="comma-separated (default: fp32, and bf16 where it is native)")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    obs = p3.make_env("block-insertion-cube", render="cameras").reset(1)
    precisions = args.precisions.split(",") if args.precisions else ["fp32"] + (["bf16"] if bf16_supported(torch.device("cpu")) else [])
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, precisions {', '.join(precisions)}; median of {args.repeats}")
    print("| preset | model | search | views | precision | Policy.act | predict | ratio |")
    print("|---|---|---|---|---|---|---|---|")
    for preset in args.presets.split(","):
        for name in args.models.split(","):
            attention, transport = name.split("-")
            cfg = ModelConfig.preset(preset, attention=attention, transport=transport)
            torch.manual_seed(0)
            model = Transporter.new(cfg).eval()
            for search in args.searches.split(","):
                for views in (1, 2, 4):
                    flags = {"turned_view": views >= 2, "quarter_views": views == 4}
                    inference = InferenceConfig.discrete(**flags) if search == "discrete" else InferenceConfig.iterative(**flags)

                    def plain() -> None:
                        with torch.no_grad():
                            predict(model, prepare_observations(obs.height, obs.color, cfg.downsample), inference)

                    baseline = median_seconds(plain, args.repeats)
                    for precision in precisions:
                        policy = p3.Policy(Transporter.new(cfg), inference, precision=precision)
                        t = median_seconds(lambda: policy.act(obs.height, obs.color), args.repeats)
                        print(
                            f"| {preset} | {name} | {search} | {views} | {precision} | {t * 1e3:.0f} ms | {baseline * 1e3:.0f} ms (fp32) | {baseline / t:.2f}x |",
                            flush=True,
                        )


if __name__ == "__main__":
    main()
