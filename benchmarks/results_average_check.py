"""How far the averaged weights of a module are from its last iterate on the training demonstrations,
snapshot by snapshot: the evidence for `p3.training.check_average`'s tolerance. For every snapshot
`step-NNNNNN.pt` of the given run directories (trained with `--ema`), the mean attention and transport
errors on the run's own training demonstrations with both weight sets, and whether the check would
restart the average. Resumable: rows already in the output are not recomputed.

    python benchmarks/results_average_check.py runs/policies-ema/*-seed* --out results/policies/average-check
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from p3.data import Demonstrations
from p3.files import atomic_write
from p3.model import load_checkpoint
from p3.training import average_broken, average_errors


def table(rows: list[dict]) -> str:
    lines = [
        "| run | step | module | averaged mm | last mm | averaged deg | last deg | restart |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['run']} | {r['step']} | {r['module']} | {r['averaged_mm']:.2f} | {r['last_mm']:.2f} | {r['averaged_deg']:.2f} | "
            f"{r['last_deg']:.2f} | {'yes' if r['restart'] else ''} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("runs", nargs="+", help="run directories holding step-NNNNNN.pt snapshots of a model trained with --ema")
    parser.add_argument("--out", default="runs/average-check")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows_path = out / "rows.json"
    rows: list[dict] = json.loads(rows_path.read_text()) if rows_path.exists() else []
    done = {(r["run"], r["step"]) for r in rows}
    for run in map(Path, args.runs):
        config = json.loads((run / "config.json").read_text())
        demos = Demonstrations(config["data"])
        for snapshot in sorted(run.glob("step-*.pt")):
            averaged, ckpt = load_checkpoint(snapshot)
            if (run.name, ckpt["step"]) in done:
                continue
            if "attention_ema" not in ckpt:
                raise SystemExit(f"{snapshot}: trained without a weight average (--ema)")
            last, _ = load_checkpoint(snapshot, averaged=False)
            t0 = time.perf_counter()
            for module, e in average_errors(averaged, last, demos).items():
                rows.append({"run": run.name, "step": ckpt["step"], "module": module, **e, "restart": average_broken(e)})
            print(f"{run.name} step {ckpt['step']}: " + ", ".join(
                f"{r['module']} {r['averaged_mm']:.2f}/{r['last_mm']:.2f} mm {r['averaged_deg']:.2f}/{r['last_deg']:.2f} deg" for r in rows[-2:]
            ) + f" ({time.perf_counter() - t0:.0f} s)", flush=True)
            atomic_write(rows_path, lambda p: p.write_text(json.dumps(rows, indent=2)))
            atomic_write(out / "table.md", lambda p: p.write_text(table(rows) + "\n"))
    print(table(rows))


if __name__ == "__main__":
    main()
