"""The runs of RESULTS.md's "Why the transport learned no place rotation": insertion at 6.25 mm (and
the cpu preset), both modules trained as in `p3 train`, evaluated closed loop on the test episodes and
on the training episodes themselves, with and without the backbone's skip connections. Resumable: a
finished training or evaluation is not redone.

    python benchmarks/results_transport_rotation.py --runs qr-10,cr-10,qr-100 --out runs/rotation
    python benchmarks/results_transport_rotation.py --runs qr-10-plain --out runs/rotation   # skips off
    python benchmarks/results_transport_rotation.py --runs qr-10-sym,qr-10-exact,qr-10-exact-sym --out runs/rotation
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from p3.config import InferenceConfig, ModelConfig, TrainConfig
from p3.data import generate
from p3.evaluation import evaluate, format_table, write_results
from p3.model import load_checkpoint
from p3.training import train

# name -> (task, demonstrations, model overrides, training overrides)
SIX_MM = dict(downsample=2, crop_size=33, width=0.25)
RUNS = {
    "qr-10": ("block-insertion-cube", 10, dict(SIX_MM, transport="qr"), {}),
    "cr-10": ("block-insertion-cube", 10, dict(SIX_MM, transport="cr"), {}),
    "qr-100": ("block-insertion-cube", 100, dict(SIX_MM, transport="qr"), {}),
    "qr-10-plain": ("block-insertion-cube", 10, dict(SIX_MM, transport="qr", skips=False), {}),
    "l-qr-10": ("block-insertion-l", 10, dict(SIX_MM, transport="qr"), {}),
    "cpu-qr-10": ("block-insertion-cube", 10, dict(downsample=1, crop_size=65, width=0.25, transport="qr"), dict(batch_size=1)),
    # The ablation of symmetry-aware labels: the cube's turns by 90 degrees are correct answers.
    "qr-10-sym": ("block-insertion-cube", 10, dict(SIX_MM, transport="qr"), dict(symmetric_labels=True)),
    "qr-10-exact": ("block-insertion-cube", 10, dict(SIX_MM, transport="qr"), dict(method="exact")),
    "qr-10-exact-sym": ("block-insertion-cube", 10, dict(SIX_MM, transport="qr"), dict(method="exact", symmetric_labels=True)),
}
INFERENCE = {"discrete": InferenceConfig.discrete(), "iterative s=4": InferenceConfig.iterative(4, 4)}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", default="qr-10,cr-10,qr-100")
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--test", type=int, default=10)
    parser.add_argument("--precision", default="auto")
    parser.add_argument("--out", default="runs/rotation")
    args = parser.parse_args()
    root = Path(args.out)
    table: dict[str, dict] = {}
    t0 = time.perf_counter()
    for name in args.runs.split(","):
        task, n, model_over, train_over = RUNS[name]
        test_dir = generate(task, args.test, "test", root / f"{task}-test-{args.test}", progress=False)
        train_dir = generate(task, n, "train", root / f"{task}-train-{n}", progress=False)
        cfg = ModelConfig(attention="ic", **model_over)
        # One-hot position labels, as in the runs before the fix, so that the two compare.
        tc = TrainConfig(**{**dict(method="discrete", steps=args.steps, batch_size=4, lr=args.lr, position_sigma=0.0), **train_over})
        run_dir = root / f"{name}-{args.precision}"
        start = time.perf_counter()
        ckpt = train(train_dir, run_dir, cfg, tc, precision=args.precision, progress=False)
        seconds = time.perf_counter() - start
        model, _ = load_checkpoint(ckpt)
        for split, data in (("test", test_dir), ("train", train_dir)):
            for inf_name, inference in INFERENCE.items():
                if split == "train" and inf_name != "discrete":
                    continue
                out = run_dir / f"eval-{split}-{inf_name.split()[0]}"
                if out.with_suffix(".json").exists():
                    result = json.loads(out.with_suffix(".json").read_text())
                else:
                    result = evaluate(model, data, inference, episodes=args.test, progress=False)
                    write_results(result, out)
                table[f"{name} ({args.precision}), {split}, {inf_name}"] = result
        print(f"{name}: trained in {seconds:.0f} s this call; evaluated at {time.perf_counter() - t0:.0f} s", flush=True)
        (root / "table.md").write_text(format_table(table) + "\n")
    print(format_table(table))


if __name__ == "__main__":
    main()
