"""Pairs the per-episode rows of --turn-objects runs against their plain arms (same validation
episodes, same seeds) and prints strict success, episodes won / lost and a two-sided sign test.

    python results/turn-objects/compare.py results/turn-objects
"""

import csv
import sys
from math import comb
from pathlib import Path


def rows(path: Path) -> dict[int, bool]:
    """Episode seed -> strict success (an episode's rows share a seed; it succeeds when its last step does)."""
    out: dict[int, bool] = {}
    with path.open() as f:
        for r in csv.DictReader(f):
            out[int(r["seed"])] = r["success"] == "True"
    return out


def sign_p(won: int, lost: int) -> float:
    n = won + lost
    k = min(won, lost)
    return min(1.0, 2 * sum(comb(n, i) for i in range(k + 1)) / 2**n) if n else 1.0


ASYMMETRIC = ("l-", "t-")  # the tasks whose object has no rotational symmetry


def main(root: Path) -> None:
    total_won = total_lost = 0
    groups = {"no symmetry (L, T)": [0, 0], "symmetric": [0, 0]}
    print("| pair | episodes | strict without | strict with | won / lost | sign p |\n|---|---|---|---|---|---|")
    for turned in sorted(root.glob("*-turned-eval.csv")):
        plain = turned.with_name(turned.name.replace("-turned-", "-plain-"))
        if not plain.exists():
            continue
        a, b = rows(plain), rows(turned)
        if a.keys() != b.keys():
            raise SystemExit(f"{plain} and {turned}: not the same episodes")
        seeds = sorted(a)
        won = sum(b[s] and not a[s] for s in seeds)
        lost = sum(a[s] and not b[s] for s in seeds)
        total_won, total_lost = total_won + won, total_lost + lost
        name = turned.name.removesuffix("-turned-eval.csv")
        group = groups["no symmetry (L, T)" if name.startswith(ASYMMETRIC) else "symmetric"]
        group[0], group[1] = group[0] + won, group[1] + lost
        print(f"| {name} | {len(seeds)} | {sum(a[s] for s in seeds) / len(seeds):.0%} | {sum(b[s] for s in seeds) / len(seeds):.0%} | {won} / {lost} | {sign_p(won, lost):.2f} |")
    print()
    for label, (won, lost) in groups.items():
        print(f"{label}: {won} won, {lost} lost, sign p = {sign_p(won, lost):.3f}")
    print(f"all: {total_won} won, {total_lost} lost, sign p = {sign_p(total_won, total_lost):.3f}")


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "runs/turn-objects"))
