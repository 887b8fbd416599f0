"""The result of the issue "A precise policy in minutes": candidate recipes that train for fewer steps,
against the `p3` recipe's learning curve (results/policies/crop: 1000 to 5000 steps, three seeds).

Each candidate is the `p3` recipe with some settings changed (CANDIDATES). A unit is (task, candidate,
seed): trained on 10 demonstrations (or fewer, `demos`) (timed: `train-seconds.json`), evaluated on the 20 validation
episodes (the usual test split, which every earlier choice was made on) with plain inference and with
the turned view; `--final` also evaluates on fresh test episodes (seeds from 40001, odd, never used to
choose anything). Resumable: a finished training or evaluation is not redone.

    python benchmarks/results_fewer_steps.py --candidates c4-cos1500 --tasks cube --seeds 0,1,2
    python benchmarks/results_fewer_steps.py --candidates c4-cos1500 --final          # + fresh episodes
    python benchmarks/results_fewer_steps.py --candidates c4-fast-sym --views recipe-one --final --out results/c4-exact   # today's inference, one view
    python benchmarks/results_fewer_steps.py --table-only                             # what is done so far
    python benchmarks/results_fewer_steps.py --failures p3-fast-sym                   # what the lost episodes got wrong

Per-episode rows (with seeds) and the summaries go to results/fewer-steps/<unit>/; the table and the
figure to results/fewer-steps/.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path

import numpy as np
from _common import machine

from p3 import recipes
from p3.config import InferenceConfig, ModelConfig, TrainConfig
from p3.data import generate
from p3.evaluation import evaluate, summary_of, write_results
from p3.files import atomic_write
from p3.model import load_checkpoint
from p3.training import train

# name -> settings over the `p3` recipe (model and training fields alike; `demos`: how many of the
# 10 training demonstrations, default all). p3-cos1000-neg11 is the `p3-fast` recipe.
CANDIDATES = {
    "p3-cos1500": dict(steps=1500, lr_schedule="cosine", warmup_steps=100),
    "c4-cos1500": dict(backbone="c4", steps=1500, lr_schedule="cosine", warmup_steps=100),
    "c4-cos1000": dict(backbone="c4", steps=1000, lr_schedule="cosine", warmup_steps=100),
    "c4-cos1500-lr2e-3": dict(backbone="c4", steps=1500, lr=2e-3, lr_schedule="cosine", warmup_steps=100),
    "p3-cos1000": dict(steps=1000, lr_schedule="cosine", warmup_steps=100),
    "p3-cos1000-neg11": dict(steps=1000, lr_schedule="cosine", warmup_steps=100, place_negatives=11),
    "p3-cos1000-neg11-lr2e-3": dict(steps=1000, lr=2e-3, lr_schedule="cosine", warmup_steps=100, place_negatives=11),
    "p3-fast-sym": dict(steps=1000, lr_schedule="cosine", warmup_steps=100, place_negatives=11, symmetric_labels=True),
    "p3-fast-sym-1demo": dict(demos=1, steps=1000, lr_schedule="cosine", warmup_steps=100, place_negatives=11, symmetric_labels=True),
    "p3-cos2000-neg11": dict(steps=2000, lr_schedule="cosine", warmup_steps=100, place_negatives=11),
    "p3-fast-1demo": dict(demos=1, steps=1000, lr_schedule="cosine", warmup_steps=100, place_negatives=11),
    # p3-fast on the C4 backbone, exact on the workspace's even sides since the fourteenth session (the
    # c4 rows above ran on the network before, equivariant on the odd query crops only).
    "c4-fast-sym": dict(backbone="c4", steps=1000, lr_schedule="cosine", warmup_steps=100, place_negatives=11, symmetric_labels=True),
    "c4-fast-sym-1demo": dict(backbone="c4", demos=1, steps=1000, lr_schedule="cosine", warmup_steps=100, place_negatives=11, symmetric_labels=True),
    # c4-fast-sym with twice the fields (width 0.5 of the cpu preset's 0.25): the plain network's weight
    # count (1.86 M against 0.48 M), about 2.2x the step (BENCHMARKS.md, "The C4 backbone, twice the fields").
    "c4-fast-sym-wide": dict(backbone="c4", width=0.5, steps=1000, lr_schedule="cosine", warmup_steps=100, place_negatives=11, symmetric_labels=True),
    "c4-cos1000-near6": dict(backbone="c4", steps=1000, lr_schedule="cosine", warmup_steps=100, near_negatives=6),
    "p3-cos1000-near6": dict(steps=1000, lr_schedule="cosine", warmup_steps=100, near_negatives=6),
    # p3-fast at batch 4 for the same wall time on a 2-core EPYC (fp32: 1.37x the samples per second of
    # batch 1, benchmarks/bench_step_cost.py --batches): 350 steps, 1400 samples; the learning rate
    # scaled by the square root of the batch, the average's horizon and check cut to the shorter run.
    # p3-fast with 4 of its 8 place negatives inside the 5-degree margin that symmetric labels keep
    # around every positive (1 to 5 degrees off): the lost attempts' place rotations are 3.3-4.7
    # degrees off (RESULTS.md, "what the lost episodes got wrong"), where no negative was ever drawn.
    "p3-fast-sym-near4": dict(steps=1000, lr_schedule="cosine", warmup_steps=100, place_negatives=11, symmetric_labels=True, near_negatives=4, near_negative_deg=5.0),
    "p3-fast-sym-b4": dict(steps=350, batch_size=4, lr=2e-3, lr_schedule="cosine", warmup_steps=35, place_negatives=11, symmetric_labels=True, ema=0.997, average_check_every=175),
}
TASKS = {"cube": "block-insertion-cube", "l": "block-insertion-l"}
SPLITS = {"val": ("test", 0, 20), "test": ("test", 40001, 40)}  # split, first seed, episodes
KEYS = ("attention_mm", "attention_deg", "transport_mm", "transport_deg", "execution_mm", "execution_deg", "success_rate")
MODEL_FIELDS = {f.name for f in dataclasses.fields(ModelConfig)}
TRAIN_FIELDS = {f.name for f in dataclasses.fields(TrainConfig)}


def data_dir(root: Path, task: str, split: str, demos: int = 10) -> Path:
    if split == "train":  # the first `demos` of the same training stream
        return generate(TASKS[task], demos, "train", root / (f"{task}-train" if demos == 10 else f"{task}-train{demos}"), progress=False)
    name, first, n = SPLITS[split]
    return generate(TASKS[task], n, name, root / f"{task}-{split}", seed_start=first, progress=False)


# The inference views evaluated: the scene alone, with the turned view (the recipe's), and with the
# quarter views too (the four turns of the scene; `--four-views`). Each is its own eval file.
VIEWS = {"plain": {"turned_view": False}, "turned": {"turned_view": True}, "four": {"turned_view": True, "quarter_views": True}}
# The inference these runs were evaluated with, pinned (the `p3` recipe's when they ran, before it took
# the pick candidates and the 2 x 36 place search): iterative 3 x 6 / 3 x 12, s = 4, sub-pixel peaks.
INFERENCE = InferenceConfig.iterative(4, 4)
# The recipes' inference of today (`--views recipe,recipe-one`): the four turns of the scene, the pick
# among 49 candidates and the 2 x 36 place search; and the same from the scene alone, the view a C4
# model needs (its turned views are its own view turned, to float rounding).
RECIPE_VIEWS = {
    "recipe": recipes.MEASURED_INFERENCE,
    "recipe-one": dataclasses.replace(recipes.MEASURED_INFERENCE, turned_view=False, quarter_views=False),
}


def inference_of(view: str) -> InferenceConfig:
    return RECIPE_VIEWS[view] if view in RECIPE_VIEWS else dataclasses.replace(INFERENCE, **VIEWS[view])


def eval_stem(results: Path, split: str, view: str) -> Path:
    return results / f"eval-{split}{'' if view == 'plain' else '-' + view}"


def run_unit(root: Path, out: Path, task: str, name: str, seed: int, splits: list[str], views: tuple[str, ...] = ("plain", "turned")) -> list[dict]:
    settings = CANDIDATES[name]
    recipe = recipes.get("p3")
    model_cfg = recipe.model_config(**{k: v for k, v in settings.items() if k in MODEL_FIELDS})
    train_cfg = recipe.train_config(seed=seed, **{k: v for k, v in settings.items() if k in TRAIN_FIELDS})
    unit = f"{task}-{name}-seed{seed}"
    run_dir, results = root / unit, out / unit
    results.mkdir(parents=True, exist_ok=True)
    timing = results / "train-seconds.json"
    final = run_dir / f"step-{train_cfg.steps:06d}.pt"
    if not final.is_file():
        t0 = time.perf_counter()
        train(data_dir(root, task, "train", settings.get("demos", 10)), run_dir, model_cfg, train_cfg, progress=False, recipe=recipe.name, inference=recipe.inference)
        seconds = time.perf_counter() - t0
        if not timing.exists():  # a resumed run's time is only its last part: not recorded
            record = {"seconds": seconds, "steps": train_cfg.steps, "threads": int(os.environ.get("OMP_NUM_THREADS", "0")) or None, "processor": machine()}
            atomic_write(timing, lambda p: p.write_text(json.dumps(record, indent=2)))
    model, _ = load_checkpoint(final)
    rows = []
    for split in splits:
        for view in views:
            stem = eval_stem(results, split, view)
            if not stem.with_suffix(".json").is_file():
                result = evaluate(model, data_dir(root, task, split), inference_of(view), progress=False)
                write_results(result, stem)
            summary = summary_of(json.loads(stem.with_suffix(".json").read_text()))
            rows.append({"task": task, "candidate": name, "seed": seed, "split": split, "view": view, "turned_view": view == "turned", **{k: summary[k] for k in KEYS}})
            print(f"{unit} {split} {view}: success {100 * summary['success_rate']:.0f}%", flush=True)
    return rows


def rows_on_disk(out: Path) -> list[dict]:
    rows = []
    for path in sorted(out.glob("*-seed*/eval-*.json")):
        unit = path.parent.name
        head, _, seed = unit.rpartition("-seed")
        task, _, name = head.partition("-")
        split, _, view = path.stem.removeprefix("eval-").partition("-")
        view = view or "plain"
        summary = summary_of(json.loads(path.read_text()))
        timing = path.parent / "train-seconds.json"
        seconds = json.loads(timing.read_text())["seconds"] if timing.is_file() else None
        rows.append({"task": task, "candidate": name, "seed": int(seed), "split": split, "view": view, "turned_view": view == "turned", "train_seconds": seconds, **{k: summary[k] for k in KEYS}})
    return rows


def failures_table(out: Path, name: str, task: str = "cube") -> str:
    """Where a candidate's failed episodes lose their precision: the median of each module's error
    (against the oracle's labels, before execution) over the episodes that succeeded and over those
    that failed, per split and view, from the per-attempt rows of every seed (an episode may hold more
    than one attempt)."""
    import csv

    lines = [
        "| episodes | view | seeds | attempts that succeeded / all | attention mm / deg, succeeded | failed | transport mm / deg, succeeded | failed |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for split in SPLITS:
        for view in VIEWS:
            files = sorted(out.glob(f"{task}-{name}-seed*/{eval_stem(Path('.'), split, view).name}.csv"))
            rows = [r for f in files for r in csv.DictReader(f.open())]
            if not rows:
                continue
            won = [r for r in rows if r["success"] == "True"]
            lost = [r for r in rows if r["success"] != "True"]

            def med(group: list[dict], module: str) -> str:
                if not group:
                    return "-"
                return f"{np.median([float(r[module + '_mm']) for r in group]):.2f} / {np.median([float(r[module + '_deg']) for r in group]):.2f}"

            episodes = f"{SPLITS[split][2]} {'validation' if split == 'val' else 'fresh test'}"
            lines.append(f"| {episodes} | {view} | {len(files)} | {len(won)} / {len(rows)} | {med(won, 'attention')} | {med(lost, 'attention')} | {med(won, 'transport')} | {med(lost, 'transport')} |")
    return "\n".join(lines)


def mean_sd(values: list[float], scale: float = 1.0, fmt: str = ".2f") -> str:
    v = np.array(values, dtype=float) * scale
    return f"{v.mean():{fmt}}" + (f" ± {v.std(ddof=1):{fmt}}" if len(v) > 1 else "")  # sample sd


def table(rows: list[dict]) -> str:
    lines = [
        "| task | candidate | episodes | view | seeds | success (mean ± sample sd) | per seed | execution mm / deg | transport mm / deg |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    order = [*VIEWS, *RECIPE_VIEWS]
    groups = sorted({(r["task"], r["candidate"], r["split"], order.index(r["view"])) for r in rows})
    for task, name, split, v in groups:
        view = order[v]
        mine = sorted((r for r in rows if (r["task"], r["candidate"], r["split"], r["view"]) == (task, name, split, view)), key=lambda r: r["seed"])
        per_seed = ", ".join(f"{100 * r['success_rate']:.0f}" for r in mine)
        episodes = f"{SPLITS[split][2]} {'validation' if split == 'val' else 'fresh test'}"
        lines.append(
            f"| {task} | {name} | {episodes} | {view} | {len(mine)} | {mean_sd([r['success_rate'] for r in mine], 100, '.0f')}% | {per_seed} | "
            f"{mean_sd([r['execution_mm'] for r in mine])} / {mean_sd([r['execution_deg'] for r in mine])} | "
            f"{mean_sd([r['transport_mm'] for r in mine])} / {mean_sd([r['transport_deg'] for r in mine])} |"
        )
    return "\n".join(lines)


OLD_CURVE = Path("results/policies/crop/rows.json")  # the `p3` recipe before this issue, snapshots 1000-5000
OLD_TASKS = {"block-insertion-cube": "cube", "block-insertion-l": "l"}


def figure(rows: list[dict], out: Path, seconds_per_step: float) -> None:
    """Success against steps (and the minutes they take at `seconds_per_step`) per task and view: the
    old recipe's snapshots (mean and each seed) and every candidate's final model (each seed, mean)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    old = [r for r in json.loads(OLD_CURVE.read_text()) if r["model"] == "ic-qr"] if OLD_CURVE.is_file() else []
    rows = [r for r in rows if r["split"] == "val" and r["view"] in ("plain", "turned")]
    tasks = [t for t in TASKS if any(r["task"] == t for r in rows) or any(OLD_TASKS[r["task"]] == t for r in old)]
    fig, axes = plt.subplots(len(tasks), 2, figsize=(11, 3.6 * len(tasks)), squeeze=False, constrained_layout=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    names = sorted({r["candidate"] for r in rows if CANDIDATES[r["candidate"]].get("demos", 10) == 10})  # the old curve's 10 demonstrations
    for t, task in enumerate(tasks):
        for v, turned in enumerate((False, True)):
            ax = axes[t][v]
            mine = [r for r in old if OLD_TASKS[r["task"]] == task and r["turned_view"] == turned]
            steps = sorted({r["step"] for r in mine})
            if steps:
                means = [100 * np.mean([r["success_rate"] for r in mine if r["step"] == s]) for s in steps]
                ax.plot(steps, means, "k-o", label="p3 recipe before (constant lr 1e-3), mean of seeds")
                ax.scatter([r["step"] for r in mine], [100 * r["success_rate"] for r in mine], color="k", alpha=0.3, s=12)
            for i, name in enumerate(names):
                cand = [r for r in rows if r["task"] == task and r["candidate"] == name and r["turned_view"] == turned]
                if not cand:
                    continue
                steps_of = CANDIDATES[name]["steps"]
                ax.scatter([steps_of] * len(cand), [100 * r["success_rate"] for r in cand], color=colours[i % len(colours)], alpha=0.5, s=14)
                ax.plot([steps_of], [100 * np.mean([r["success_rate"] for r in cand])], marker="D", color=colours[i % len(colours)], linestyle="none", label=f"{name} (n = {len(cand)})")
            ax.set_title(f"{task}, {'turned view' if turned else 'plain inference'}: 20 validation episodes")
            ax.set_xlabel(f"training steps (minutes at {seconds_per_step:.2f} s/step: x {seconds_per_step / 60:.4f})")
            ax.set_ylabel("success (%)")
            ax.set_ylim(-5, 105)
            top = ax.secondary_xaxis("top", functions=(lambda x: x * seconds_per_step / 60, lambda m: m * 60 / seconds_per_step))
            top.set_xlabel("minutes of training")
            ax.legend(fontsize="x-small", loc="lower right")
    atomic_write(out, lambda tmp: fig.savefig(tmp, format="png", dpi=90))
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--candidates", default=",".join(CANDIDATES))
    parser.add_argument("--tasks", default="cube,l", help=f"of {', '.join(TASKS)}")
    parser.add_argument("--seeds", default="0")
    parser.add_argument("--final", action="store_true", help="also evaluate on the 40 fresh test episodes")
    parser.add_argument("--four-views", action="store_true", help="also evaluate with the quarter views (the four turns of the scene)")
    parser.add_argument("--views", default=None, help=f"comma-separated, of {', '.join([*VIEWS, *RECIPE_VIEWS])} (default: plain,turned; with --four-views also four)")
    parser.add_argument("--runs", default="runs/fewer-steps", help="data and checkpoints (not committed)")
    parser.add_argument("--out", default="results/fewer-steps")
    parser.add_argument("--table-only", action="store_true")
    parser.add_argument("--failures", metavar="CANDIDATE", help="only the module errors of the cube episodes CANDIDATE won against those it lost")
    parser.add_argument(
        "--seconds-per-step", type=float, default=0.34,
        help="for the figure's minutes axis: the step time of a quiet machine (default: ic-qr exact bf16 on the 2-core Xeon, BENCHMARKS.md)",
    )
    args = parser.parse_args()
    root, out = Path(args.runs), Path(args.out)
    if args.failures:
        print(failures_table(out, args.failures))
        return
    if not args.table_only:
        for name in args.candidates.split(","):
            if name not in CANDIDATES:
                parser.error(f"unknown candidate {name!r}: expected one of {', '.join(CANDIDATES)}")
        for task in args.tasks.split(","):
            if task not in TASKS:
                parser.error(f"unknown task {task!r}: expected one of {', '.join(TASKS)}")
        splits = ["val", "test"] if args.final else ["val"]
        views = tuple(args.views.split(",")) if args.views else ("plain", "turned", "four") if args.four_views else ("plain", "turned")
        for view in views:
            if view not in VIEWS and view not in RECIPE_VIEWS:
                parser.error(f"unknown view {view!r}: expected one of {', '.join([*VIEWS, *RECIPE_VIEWS])}")
        for task in args.tasks.split(","):
            for name in args.candidates.split(","):
                for seed in map(int, args.seeds.split(",")):
                    run_unit(root, out, task, name, seed, splits, views)
    rows = rows_on_disk(out)
    if rows:
        atomic_write(out / "table.md", lambda p: p.write_text(table(rows) + "\n"))
        if any(r["split"] == "val" and r["view"] in ("plain", "turned") for r in rows):  # what the figure draws
            figure(rows, out / "success-against-steps.png", args.seconds_per_step)
        print(table(rows))


if __name__ == "__main__":
    main()
