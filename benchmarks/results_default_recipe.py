"""Which recipe should `p3 train` default to? The `p3` recipe trains 5000 steps, `p3-fast` 1000 (a fifth
of the time), and since their last comparison `p3-fast`'s inference gained the four turns of the scene,
the pick among 49 candidates and a place search of 2 x 36 angles, none of which the `p3` recipe's
inference (turned view, argmax pick, 3 x 12) has. This compares them at the same inference: snapshots
of one `p3` run (1000 to 5000 steps) and a `p3-fast` model, each with both recipes' inferences, on
the same episodes (validation: odd seeds from 60001, to choose; test: odd seeds from 70001, to check).

    p3 train --data runs/benchmark-cpu/data/block-insertion-cube-train --episodes 10 --out runs/p3-cube-5000 --snapshots 1000,2000,3000
    python benchmarks/results_default_recipe.py --split validation --steps 1000,3000,5000 --models runs/p3-cube-5000,runs/benchmark-cpu/units/block-insertion-cube-n10-p3-fast-s0
    python benchmarks/results_default_recipe.py --table-only

Rows with seeds go to results/default-recipe/<split>/<run directory's name>-<snapshot>/<inference>.{json,csv},
the table to results/default-recipe/table.md. Resumable: an evaluation on disk is not redone.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from results_pick_candidates import evaluate_variants, results_main, sign_test, split_tables

from p3.config import InferenceConfig, RotationSearch

OUT = Path(__file__).resolve().parents[1] / "results" / "default-recipe"
# Each recipe's inference as it stood when this comparison ran (pinned here, so that the stored rows
# keep their meaning when a recipe changes): the `p3` recipe's turned view with argmax picks and the
# paper's 3 x 12 place search; `p3-fast`'s four views, 49 pick candidates and 2 x 36 place search.
INFERENCES = {
    "p3": InferenceConfig.iterative(4, 4, turned_view=True),
    "p3-fast": dataclasses.replace(InferenceConfig.iterative(4, 4, turned_view=True, quarter_views=True, pick_candidates=49), place=RotationSearch("iterative", 36, iterations=2, scale=6)),
}
REFERENCE = "block-insertion-cube-n10-p3-fast-s0-step-001000"  # cpu.toml's p3-fast cube model, what the others are paired with


def evaluate_run(run_dir: Path, split: str, episodes: int, data_root: Path, steps: set[int] | None = None) -> None:
    """Both inferences on each snapshot of `run_dir` (only those at `steps`, when given)."""
    variants = {f"{name}-inference": inference for name, inference in INFERENCES.items()}
    for snapshot in sorted(run_dir.glob("step-*.pt")):
        if steps and int(snapshot.stem.removeprefix("step-")) not in steps:
            continue
        evaluate_variants(run_dir, split, variants, episodes, data_root, OUT, snapshot=snapshot, name=f"{run_dir.name}-{snapshot.stem}")


TABLE_HEADER = f"""| run and snapshot | recipe | inference | episodes | strict | loose | against the `p3` inference: won / lost (sign test p) | against {REFERENCE} at this inference: won / lost | execution mm / deg | evaluation s |
|---|---|---|---|---|---|---|---|---|---|"""


def paired(now: dict, ref: dict) -> str:
    """Strict episodes won / lost by `now` against `ref` (seed -> success) on the seeds both have."""
    seeds = sorted(set(ref) & set(now))
    wins, losses = sum(now[k] > ref[k] for k in seeds), sum(ref[k] > now[k] for k in seeds)
    return f"{wins} / {losses} of {len(seeds)} (p = {sign_test(wins, losses):.3f})" if seeds else "-"


def successes(path: Path) -> dict:
    return {e["seed"]: e["success"] for e in json.loads(path.read_text())["episodes"]} if path.is_file() else {}


def table() -> str:
    return split_tables(OUT, TABLE_HEADER, split_rows)


def split_rows(root: Path) -> list[str]:
    lines = []
    for run_dir in sorted((p for p in root.iterdir() if p.is_dir()), key=lambda p: (p.name.split("-step-")[0], p.name)):
        for name in INFERENCES:
            path = run_dir / f"{name}-inference.json"
            if not path.is_file():
                continue
            run = json.loads(path.read_text())
            s, now = run["summary"], successes(path)
            versus = "-" if name == "p3" else paired(now, successes(run_dir / "p3-inference.json"))
            against = "-" if run_dir.name == REFERENCE else paired(now, successes(root / REFERENCE / f"{name}-inference.json"))
            lines.append(
                f"| {run_dir.name} | {run.get('recipe', '?')} | `{name}`'s | {len(now)} | {100 * s['success_rate']:.0f}% | {100 * s['loose_success_rate']:.0f}% | {versus} | {against} | "
                f"{s['execution_mm']:.2f} / {s['execution_deg']:.2f} | {run.get('seconds', float('nan')):.0f} |"
            )
    return lines


def main() -> None:
    results_main(
        __doc__, OUT, lambda model, args: evaluate_run(model, args.split, args.episodes, args.data, {int(n) for n in args.steps.split(",") if n}), table,
        lambda parser: parser.add_argument("--steps", default="", help="comma-separated snapshot steps to evaluate (default: every snapshot)"),
    )


if __name__ == "__main__":
    main()
