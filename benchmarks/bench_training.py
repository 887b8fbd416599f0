"""The whole training step (attention and transport, augmentation, both optimisers: `p3.training.
train_step`) in fp32 and in bf16 autocast with channels_last, side by side in one run, for every variant
at a preset; with the time 5000 steps would take.

    python benchmarks/bench_training.py --preset cpu --batch-size 1 --repeats 10
    python benchmarks/bench_training.py --regularisers   # ic-qr exact: the cost of --ema and --turn-objects
    python benchmarks/bench_training.py --side-by-side   # one run on every core against one run per core
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import torch
from _common import side_by_side as run_side_by_side

from p3.config import ModelConfig, TrainConfig
from p3.data import Demonstrations, generate
from p3.model import Transporter
from p3.training import LabelledSteps, TrainingState, bf16_supported, train_step


def seconds_per_step(data: LabelledSteps, cfg: ModelConfig, train_cfg: TrainConfig, precision: str, repeats: int) -> float:
    torch.manual_seed(0)
    state = TrainingState.new(Transporter.new(cfg), train_cfg)
    if precision == "bf16":
        state.to_channels_last()
    cpu = torch.device("cpu")
    train_step(state, data, train_cfg, cpu, precision)  # warm-up: allocations, kernel selection
    t0 = time.perf_counter()
    for _ in range(repeats):
        train_step(state, data, train_cfg, cpu, precision)
    return (time.perf_counter() - t0) / repeats


def _ic_qr_seconds_per_step(root: str, repeats: int) -> float:
    """ic-qr exact with the weight average, bf16 where supported."""
    cfg = ModelConfig.preset("cpu", attention="ic", transport="qr")
    precision = "bf16" if bf16_supported(torch.device("cpu")) else "fp32"
    return seconds_per_step(LabelledSteps(Demonstrations(root), cfg), cfg, TrainConfig(method="exact", batch_size=1, ema=0.999), precision, repeats)


def side_by_side(root: str, repeats: int) -> None:
    """Training steps per second of the whole machine: one run with every core against one run per core
    at the same time (what `results_policies.py --workers` and `p3 sweep` do)."""
    cores = os.cpu_count() or 1
    print(f"ic-qr exact, ema 0.999, cpu preset, batch 1, {cores} cores")
    print("| runs x threads | s per step of one run | steps per second, all runs | against one run |")
    print("|---|---|---|---|")
    base = None
    for runs, threads in ((1, cores), (cores, 1)):
        torch.set_num_threads(threads)  # the single run trains here, with every core
        times = list(run_side_by_side(_ic_qr_seconds_per_step, [(root, repeats)] * runs, runs))
        rate = sum(1 / t for t in times)
        base = base or rate
        print(f"| {runs} x {threads} | {sum(times) / runs:.3f} s | {rate:.2f} | {rate / base:.2f}x |", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--batch-size", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--methods", default="discrete,exact")
    parser.add_argument("--regularisers", action="store_true", help="only ic-qr exact, without and with the weight average and object turning")
    parser.add_argument("--side-by-side", action="store_true", help="only ic-qr exact: one run on every core against one run per core")
    args = parser.parse_args()
    precisions = ["fp32"] + (["bf16"] if bf16_supported(torch.device("cpu")) else [])
    with tempfile.TemporaryDirectory() as tmp:
        demos = Demonstrations(generate("block-insertion-cube", 2, "train", tmp, render="ortho", progress=False))
        if args.side_by_side:
            side_by_side(str(demos.root), args.repeats)
            return
        print(f"preset {args.preset}, batch {args.batch_size}, {torch.get_num_threads()} threads; seconds per training step (both modules)")
        if args.regularisers:
            cfg = ModelConfig.preset(args.preset, attention="ic", transport="qr")
            data = LabelledSteps(demos, cfg)
            print("| ic-qr exact, " + precisions[-1] + " | s per step | against none |")
            print("|---|---|---|")
            base = None
            for name, extra in (("none", {}), ("ema 0.999", {"ema": 0.999}), ("turn objects", {"turn_objects": True}), ("both", {"ema": 0.999, "turn_objects": True})):
                t = seconds_per_step(data, cfg, TrainConfig(method="exact", batch_size=args.batch_size, **extra), precisions[-1], args.repeats)
                base = base or t
                print(f"| {name} | {t:.3f} s | {t / base:.2f}x |", flush=True)
            return
        print("| variant | method | " + " | ".join(precisions) + " | speed-up | 5000 steps (fastest) |")
        print("|---|---|" + "---|" * len(precisions) + "---|---|")
        for attention, transport in (("ic", "cr"), ("ic", "qr"), ("fc", "cr"), ("fc", "qr")):
            cfg = ModelConfig.preset(args.preset, attention=attention, transport=transport)
            data = LabelledSteps(demos, cfg)
            for method in args.methods.split(","):
                train_cfg = TrainConfig(method=method, batch_size=args.batch_size)
                times = [seconds_per_step(data, cfg, train_cfg, p, args.repeats) for p in precisions]
                ratio = f"{times[0] / times[-1]:.2f}x" if len(times) > 1 else "-"
                cells = " | ".join(f"{t:.3f} s" for t in times)
                print(f"| {attention}-{transport} | {method} | {cells} | {ratio} | {5000 * min(times) / 60:.0f} min |", flush=True)


if __name__ == "__main__":
    main()
