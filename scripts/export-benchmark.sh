#!/usr/bin/env bash
# Copies the benchmark's results out of its run directory into results/ (what RESULTS.md cites): the
# tables, the figures, every episode, the store, each landed unit's small JSON files, and the headline
# table spliced into RESULTS.md between its headline markers. Checkpoints stay in runs/.
# Usage: scripts/export-benchmark.sh [RUN_DIR]   (default runs/benchmark-cpu, the grid examples/benchmarks/cpu.toml)
set -euo pipefail
cd "$(dirname "$0")/.."
run=${1:-runs/benchmark-cpu}
grid=examples/benchmarks/cpu.toml
out=results/benchmark-cpu
mkdir -p "$out/units"
also=()  # more training seeds of the same cells (examples/benchmarks/cpu-seeds.toml), pooled into them
seeds=runs/benchmark-cpu-seeds
if [ -f "$seeds/benchmark.sqlite" ]; then
    also=(--also "$seeds")
    mkdir -p results/benchmark-cpu-seeds && cp "$seeds/benchmark.sqlite" results/benchmark-cpu-seeds/
fi
p3 benchmark "$grid" --out "$run" "${also[@]}" --table-only --markdown "$out/table.md" --latex "$out/table.tex" \
    --plot "$out/success.png" --episodes "$out/episodes.csv" --compact "$out/glance.md" > /dev/null
cp "$run/benchmark.sqlite" "$out/"
python - "$run" "$out" <<'PY'
import re, shutil, sqlite3, sys
from pathlib import Path
from p3.files import atomic_write

run, out = Path(sys.argv[1]), Path(sys.argv[2])
with sqlite3.connect(run / "benchmark.sqlite") as db:
    landed = {u for (u,) in db.execute("SELECT unit FROM results")}
for unit in sorted(landed):  # the small files of each landed unit (config, checks, times), not its weights
    for f in (run / "units" / unit).glob("*.json"):
        (out / "units" / unit).mkdir(parents=True, exist_ok=True)
        shutil.copy2(f, out / "units" / unit / f.name)
results = Path("RESULTS.md")
text = results.read_text()
table = (out / "glance.md").read_text().strip()
new, n = re.subn(r"<!-- headline-start -->.*?<!-- headline-end -->", lambda m: "<!-- headline-start -->\n" + table + "\n<!-- headline-end -->", text, flags=re.S)
if n != 1:
    sys.exit(f"RESULTS.md: expected one headline block between its markers, found {n}")
atomic_write(results, lambda p: p.write_text(new))
print(f"{len(landed)} landed units exported to {out}; RESULTS.md's headline table updated")
PY
if [ -d runs/benchmark-c4-one-demo ]; then  # the C4 one-demonstration grid beside it
    p3 benchmark "$grid" --out "$run" --also runs/benchmark-c4-one-demo --table-only --plot results/benchmark-c4-one-demo/success-beside-cpu.png > /dev/null
fi
