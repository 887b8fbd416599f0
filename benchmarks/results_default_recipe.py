"""Which recipe should `p3 train` default to? The `p3` recipe trains 5000 steps, `p3-fast` 1000 (a fifth
of the time), and since their last comparison `p3-fast`'s inference gained the four turns of the scene,
the pick among 49 candidates and a place search of 2 x 36 angles, none of which the `p3` recipe's
inference (turned view, argmax pick, 3 x 12) has. This compares them at the same inference: snapshots
of one `p3` run (1000 to 5000 steps) and a `p3-fast` model, each with both recipes' inferences, on
the same episodes (validation: odd seeds from 60001, to choose; test: odd seeds from 70001, to check).

    p3 train --data runs/benchmark-cpu/data/block-insertion-cube-train --episodes 10 --out runs/p3-cube-5000 --snapshots 1000,2000,3000
    python benchmarks/results_default_recipe.py --split validation --models runs/p3-cube-5000,runs/benchmark-cpu/units/block-insertion-cube-n10-p3-fast-s0
    python benchmarks/results_default_recipe.py --table-only

Rows with seeds go to results/default-recipe/<split>/<run>-<step>/<inference>.{json,csv}, the table to
results/default-recipe/table.md. Resumable: an evaluation on disk is not redone.
"""

from __future__ import annotations

import json
from pathlib import Path

from results_pick_candidates import evaluate_variants, results_main, sign_test, split_tables

from p3 import recipes

OUT = Path(__file__).resolve().parents[1] / "results" / "default-recipe"
INFERENCES = ("p3", "p3-fast")  # each recipe's inference, by recipe name


def evaluate_run(run_dir: Path, split: str, episodes: int, data_root: Path) -> None:
    recipe = json.loads((run_dir / "config.json").read_text()).get("recipe", "?")
    variants = {f"{name}-inference": recipes.get(name).inference for name in INFERENCES}
    for snapshot in sorted(run_dir.glob("step-*.pt")):
        evaluate_variants(run_dir, split, variants, episodes, data_root, OUT, snapshot=snapshot, name=f"{recipe}-{snapshot.stem}")


TABLE_HEADER = """| recipe and snapshot | inference | episodes | strict | loose | against the `p3` inference: won / lost (sign test p) | execution mm / deg | evaluation s |
|---|---|---|---|---|---|---|---|"""


def table() -> str:
    return split_tables(OUT, TABLE_HEADER, split_rows)


def split_rows(root: Path) -> list[str]:
    lines = []
    for run_dir in sorted((p for p in root.iterdir() if p.is_dir()), key=lambda p: (p.name.split("-step-")[0], p.name)):
        runs = {p.stem.removesuffix("-inference"): json.loads(p.read_text()) for p in run_dir.glob("*-inference.json")}
        ref = {e["seed"]: e["success"] for e in runs.get("p3", {}).get("episodes", [])}
        for name in INFERENCES:
            if name not in runs:
                continue
            run, s = runs[name], runs[name]["summary"]
            now = {e["seed"]: e["success"] for e in run["episodes"]}
            seeds = sorted(set(ref) & set(now))
            wins, losses = sum(now[k] > ref[k] for k in seeds), sum(ref[k] > now[k] for k in seeds)
            versus = "-" if name == "p3" or not seeds else f"{wins} / {losses} (p = {sign_test(wins, losses):.3f})"
            lines.append(
                f"| {run_dir.name} | `{name}`'s | {len(now)} | {100 * s['success_rate']:.0f}% | {100 * s['loose_success_rate']:.0f}% | {versus} | "
                f"{s['execution_mm']:.2f} / {s['execution_deg']:.2f} | {run.get('seconds', float('nan')):.0f} |"
            )
    return lines


def main() -> None:
    results_main(__doc__, OUT, lambda model, args: evaluate_run(model, args.split, args.episodes, args.data), table)


if __name__ == "__main__":
    main()
