"""The --turn-objects models on the benchmark's 100 test episodes against the benchmark units' own
rows (results/benchmark-cpu/episodes.csv), episode by episode.

    python results/turn-objects/compare_test.py
"""

import csv
from pathlib import Path

from compare import rows, sign_p

HERE = Path(__file__).parent
bench: dict[str, dict[int, bool]] = {}
with (HERE.parent / "benchmark-cpu" / "episodes.csv").open() as f:
    for r in csv.DictReader(f):
        bench.setdefault(r["unit"], {})[int(r["episode_seed"])] = r["success"] == "1"
print("| task | episodes | strict, benchmark unit | strict, with --turn-objects | won / lost | sign p |\n|---|---|---|---|---|---|")
for task in ("l", "t"):
    path = HERE / f"{task}-s0-turned-test.csv"
    if not path.exists():
        continue
    turned, plain = rows(path), bench[f"block-insertion-{task}-n10-p3-fast-s0"]
    if turned.keys() != plain.keys():
        raise SystemExit(f"{path}: not the benchmark's episodes")
    won = sum(turned[s] and not plain[s] for s in plain)
    lost = sum(plain[s] and not turned[s] for s in plain)
    n = len(plain)
    print(f"| {task.upper()} | {n} | {sum(plain.values()) / n:.0%} | {sum(turned.values()) / n:.0%} | {won} / {lost} | {sign_p(won, lost):.2f} |")
