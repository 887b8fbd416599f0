"""Does a moving average of the weights (`TrainConfig.ema`) stop the snapshot-to-snapshot swings of
batch-1 training? One ic-qr run at the `cpu` preset (10 cube demonstrations, exact training, lr 1e-3,
soft position labels, seed 0, as `results_policies.py --lr 1e-3`) with a snapshot every 250 steps;
each chosen snapshot is evaluated twice on the same 20 test episodes, with the last iterate and with
the averaged weights. Since the average consumes no random numbers, the last iterates are those of the
same run without an average.

Resumable: training continues from its last state, evaluated snapshots are not redone.

    python benchmarks/results_weight_average.py --out runs/weight-average
    python benchmarks/results_weight_average.py --turn-objects --out runs/weight-average-turned
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from p3.config import InferenceConfig, ModelConfig, TrainConfig
from p3.data import generate
from p3.evaluation import evaluate, format_table, write_results
from p3.files import atomic_write
from p3.model import load_checkpoint
from p3.training import train

KEYS = ("attention_mm", "attention_deg", "transport_mm", "transport_deg", "execution_mm", "execution_deg", "success_rate")


def plot(rows: list[dict], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(12, 3.2), constrained_layout=True)
    for weights in ("last", "averaged"):
        mine = sorted((r for r in rows if r["weights"] == weights), key=lambda r: r["step"])
        for ax, key, label in zip(axes, ("transport_mm", "transport_deg", "success_rate"), ("transport error (mm)", "transport error (deg)", "success")):
            ax.plot([r["step"] for r in mine], [r[key] for r in mine], marker="o", label=f"{weights} weights")
            ax.set_title(label)
            ax.set_xlabel("training steps")
    axes[0].legend()
    atomic_write(out, lambda tmp: fig.savefig(tmp, format="png", dpi=90))
    plt.close(fig)


def table(rows: list[dict]) -> str:
    ordered = sorted(rows, key=lambda r: (r["step"], r["weights"] != "last"))
    return format_table({f"{r['step']} steps, {r['weights']} weights": {"summary": r} for r in ordered})


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--task", default="block-insertion-cube")
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--evaluate", default="1000,1500,2000,2500,3000,4000,5000", help="snapshots to evaluate")
    parser.add_argument("--ema", type=float, default=0.999)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--turn-objects", action="store_true", help="also turn picked objects in place as augmentation")
    parser.add_argument("--test", type=int, default=20)
    parser.add_argument("--out", default="runs/weight-average")
    args = parser.parse_args()
    root = Path(args.out)
    root.mkdir(parents=True, exist_ok=True)
    train_dir = generate(args.task, 10, "train", root / "train", progress=False)
    test_dir = generate(args.task, args.test, "test", root / "test", progress=False)
    cfg = ModelConfig.preset("cpu", attention="ic", transport="qr")
    tc = TrainConfig(
        method="exact", steps=args.steps, batch_size=1, lr=args.lr, seed=0, snapshots=tuple(range(250, args.steps + 1, 250)), position_sigma=0.5, ema=args.ema,
        turn_objects=args.turn_objects,
    )
    t0 = time.perf_counter()
    train(train_dir, root / "run", cfg, tc, progress=False)
    print(f"trained ({time.perf_counter() - t0:.0f} s)", flush=True)
    rows_path = root / "rows.json"
    rows: list[dict] = json.loads(rows_path.read_text()) if rows_path.exists() else []
    done = {(r["step"], r["weights"]) for r in rows}
    inference = InferenceConfig.iterative(4, 4)
    for step in (int(s) for s in args.evaluate.split(",")):
        for weights in ("last", "averaged"):
            if (step, weights) in done:
                continue
            model, _ = load_checkpoint(root / "run" / f"step-{step:06d}.pt", averaged=weights == "averaged")
            t1 = time.perf_counter()
            result = evaluate(model, test_dir, inference, progress=False)
            write_results(result, root / f"eval-{step:06d}-{weights}")
            rows.append({"step": step, "weights": weights, **{k: result["summary"][k] for k in KEYS}})
            atomic_write(rows_path, lambda p: p.write_text(json.dumps(rows, indent=2)))
            atomic_write(root / "table.md", lambda p: p.write_text(table(rows) + "\n"))
            plot(rows, root / "curves.png")
            s = result["summary"]
            print(f"step {step} {weights}: transport {s['transport_mm']:.2f} mm / {s['transport_deg']:.2f} deg, execution {s['execution_mm']:.2f} mm / "
                  f"{s['execution_deg']:.2f} deg, success {100 * s['success_rate']:.0f}% ({time.perf_counter() - t1:.0f} s)", flush=True)
    for weights in ("last", "averaged"):
        success = np.array([r["success_rate"] for r in rows if r["weights"] == weights])
        print(f"{weights}: success over the snapshots mean {100 * success.mean():.0f}%, spread (std) {100 * success.std():.0f} points")
    print(table(rows))


if __name__ == "__main__":
    main()
