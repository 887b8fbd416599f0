"""What the sub-pixel refinement of the position logits buys: the snapshots of `results_policies.py`
evaluated again with the plain argmax (`InferenceConfig(subpixel=False)`, the paper's read-out), plain
and with the turned view, beside their evaluations with refinement. Inference only: no training.

    python benchmarks/results_subpixel.py --root runs/policies-ema --model ic-qr --seeds 0,1,2 --step 5000 --out results/policies/subpixel-off
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from results_policies import MODELS, measured_inference

from p3 import recipes
from p3.evaluation import evaluate, summary_of, write_results
from p3.files import atomic_write
from p3.model import load_checkpoint


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--root", default="runs/policies-ema", help="an --out directory of results_policies.py")
    parser.add_argument("--task", default="block-insertion-cube")
    parser.add_argument("--model", default="ic-qr", choices=list(MODELS))
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--step", type=int, default=5000)
    parser.add_argument("--test", type=int, default=20)
    parser.add_argument("--out", default="runs/subpixel-off")
    args = parser.parse_args()
    root, out = Path(args.root), Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    lines = ["| seed | view | refinement | attention mm | transport mm | execution mm | execution deg | success |", "|---|---|---|---|---|---|---|---|"]
    for seed in map(int, args.seeds.split(",")):
        run = root / f"{args.task}-{args.model}-seed{seed}"
        model, _ = load_checkpoint(run / f"step-{args.step:06d}.pt")
        for turned in (False, True):
            suffix = "-turned" if turned else ""
            with_refinement = run / f"eval-{args.step:06d}{suffix}.json"
            if not with_refinement.is_file():
                raise SystemExit(f"{with_refinement}: evaluate the snapshot with results_policies.py{' --turned-view' if turned else ''} first")
            plain = out / f"seed{seed}-eval-{args.step:06d}-nosubpixel{suffix}"
            if plain.with_suffix(".json").is_file():
                off = summary_of(json.loads(plain.with_suffix(".json").read_text()))
            else:
                # The inference results_policies.py evaluated the snapshot with, less the sub-pixel refinement.
                inference = dataclasses.replace(measured_inference(recipes.get(MODELS[args.model][0])), subpixel=False, turned_view=turned)
                off = evaluate(model, root / f"{args.task}-test-{args.test}", inference, progress=False)
                write_results(off, plain)
                off = off["summary"]
            on = summary_of(json.loads(with_refinement.read_text()))
            for name, s in (("off", off), ("on", on)):
                lines.append(
                    f"| {seed} | {'turned' if turned else 'plain'} | {name} | {s['attention_mm']:.2f} | {s['transport_mm']:.2f} | "
                    f"{s['execution_mm']:.2f} | {s['execution_deg']:.2f} | {100 * s['success_rate']:.0f}% |"
                )
            print(lines[-2], lines[-1], sep="\n", flush=True)
    atomic_write(out / "table.md", lambda p: p.write_text("\n".join(lines) + "\n"))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
