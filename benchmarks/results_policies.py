"""The result of the issue "Policies that succeed": cube and L insertion from 10 demonstrations at the
`cpu` preset, the baseline (ic-cr, discrete training and inference, plain argmax) against ic-qr and fc-qr
(exact training, iterative inference with step scaling 4, sub-pixel refinement), snapshots at 1000,
2000 and 5000 steps, 20 camera-rendered test episodes, several training seeds; a table (mean and spread
over seeds) and learning curves (execution error and success against steps).

Resumable at every level: training continues from its last state (`resume.pt` every 250 steps), and a
snapshot's evaluation is not redone. Run it again with the same arguments to continue. `--workers 2`
trains two runs side by side (one thread each); a run's rows land in `rows.json` when it has finished.

    python benchmarks/results_policies.py --out runs/policies                      # everything
    python benchmarks/results_policies.py --tasks block-insertion-cube --models baseline,ic-qr --seeds 0
    python benchmarks/results_policies.py --out runs/policies --table-only   # what is evaluated so far
    python benchmarks/results_policies.py --out results/policies/crop --from-rows   # table.md from rows.json
"""

from __future__ import annotations

import argparse
import dataclasses
import fcntl
import json
import time
from pathlib import Path

import numpy as np
from _common import check_models_and_workers, side_by_side

from p3 import recipes
from p3.data import generate
from p3.evaluation import evaluate, summary_of, write_results
from p3.files import atomic_write
from p3.model import load_checkpoint
from p3.training import train

# name -> (recipe, model settings over it): every other setting is the recipe's (p3.recipes) unless
# given on the command line.
MODELS = {
    "baseline": ("baseline", {}),
    "ic-qr": ("p3", {}),
    "fc-qr": ("p3", {"attention": "fc"}),
}
KEYS = ("attention_mm", "attention_deg", "transport_mm", "transport_deg", "execution_mm", "execution_deg", "success_rate")



def measured_inference(recipe):
    """The inference these runs were measured with: the recipe's, except that the `p3` recipe's is
    pinned to what it was then (iterative 3 x 6 / 3 x 12, s = 4, sub-pixel peaks; it has since taken
    the four views, the pick candidates and the 2 x 36 place search)."""
    from p3.config import InferenceConfig

    return InferenceConfig.iterative(4, 4) if recipe.name == "p3" else recipe.inference

def curves_png(rows: list[dict], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    tasks = sorted({r["task"] for r in rows})
    fig, axes = plt.subplots(len(tasks), 3, figsize=(12, 3.2 * len(tasks)), squeeze=False, constrained_layout=True)
    colours = dict(zip(MODELS, plt.rcParams["axes.prop_cycle"].by_key()["color"]))  # one per model in every panel
    for t, task in enumerate(tasks):
        for name, turned in ((n, view) for n in MODELS for view in (False, True)):
            mine = [r for r in rows if r["task"] == task and r["model"] == name and r.get("turned_view", False) == turned]
            steps = sorted({r["step"] for r in mine})
            if not steps:
                continue
            for ax, key, label in zip(axes[t], ("execution_mm", "execution_deg", "success_rate"), ("execution error (mm)", "execution error (deg)", "success")):
                values = [[r[key] for r in mine if r["step"] == s] for s in steps]
                mean = np.array([np.mean(v) for v in values])
                lo, hi = np.array([np.min(v) for v in values]), np.array([np.max(v) for v in values])
                style = dict(color=colours[name], linestyle="--" if turned else "-")  # the turned view dashed
                ax.plot(steps, mean, marker="o", label=name + (" + turned view" if turned else ""), **style)
                ax.fill_between(steps, lo, hi, alpha=0.15, color=colours[name])
                ax.set_title(f"{task}: {label}")
                ax.set_xlabel("training steps")
        axes[t][2].legend(fontsize="small")
    atomic_write(out, lambda tmp: fig.savefig(tmp, format="png", dpi=90))
    plt.close(fig)


def table(rows: list[dict]) -> str:
    lines = [
        "| task | model | step | seeds | attention mm | attention deg | transport mm | transport deg | execution mm | execution deg | success |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    groups = sorted({(r["task"], r["model"], r.get("turned_view", False), r["step"]) for r in rows}, key=lambda g: (g[0], list(MODELS).index(g[1]), g[2], g[3]))
    for task, name, turned, step in groups:
        mine = [r for r in rows if (r["task"], r["model"], r.get("turned_view", False), r["step"]) == (task, name, turned, step)]

        def cell(key: str, scale: float = 1.0, fmt: str = ".2f") -> str:
            v = np.array([r[key] for r in mine]) * scale
            return f"{v.mean():{fmt}}" + (f" ± {v.std(ddof=1):{fmt}}" if len(v) > 1 else "")  # sample sd

        lines.append(
            f"| {task} | {name}{' + turned view' if turned else ''} | {step} | {len(mine)} | {cell('attention_mm')} | {cell('attention_deg')} | {cell('transport_mm')} | "
            f"{cell('transport_deg')} | {cell('execution_mm')} | {cell('execution_deg')} | {cell('success_rate', 100, '.0f')}% |"
        )
    return "\n".join(lines)


def _key(row: dict) -> tuple:
    return row["task"], row["model"], row["seed"], row["step"], row.get("turned_view", False)


def rows_on_disk(root: Path) -> list[dict]:
    """The rows of every snapshot evaluation under `root`, read back from the run directories'
    `eval-NNNNNN[-turned].json` (finished or not): what `--table-only` tabulates."""
    rows = []
    for path in sorted(root.glob("*-seed*/eval-[0-9][0-9][0-9][0-9][0-9][0-9]*.json")):
        stem = path.stem.removeprefix("eval-")
        step, _, suffix = stem.partition("-")
        if suffix not in ("", "turned"):
            continue  # evaluations of other scripts (e.g. without sub-pixel refinement)
        run = path.parent.name
        head, _, seed = run.rpartition("-seed")
        name = next((m for m in MODELS if head.endswith("-" + m)), None)
        if name is None:
            continue
        summary = summary_of(json.loads(path.read_text()))
        rows.append({"task": head[: -len(name) - 1], "model": name, "seed": int(seed), "step": int(step), "turned_view": suffix == "turned", **{k: summary[k] for k in KEYS}})
    return rows


def run_unit(task: str, name: str, seed: int, args: dict, root: str, done: list) -> list[dict]:
    """Trains one (task, model, seed) to its snapshots and evaluates each one not in `done`; returns the
    new rows. Runs in a worker process when `--workers` > 1."""
    root = Path(root)
    done = {tuple(d) for d in done}
    snapshots = [int(s) for s in args["snapshots"].split(",")]
    train_dir, test_dir = root / f"{task}-train-{args['demos']}", root / f"{task}-test-{args['test']}"
    recipe_name, model_settings = MODELS[name]
    recipe = recipes.get(recipe_name)
    if args["place_anchor"] and name != "baseline":  # the baseline reads the place as Transporter Networks do
        model_settings = {**model_settings, "place_anchor": args["place_anchor"]}
    cfg = recipe.model_config(args["preset"], **model_settings)
    given = {k: args[k] for k in ("batch_size", "lr", "ema") if args[k] is not None}
    run_dir = root / f"{task}-{name}-seed{seed}"
    rows = []
    t0 = time.perf_counter()
    for step, turned in ((s, t) for s in snapshots for t in ((False, True) if args["turned_view"] else (False,))):
        if (task, name, seed, step, turned) in done:
            continue
        tc = recipe.train_config(steps=step, seed=seed, snapshots=tuple(snapshots), turn_objects=args["turn_objects"], **given)
        # A snapshot already on disk is evaluated as it is (training may have gone past it).
        snapshot = run_dir / f"step-{step:06d}.pt"
        ckpt = snapshot if snapshot.is_file() else train(train_dir, run_dir, cfg, tc, progress=False, recipe=recipe.name, inference=recipe.inference)
        model, _ = load_checkpoint(ckpt)
        result = evaluate(model, test_dir, dataclasses.replace(measured_inference(recipe), turned_view=turned), progress=False)
        write_results(result, run_dir / f"eval-{step:06d}{'-turned' if turned else ''}")
        rows.append({"task": task, "model": name, "seed": seed, "step": step, "turned_view": turned, **{k: result["summary"][k] for k in KEYS}})
        s = result["summary"]
        print(f"{task} {name}{' (turned view)' if turned else ''} seed {seed} step {step}: execution {s['execution_mm']:.2f} mm / {s['execution_deg']:.2f} deg, "
              f"success {100 * s['success_rate']:.0f}% ({time.perf_counter() - t0:.0f} s)", flush=True)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--tasks", default="block-insertion-cube,block-insertion-l")
    parser.add_argument("--models", default="baseline,ic-qr,fc-qr")
    parser.add_argument("--seeds", default="0")
    parser.add_argument("--snapshots", default="1000,2000,5000")
    parser.add_argument("--demos", type=int, default=10)
    parser.add_argument("--test", type=int, default=20)
    parser.add_argument("--lr", type=float, default=None, help="for every model (default: each model's recipe's)")
    parser.add_argument("--batch-size", type=int, default=None, help="for every model (default: each model's recipe's)")
    parser.add_argument("--preset", default="cpu")
    parser.add_argument(
        "--place-anchor", choices=("crop", "pick"), default=None,
        help="what the transport of every model but the baseline locates (default: the recipe's, crop; 'pick' for runs trained before it existed)",
    )
    parser.add_argument("--ema", type=float, default=None, help="decay of the weights' moving average, for every model (default: each model's recipe's)")
    parser.add_argument("--turn-objects", action="store_true", help="turn picked objects in place as augmentation, for every model")
    parser.add_argument("--turned-view", action="store_true", help="evaluate every snapshot a second time with the turned view added")
    parser.add_argument(
        "--workers", type=int, default=1,
        help="(task, model, seed) runs trained side by side in processes, the cores split between them (on 2 cores, 2 runs of one "
        "thread each make 1.3x the steps of one run of two threads: BENCHMARKS.md)",
    )
    parser.add_argument("--out", default="runs/policies")
    parser.add_argument("--table-only", action="store_true", help="train nothing: tabulate every snapshot evaluated under --out so far, finished runs or not")
    parser.add_argument("--from-rows", action="store_true", help="train nothing: rewrite --out's table.md from its rows.json (a committed results directory)")
    args = parser.parse_args()
    check_models_and_workers(parser, args, MODELS)
    root = Path(args.out)
    if args.from_rows:
        if not (root / "rows.json").exists():
            parser.error(f"{root}: no rows.json")
        rows = json.loads((root / "rows.json").read_text())
        atomic_write(root / "table.md", lambda p: p.write_text(table(rows) + "\n"))
        print(table(rows))
        return
    if args.table_only:
        rows = rows_on_disk(root)
        if not rows:
            parser.error(f"{root}: no evaluated snapshots")
        atomic_write(root / "table-so-far.md", lambda p: p.write_text(table(rows) + "\n"))
        curves_png(rows, root / "curves-so-far.png")
        print(table(rows))
        return
    root.mkdir(parents=True, exist_ok=True)
    rows_path = root / "rows.json"
    rows: list[dict] = json.loads(rows_path.read_text()) if rows_path.exists() else []
    done = [_key(r) for r in rows]
    units = []
    for task in args.tasks.split(","):
        generate(task, args.demos, "train", root / f"{task}-train-{args.demos}", progress=False)
        generate(task, args.test, "test", root / f"{task}-test-{args.test}", progress=False)
        units += [(task, name, int(seed)) for name in args.models.split(",") for seed in args.seeds.split(",")]

    def record(new: list[dict]) -> None:
        # Merged into what is on disk now, under a lock: another process may share this directory.
        with open(root / ".rows.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            on_disk = json.loads(rows_path.read_text()) if rows_path.exists() else []
            keys = {_key(r) for r in on_disk}
            # Every row as its evaluation on disk reads now (success over episodes, not attempts).
            current = {_key(r): r for r in rows_on_disk(root)}
            rows[:] = [current.get(_key(r), r) for r in on_disk + [r for r in new if _key(r) not in keys]]
            atomic_write(rows_path, lambda p: p.write_text(json.dumps(rows, indent=2)))
            atomic_write(root / "table.md", lambda p: p.write_text(table(rows) + "\n"))
            curves_png(rows, root / "curves.png")

    for new in side_by_side(run_unit, [(*u, vars(args), str(root), done) for u in units], args.workers):
        record(new)  # a unit's rows land when it has finished
    print(table(rows))


if __name__ == "__main__":
    main()
