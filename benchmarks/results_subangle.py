"""Inference settings of one trained model compared on the same episodes: the recipe's rotation
search as it is, with the best angle refined between the last round's candidates (`--subangle`), and
with a fourth round (a finer search at a third more cost), each without and with the turned view.
Nothing is trained here: the models are checkpoints (the benchmark's units, for example). Paired: every
setting sees the same episodes, so the episodes where two settings differ say more than two rates.

    python benchmarks/results_subangle.py --model block-insertion-cube=runs/benchmark-ten/units/block-insertion-cube-n10-p3-fast-s0/step-001000.pt
    python benchmarks/results_subangle.py --table-only      # the table of what is on disk

Splits: `val` is the usual 20 test episodes (odd seeds 1-39, where choices are made), `test` 40 fresh
ones (odd seeds from 40001, as in results_fewer_steps.py). Per-episode rows land in
results/subangle/<task>--<name>/eval-<split>-<setting>.json|csv.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

from p3.data import generate
from p3.evaluation import evaluate, write_results
from p3.files import atomic_write
from p3.model import load_checkpoint

SPLITS = {"val": (0, 20), "test": (40001, 40)}  # first seed of the test split, episodes
SETTINGS = ("search", "subangle", "four-rounds")


def inference_of(base, setting: str, turned: bool):
    pick, place = base.pick, base.place
    if setting == "subangle":
        pick, place = dataclasses.replace(pick, refine=True), dataclasses.replace(place, refine=True)
    elif setting == "four-rounds":
        pick, place = dataclasses.replace(pick, iterations=pick.iterations + 1), dataclasses.replace(place, iterations=place.iterations + 1)
    return dataclasses.replace(base, pick=pick, place=place, turned_view=turned, quarter_views=turned and base.quarter_views)


def run(task: str, name: str, checkpoint: Path, data: Path, out: Path, splits: list[str], settings: tuple[str, ...] = SETTINGS) -> None:
    from p3 import recipes

    model, ckpt = load_checkpoint(checkpoint)
    base = recipes.get(ckpt.get("recipe") or "p3").inference
    if ckpt.get("inference"):
        from p3.config import InferenceConfig

        base = InferenceConfig.from_dict(ckpt["inference"])
    results = out / f"{task}--{name}"
    results.mkdir(parents=True, exist_ok=True)
    for split in splits:
        first, n = SPLITS[split]
        test_dir = generate(task, n, "test", data / f"{task}-{split}", seed_start=first, progress=False)
        for turned in (False, True):
            for setting in settings:
                stem = results / f"eval-{split}-{setting}{'-turned' if turned else ''}"
                if not stem.with_suffix(".json").is_file():
                    write_results(evaluate(model, test_dir, inference_of(base, setting, turned), progress=False), stem)
                s = json.loads(stem.with_suffix(".json").read_text())["summary"]
                print(f"{task} {name} {split} {setting}{' turned' if turned else ''}: {100 * s['success_rate']:.0f}%", flush=True)


def table(out: Path) -> str:
    lines = [
        "| task | model | episodes | view | search | success | differs from the search's (won / lost) | transport deg | attention deg | execution mm / deg |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for unit in sorted(p for p in out.iterdir() if p.is_dir()):
        task, _, name = unit.name.partition("--")
        for split in SPLITS:
            for turned in ("", "-turned"):
                runs = {s: unit / f"eval-{split}-{s}{turned}.json" for s in SETTINGS}
                runs = {s: p for s, p in runs.items() if p.is_file()}
                if "search" not in runs:
                    continue
                data = {s: json.loads(p.read_text()) for s, p in runs.items()}
                reference = {e["seed"]: e["success"] for e in data["search"]["episodes"]}
                for s in data:
                    episodes, summary = data[s]["episodes"], data[s]["summary"]
                    won = sum(e["success"] and not reference[e["seed"]] for e in episodes)
                    lost = sum(reference[e["seed"]] and not e["success"] for e in episodes)
                    rate = np.mean([e["success"] for e in episodes])
                    label = f"{SPLITS[split][1]} {'validation' if split == 'val' else 'fresh test'}"
                    lines.append(
                        f"| {task} | {name} | {label} | {'turned' if turned else 'plain'} | {s} | {100 * rate:.0f}% | "
                        f"{'-' if s == 'search' else f'{won} / {lost}'} | {summary['transport_deg']:.2f} | {summary['attention_deg']:.2f} | "
                        f"{summary['execution_mm']:.2f} / {summary['execution_deg']:.2f} |"
                    )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", action="append", default=[], metavar="TASK=CHECKPOINT", help="a trained model and its task (repeatable)")
    parser.add_argument("--name", default="p3-fast-s0", help="what the models are called in the table (default: p3-fast-s0)")
    parser.add_argument("--splits", default="val,test", help="val (the usual 20), test (40 fresh), or both (default)")
    parser.add_argument("--settings", default=",".join(SETTINGS), help=f"which of {', '.join(SETTINGS)} (default: all; 'search' is the reference)")
    parser.add_argument("--data", default="runs/subangle-data", help="where the test episodes are generated")
    parser.add_argument("--out", default="results/subangle", help="per-episode rows and table.md")
    parser.add_argument("--table-only", action="store_true", help="evaluate nothing; the table of what is on disk")
    args = parser.parse_args()
    out = Path(args.out)
    if not args.table_only:
        splits, settings = args.splits.split(","), tuple(args.settings.split(","))
        bad = [s for s in splits if s not in SPLITS] + [s for s in settings if s not in SETTINGS]
        if bad or not args.model:
            parser.error(f"unknown splits or settings {bad}" if bad else "give at least one --model TASK=CHECKPOINT")
        for spec in args.model:
            task, sep, path = spec.partition("=")
            if not sep or not Path(path).is_file():
                parser.error(f"--model {spec!r}: expected TASK=CHECKPOINT with an existing checkpoint")
            run(task, args.name, Path(path), Path(args.data), out, splits, settings if "search" in settings else ("search", *settings))
    out.mkdir(parents=True, exist_ok=True)
    text = table(out)
    atomic_write(out / "table.md", lambda p: p.write_text(text))
    print(text)


if __name__ == "__main__":
    main()
