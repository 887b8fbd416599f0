"""Does choosing the pick among the position's top pixels by position and rotation scores together
(`InferenceConfig.pick_candidates`) win episodes? Closed-loop A/B of the same `p3-fast` models (the
recipe's four views) with the position's argmax (1 candidate) and with K candidates, on the same
episodes: validation episodes (odd seeds from 60001) to choose K, test episodes (odd seeds from 70001,
used for nothing else) to report.

    python benchmarks/results_pick_candidates.py --split validation --candidates 1,25,49 --models runs/t-fast/units/block-insertion-t-n10-p3-fast-s0
    python benchmarks/results_pick_candidates.py --split test --candidates 1,49 --models DIR1,DIR2,...
    python benchmarks/results_pick_candidates.py --table-only

Each model directory holds a `p3 benchmark` unit (config.json, step-001000.pt). Rows with seeds go to
results/pick-candidates/<split>/<unit>/eval-k<K>.{json,csv}; the table to results/pick-candidates/table.md.
Resumable: an evaluation on disk is not redone.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from collections.abc import Callable
from pathlib import Path

import torch

from p3 import recipes
from p3.data import generate
from p3.evaluation import evaluate, write_results
from p3.files import atomic_write
from p3.model import load_checkpoint

FIRST_SEED = {"validation": 60001, "test": 70001}
OUT = Path(__file__).resolve().parents[1] / "results" / "pick-candidates"


def sign_test(wins: int, losses: int) -> float:
    """Exact two-sided binomial test of `wins` against `losses` at even odds."""
    n = wins + losses
    if n == 0:
        return 1.0
    return min(1.0, 2 * sum(math.comb(n, k) for k in range(0, min(wins, losses) + 1)) / 2**n)


EVALUATION_SECONDS = "Evaluation seconds: wall time of the whole evaluation on a shared machine (other runs beside it), not a benchmark."


def split_tables(out: Path, header: str, rows: Callable[[Path], list[str]]) -> str:
    """One Markdown table per split found under `out` (validation, then test): its title, `header`
    (the table's first two lines), then rows(the split's directory)."""
    lines = []
    for split in ("validation", "test"):
        root = out / split
        if root.is_dir():
            lines += [f"### {split} episodes (odd seeds from {FIRST_SEED[split]})", "", *header.splitlines(), *rows(root), "", EVALUATION_SECONDS, ""]
    return "\n".join(lines)


def results_main(doc: str, out: Path, evaluate_one: Callable[[Path, argparse.Namespace], None], table: Callable[[], str], add_arguments=None) -> None:
    """The command line the results scripts share: evaluate each of --models on --split (unless
    --table-only), then write the table to out/table.md and print it."""
    parser = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--models", default="", help="comma-separated run directories (`p3 benchmark` units or `p3 train --out`)")
    parser.add_argument("--split", choices=sorted(FIRST_SEED), default="validation")
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--data", type=Path, default=Path("runs/pick-candidates-data"), help="where the split's episodes are generated")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--table-only", action="store_true")
    if add_arguments:
        add_arguments(parser)
    args = parser.parse_args()
    if not args.table_only:
        torch.set_num_threads(args.threads)
        for model in filter(None, args.models.split(",")):
            evaluate_one(Path(model), args)
    text = table()
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / "table.md", lambda p: p.write_text(text))
    print(text)


def evaluate_variants(
    unit_dir: Path, split: str, variants: dict, episodes: int, data_root: Path, out: Path, snapshot: Path | None = None, name: str | None = None
) -> None:
    """Closed-loop evaluations of one run directory's snapshot (default: its last) on the split's
    episodes, one per inference of `variants` (stem -> InferenceConfig), each written to
    out/split/NAME/stem.{json,csv} (NAME: the directory's name); one already on disk with enough
    episodes is not redone."""
    config = json.loads((unit_dir / "config.json").read_text())
    task = config["data"]["task"]
    snapshot = snapshot or sorted(unit_dir.glob("step-*.pt"))[-1]
    data = generate(task, episodes, "test", data_root / f"{task}-{split}{FIRST_SEED[split]}", seed_start=FIRST_SEED[split], progress=False)
    model, _ = load_checkpoint(snapshot)
    for variant, inference in variants.items():
        stem = out / split / (name or unit_dir.name) / variant
        if stem.with_suffix(".json").is_file() and json.loads(stem.with_suffix(".json").read_text())["summary"]["episodes"] >= episodes:
            continue
        started = time.perf_counter()
        result = evaluate(model, data, inference, episodes=episodes, progress=False)
        result["seconds"] = time.perf_counter() - started
        result["snapshot"], result["recipe"] = str(snapshot), config.get("recipe")
        stem.parent.mkdir(parents=True, exist_ok=True)
        write_results(result, stem)
        s = result["summary"]
        print(f"{split} {name or unit_dir.name} {variant}: strict {100 * s['success_rate']:.0f}%, loose {100 * s['loose_success_rate']:.0f}%, {result['seconds']:.0f} s", flush=True)


def evaluate_model(unit_dir: Path, split: str, candidates: list[int], episodes: int, data_root: Path) -> None:
    base = recipes.get("p3-fast").inference
    evaluate_variants(unit_dir, split, {f"eval-k{k}": dataclasses.replace(base, pick_candidates=k) for k in candidates}, episodes, data_root, OUT)


TABLE_HEADER = """| unit | episodes | K | strict | loose | against K = 1: won / lost (sign test p) | pick > 1.5 mm off every segment (first attempts) | attention mm (median) | execution mm / deg | evaluation s |
|---|---|---|---|---|---|---|---|---|---|"""


def table() -> str:
    return split_tables(OUT, TABLE_HEADER, split_rows)


def split_rows(root: Path) -> list[str]:
    lines = []
    pooled: dict[int, list[int]] = {}  # K -> [won, lost, episodes] against K = 1
    for unit_dir in sorted(p for p in root.iterdir() if p.is_dir()):
        runs = {int(p.stem.removeprefix("eval-k")): json.loads(p.read_text()) for p in unit_dir.glob("eval-k*.json")}
        if 1 not in runs:
            continue
        ref = {e["seed"]: e["success"] for e in runs[1]["episodes"]}
        for k in sorted(runs):
            run = runs[k]
            won = {e["seed"]: e["success"] for e in run["episodes"]}
            seeds = sorted(set(ref) & set(won))
            wins = sum(won[s] and not ref[s] for s in seeds)
            losses = sum(ref[s] and not won[s] for s in seeds)
            first: dict[int, dict] = {}
            for step in run["steps"]:
                first.setdefault(step["seed"], step)
            off = sum(s["attention_mm"] > 1.5 for s in first.values())
            att = sorted(s["attention_mm"] for s in first.values())
            s = run["summary"]
            versus = "-" if k == 1 else f"{wins} / {losses} (p = {sign_test(wins, losses):.3f})"
            if k != 1:
                total = pooled.setdefault(k, [0, 0, 0])
                total[0], total[1], total[2] = total[0] + wins, total[1] + losses, total[2] + len(seeds)
            lines.append(
                f"| {unit_dir.name} | {len(seeds)} | {k} | {100 * s['success_rate']:.0f}% | {100 * s['loose_success_rate']:.0f}% | {versus} | "
                f"{off} of {len(first)} | {att[len(att) // 2]:.2f} | {s['execution_mm']:.2f} / {s['execution_deg']:.2f} | {run.get('seconds', float('nan')):.0f} |"
            )
    for k, (wins, losses, n) in sorted(pooled.items()):
        lines += ["", f"Pooled, K = {k} against 1: {wins} episodes won, {losses} lost of {n} ({100 * (wins - losses) / n:+.1f} points), exact sign test p = {sign_test(wins, losses):.4f}."]
    return lines


def main() -> None:
    results_main(
        __doc__, OUT, lambda model, args: evaluate_model(model, args.split, [int(k) for k in args.candidates.split(",")], args.episodes, args.data), table,
        lambda parser: parser.add_argument("--candidates", default="1,49", help="comma-separated K (1: the position's argmax)"),
    )


if __name__ == "__main__":
    main()
