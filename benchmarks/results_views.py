"""Which views should `p3-fast` infer with: the turned view alone, or the four turns of the scene?

The recipe took the four turns on validation episodes of the cube and the L; the benchmark's other
insertion tasks then split (+15, -10, +10, -25 points on 20 episodes each). This evaluates the kept
final snapshots of the benchmark (`p3 benchmark examples/benchmarks/ten-demos.toml`, one model per task)
on fresh test episodes that no choice has seen (odd seeds from 50001), with plain inference, the turned
view and the four turns, the same episodes for all three, and reports the paired difference of the two
candidates per task and pooled (with the exact two-sided sign test on the episodes where they differ).

    python benchmarks/results_views.py --runs runs/benchmark-ten --episodes 60
    python benchmarks/results_views.py --table-only

Per-episode rows (with seeds) go to results/views/<unit>/eval-<view>.{json,csv}; the table to
results/views/table.md, the figure to results/views/views.png. Resumable: an evaluation on disk is not redone.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import torch

from p3 import recipes
from p3.data import generate
from p3.evaluation import evaluate, write_results
from p3.files import atomic_write
from p3.model import load_checkpoint

FIRST_SEED = 50001
VIEWS = {"plain": {"turned_view": False, "quarter_views": False}, "turned": {"turned_view": True, "quarter_views": False}, "four": {"turned_view": True, "quarter_views": True}}
OUT = Path(__file__).resolve().parents[1] / "results" / "views"


def units(runs: Path, recipe: str) -> list[tuple[str, str, Path]]:
    """(unit, task, final snapshot) of each finished unit of `recipe` in a benchmark directory."""
    found = []
    for config_path in sorted((runs / "units").glob(f"*-{recipe}-s*/config.json")):
        config = json.loads(config_path.read_text())
        snapshots = sorted(config_path.parent.glob("step-*.pt"))
        if snapshots:
            found.append((config_path.parent.name, config["data"]["task"], snapshots[-1]))
    return found


def evaluate_unit(unit: str, task: str, snapshot: Path, data_root: Path, episodes: int) -> None:
    data = generate(task, episodes, "test", data_root / f"{task}-fresh{FIRST_SEED}", seed_start=FIRST_SEED, progress=False)
    model, _ = load_checkpoint(snapshot)
    base = recipes.get("p3-fast")
    for view, settings in VIEWS.items():
        stem = OUT / unit / f"eval-{view}"
        if stem.with_suffix(".json").is_file() and json.loads(stem.with_suffix(".json").read_text())["summary"]["episodes"] >= episodes:
            continue
        result = evaluate(model, data, base.inference_config(**settings), episodes=episodes, progress=False)
        stem.parent.mkdir(parents=True, exist_ok=True)
        write_results(result, stem)
        print(f"{unit} {view}: strict {100 * result['summary']['success_rate']:.0f}%, loose {100 * result['summary']['loose_success_rate']:.0f}%", flush=True)


def sign_test(wins: int, losses: int) -> float:
    """Exact two-sided binomial test of `wins` against `losses` at even odds."""
    n = wins + losses
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, k) for k in range(0, min(wins, losses) + 1)) / 2**n
    return min(1.0, 2 * tail)


def table() -> str:
    lines = [
        f"Fresh test episodes (odd seeds from {FIRST_SEED}), the same episodes for every view; strict success "
        "(p3's physical test), in %. `four - turned`: the paired difference; wins / losses: episodes that only "
        "one of the two got right.",
        "",
        "| unit | episodes | plain | turned view | four turns | four - turned | wins / losses | loose: turned / four | execution mm / deg: turned; four |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    total_wins = total_losses = total_n = 0
    diffs = []
    for unit_dir in sorted(p for p in OUT.iterdir() if p.is_dir()):
        runs = {}
        for view in VIEWS:
            path = unit_dir / f"eval-{view}.json"
            if path.is_file():
                runs[view] = json.loads(path.read_text())
        if "turned" not in runs or "four" not in runs:
            continue
        turned = {e["seed"]: e for e in runs["turned"]["episodes"]}
        four = {e["seed"]: e for e in runs["four"]["episodes"]}
        seeds = sorted(set(turned) & set(four))
        wins = sum(four[s]["success"] and not turned[s]["success"] for s in seeds)
        losses = sum(turned[s]["success"] and not four[s]["success"] for s in seeds)
        rate = {v: 100 * r["summary"]["success_rate"] for v, r in runs.items()}
        loose = {v: 100 * r["summary"]["loose_success_rate"] for v, r in runs.items()}
        diff = 100 * (wins - losses) / len(seeds)
        if unit_dir.name.startswith("block-insertion"):  # kits are scored by the fraction of objects (loose): not pooled
            diffs.append(diff)
            total_wins, total_losses, total_n = total_wins + wins, total_losses + losses, total_n + len(seeds)
        plain = f"{rate['plain']:.0f}" if "plain" in rate else "-"
        execution = "; ".join(f"{runs[v]['summary']['execution_mm']:.2f} / {runs[v]['summary']['execution_deg']:.2f}" for v in ("turned", "four"))
        lines.append(f"| {unit_dir.name} | {len(seeds)} | {plain} | {rate['turned']:.0f} | {rate['four']:.0f} | {diff:+.1f} | {wins} / {losses} | {loose['turned']:.0f} / {loose['four']:.0f} | {execution} |")
    if diffs:
        mean = sum(diffs) / len(diffs)
        sd = math.sqrt(sum((d - mean) ** 2 for d in diffs) / (len(diffs) - 1)) if len(diffs) > 1 else float("nan")
        lines += [
            "",
            f"Pooled over the {len(diffs)} insertion models and {total_n} episodes: four - turned {100 * (total_wins - total_losses) / total_n:+.1f} points "
            f"(per model {mean:+.1f} ± {sd:.1f}, sample sd, n = {len(diffs)}); wins / losses {total_wins} / {total_losses}, "
            f"exact sign test p = {sign_test(total_wins, total_losses):.3f}.",
        ]
    return "\n".join(lines) + "\n"


def figure(path: Path) -> None:
    """Strict success per model under the three views, with the exact binomial 95% interval of each rate."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt
    from scipy.stats import binomtest

    units = [d for d in sorted(OUT.iterdir()) if d.name.startswith("block-insertion") and all((d / f"eval-{v}.json").is_file() for v in VIEWS)]
    fig, ax = plt.subplots(figsize=(1.3 * len(units) + 2, 3.6))
    width = 0.27
    for i, view in enumerate(VIEWS):
        rates, low, high = [], [], []
        for d in units:
            summary = json.loads((d / f"eval-{view}.json").read_text())
            n = len(summary["episodes"])
            k = sum(bool(e["success"]) for e in summary["episodes"])
            interval = binomtest(k, n).proportion_ci()
            rates.append(100 * k / n)
            low.append(100 * (k / n - interval.low))
            high.append(100 * (interval.high - k / n))
        x = [j + (i - 1) * width for j in range(len(units))]
        ax.bar(x, rates, width, yerr=[low, high], capsize=2, color=f"C{i}", label={"plain": "plain", "turned": "turned view", "four": "four turns (the recipe's)"}[view])
    ax.set_xticks(range(len(units)), [d.name.removeprefix("block-insertion-").split("-n10-")[0] for d in units], rotation=20)
    ax.set_ylabel("strict success (%)")
    ax.set_ylim(0, 100)
    ax.set_title(f"p3-fast, seed 0, on fresh test episodes (seeds from {FIRST_SEED}); bars: exact 95% intervals", fontsize=9)
    ax.legend(fontsize=8, loc="upper right", ncols=3)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    atomic_write(path, lambda p: fig.savefig(p, dpi=120, format="png"))
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=Path, default=Path("runs/benchmark-ten"), help="a `p3 benchmark` output directory")
    parser.add_argument("--recipe", default="p3-fast")
    parser.add_argument("--episodes", type=int, default=60)
    parser.add_argument("--tasks", default="", help="comma-separated task names (default: every finished unit)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--table-only", action="store_true")
    args = parser.parse_args()
    if not args.table_only:
        torch.set_num_threads(args.threads)
        wanted = set(filter(None, args.tasks.split(",")))
        for unit, task, snapshot in units(args.runs, args.recipe):
            if not wanted or task in wanted:
                evaluate_unit(unit, task, snapshot, args.runs / "data", args.episodes)
    text = table()
    OUT.mkdir(parents=True, exist_ok=True)
    atomic_write(OUT / "table.md", lambda p: p.write_text(text))
    figure(OUT / "views.png")
    print(text)


if __name__ == "__main__":
    main()
