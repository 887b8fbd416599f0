"""Does a finer first round of the place's rotation search win episodes? The `p3-fast` recipe searched
the place's rotation in 3 rounds of `place_n` angles (the first over the whole turn, each next round's
step a quarter of the last one's). With 12 angles the first round's step is 30 degrees, and the T's
place lands turned by about 120 degrees in a fifth of its episodes. Closed-loop A/B of the same models
(the recipe's inference otherwise: four views, 49 pick candidates) with 12 and more angles, on the
same episodes: validation episodes (odd seeds from 60001) to choose, test episodes (odd seeds from
70001) to check.

    python benchmarks/results_place_search.py --split validation --searches 12,24,36,36x2s6 --models runs/benchmark-cpu/units/block-insertion-t-n10-p3-fast-s0
    python benchmarks/results_place_search.py --table-only

Each model directory holds a `p3 benchmark` unit (config.json, step-001000.pt). Rows with seeds go to
results/place-search/<split>/<unit>/eval-n<SEARCH>.{json,csv}; the table to results/place-search/table.md.
A search is N (3 rounds of N angles, each step a quarter of the last) or NxIsS (I rounds, scale S).
Resumable: an evaluation on disk is not redone. The same runs by hand: `p3 eval --model
UNIT/step-001000.pt --data DATA --pick-candidates 49 --place-n N [--iterations I --place-scale S] --out STEM`.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from results_pick_candidates import evaluate_variants, results_main, sign_test, split_tables

from p3 import recipes

OUT = Path(__file__).resolve().parents[1] / "results" / "place-search"
REFERENCE = "12"  # the paper's place search: 3 rounds of 12 angles


def parse_search(spec: str) -> dict:
    """'36' -> 36 angles a round, 3 rounds, scale 4 (the paper's rounds); '36x2s6' -> 36 angles, 2
    rounds, scale 6."""
    n, _, rest = spec.partition("x")
    iterations, _, scale = rest.partition("s")
    return {"n": int(n), "iterations": int(iterations or 3), "scale": float(scale or 4)}


def evaluate_model(unit_dir: Path, split: str, searches: list[str], episodes: int, data_root: Path) -> None:
    base = dataclasses.replace(recipes.get("p3-fast").inference, pick_candidates=49)
    variants = {f"eval-n{spec}": dataclasses.replace(base, place=dataclasses.replace(base.place, **parse_search(spec))) for spec in searches}
    evaluate_variants(unit_dir, split, variants, episodes, data_root, OUT)


TABLE_HEADER = f"""| unit | episodes | place search (angles x rounds) | strict | loose | against {REFERENCE}: won / lost, strict (sign test p) | loose won / lost | places off by > 60 degrees | transport deg (median) | execution mm / deg | evaluation s |
|---|---|---|---|---|---|---|---|---|---|---|"""


def table() -> str:
    return split_tables(OUT, TABLE_HEADER, split_rows)


def split_rows(root: Path) -> list[str]:
    lines = []
    for unit_dir in sorted(p for p in root.iterdir() if p.is_dir()):
        runs = {p.stem.removeprefix("eval-n"): json.loads(p.read_text()) for p in unit_dir.glob("eval-n*.json")}
        if REFERENCE not in runs:
            continue
        ref = {e["seed"]: e for e in runs[REFERENCE]["episodes"]}
        for n in sorted(runs, key=lambda spec: (parse_search(spec)["n"], spec)):
            run = runs[n]
            now = {e["seed"]: e for e in run["episodes"]}
            seeds = sorted(set(ref) & set(now))
            tallies = []
            for key in ("success", "loose"):
                wins = sum(now[s][key] > ref[s][key] for s in seeds)  # loose is a fraction of objects (kits)
                losses = sum(ref[s][key] > now[s][key] for s in seeds)
                tallies.append((wins, losses))
            versus = "-" if n == REFERENCE else f"{tallies[0][0]} / {tallies[0][1]} (p = {sign_test(*tallies[0]):.3f})"
            loose = "-" if n == REFERENCE else f"{tallies[1][0]} / {tallies[1][1]}"
            off = sum(step["transport_deg"] > 60 for step in run["steps"])
            transport = sorted(step["transport_deg"] for step in run["steps"])
            s = run["summary"]
            lines.append(
                f"| {unit_dir.name} | {len(seeds)} | {n} | {100 * s['success_rate']:.0f}% | {100 * s['loose_success_rate']:.0f}% | {versus} | {loose} | "
                f"{off} of {len(run['steps'])} | {transport[len(transport) // 2]:.2f} | {s['execution_mm']:.2f} / {s['execution_deg']:.2f} | {run.get('seconds', float('nan')):.0f} |"
            )
    return lines


BEFORE = OUT / "cpu-toml-3x12-episodes.csv"  # cpu.toml's episodes as they stood with 3 x 12
STORE = OUT.parent / "benchmark-cpu" / "benchmark.sqlite"


def benchmark_table() -> str:
    """cpu.toml's `p3-fast` units tested again with the recipe's search, against their rows with 3 x 12
    (the episodes file kept from before), on the same 100 episodes each: the units of the store whose
    place search is no longer 3 x 12."""
    import csv
    import sqlite3

    if not (BEFORE.is_file() and STORE.is_file()):
        return ""
    before: dict[str, dict[int, tuple[float, float]]] = {}
    with BEFORE.open() as f:
        for row in csv.DictReader(f):
            before.setdefault(row["unit"], {})[int(row["episode_seed"])] = (float(row["success"]), float(row["loose"]))
    db = sqlite3.connect(STORE)
    lines = []
    pooled = [0, 0, 0]  # strict won, lost, episodes
    for unit, task, inference, episodes, settings in db.execute("SELECT unit, task, inference, episodes, settings FROM results WHERE recipe = 'p3-fast' ORDER BY unit"):
        place = json.loads(inference)["place"]
        if (place["n"], place["iterations"]) == (12, 3) or unit not in before:
            continue
        if json.loads(settings or "{}").get("trained_on", task) != task:  # another model since (the unseen kits): not the search's change
            continue
        now = {e["seed"]: (float(e["success"]), float(e["loose"])) for e in json.loads(episodes)}
        seeds = sorted(set(now) & set(before[unit]))
        cells = []
        for i in (0, 1):
            old, new = (sum(d[s][i] for s in seeds) / len(seeds) for d in (before[unit], now))
            wins = sum(now[s][i] > before[unit][s][i] for s in seeds)
            losses = sum(before[unit][s][i] > now[s][i] for s in seeds)
            cells.append(f"{100 * old:.0f}% -> {100 * new:.0f}% ({wins} / {losses}, p = {sign_test(wins, losses):.3f})")
            if i == 0:
                pooled = [pooled[0] + wins, pooled[1] + losses, pooled[2] + len(seeds)]
        lines.append(f"| {unit} | {len(seeds)} | {place['iterations']} x {place['n']}, s = {place['scale']:g} | {cells[0]} | {cells[1]} |")
    if not lines:
        return ""
    header = [
        "### cpu.toml's 100 episodes (odd seeds from 100001): its `p3-fast` units tested again",
        "",
        "| unit | episodes | place search | strict, 3 x 12 -> now (won / lost, sign test p) | loose (kits: objects matched) |",
        "|---|---|---|---|---|",
    ]
    won, lost, n = pooled
    summary = f"Pooled, strict: {won} episodes won, {lost} lost of {n} ({100 * (won - lost) / n:+.1f} points), exact sign test p = {sign_test(won, lost):.4f}."
    return "\n".join(header + lines + ["", summary, ""])


def main() -> None:
    results_main(
        __doc__, OUT, lambda model, args: evaluate_model(model, args.split, args.searches.split(","), args.episodes, args.data), lambda: table() + benchmark_table(),
        lambda parser: parser.add_argument("--searches", default="12,36", help="comma-separated place searches: N or NxIsS (see above)"),
    )


if __name__ == "__main__":
    main()
