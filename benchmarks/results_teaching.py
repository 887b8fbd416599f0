"""The paper's Table III in simulation: interactive teaching of cube insertion with the simulated
operator (Gaussian servoing noise, stated below), 10 demonstrations x 500 training steps at the `cpu`
preset, then 20 camera-rendered test set-ups, for the baseline (ic-cr, discrete training and
inference, plain argmax) and ic-cr, fc-cr, ic-qr, fc-qr (exact training, iterative inference s = 4,
sub-pixel refinement); the wall time of each, beside the paper's real-robot success rates.

Resumable: each model's teaching session resumes (`p3 teach` directories under --out), and a finished
evaluation is not redone. Run it again with the same arguments to continue.

    python benchmarks/results_teaching.py --lr 1e-3 --ema 0.999 --out runs/teaching-ema  # Table III as RESULTS.md reports it
    python benchmarks/results_teaching.py --out runs/teaching --models ic-qr   # one model, its recipe's settings
    python benchmarks/results_teaching.py --lr 1e-3 --ema 0.999 --workers 2 --out runs/teaching-ema  # two at a time

With `--workers 2` two models are taught side by side (one core each); a model's row lands when it has
finished, and its wall time is then that of one core.
"""

from __future__ import annotations

import argparse
import dataclasses
import fcntl
import json
from pathlib import Path

import torch
from _common import check_models_and_workers, machine, side_by_side

from p3 import recipes
from p3.config import InferenceConfig
from p3.files import atomic_write
from p3.teach import SimRobot, SimulatedOperator, TeachConfig, evaluate_teaching, read_session, teach

# name -> (recipe, model settings over it): every other setting is the recipe's (p3.recipes) unless
# given on the command line. Table III's inference is the paper's search with one view (the `p3`
# recipe's inference when it ran, pinned in teach_and_evaluate; the paper's protocol has no views)
# unless --turned-view.
MODELS = {
    "baseline": ("baseline", {}),
    "ic-cr": ("p3", {"transport": "cr"}),
    "fc-cr": ("p3", {"attention": "fc", "transport": "cr"}),
    "ic-qr": ("p3", {}),
    "fc-qr": ("p3", {"attention": "fc"}),
}
PAPER = {"baseline": 60, "ic-cr": 70, "fc-cr": 40, "ic-qr": 80, "fc-qr": 95}  # Table III, real UR10e, 20 trials


def table(rows: list[dict]) -> str:
    lines = [
        "| model | success (simulation) | paper (real robot) | execution mm | execution deg | picks corrected | places corrected | teaching wall time |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in sorted(rows, key=lambda r: list(MODELS).index(r["model"])):
        c = r["corrections"]
        lines.append(
            f"| {r['model']} | {100 * r['success_rate']:.0f}% | {PAPER[r['model']]}% | {r['execution_mm']:.2f} | {r['execution_deg']:.2f} | "
            f"{c['pick']['corrected']}/{c['pick']['proposals']} ({c['pick']['mean_mm']:.1f} mm, {c['pick']['mean_deg']:.1f} deg) | "
            f"{c['place']['corrected']}/{c['place']['proposals']} ({c['place']['mean_mm']:.1f} mm, {c['place']['mean_deg']:.1f} deg) | {r['teach_minutes']:.0f} min ({_where(r)}) |"
        )
    return "\n".join(lines)


def _where(row: dict) -> str:
    """How a row's wall time was measured: threads, precision and processor (the rows of older runs
    hold only the threads)."""
    threads = row.get("threads", 2)
    parts = [f"{threads} thread{'s' if threads != 1 else ''}"] + [row[k] for k in ("precision", "machine") if k in row]
    return ", ".join(parts)


def teach_and_evaluate(name: str, args: dict, root: str) -> dict:
    """One model's teaching session (resumed where it stopped) and its evaluation: its row of the table."""
    recipe_name, model_settings = MODELS[name]
    recipe = recipes.get(recipe_name)
    if args["place_anchor"] and name != "baseline":  # the baseline reads the place as Transporter Networks do
        model_settings = {**model_settings, "place_anchor": args["place_anchor"]}
    out = Path(root) / name
    model = recipe.model_config(args["preset"], **model_settings)
    train = recipe.train_config(seed=args["seed"], **{k: args[k] for k in ("batch_size", "lr", "ema") if args[k] is not None})
    # Pinned to the inference Table III ran with: the `p3` recipe's then (iterative 3 x 6 / 3 x 12, s = 4,
    # sub-pixel peaks), before it took the four views, the pick candidates and the 2 x 36 place search.
    base = InferenceConfig.iterative(4, 4) if recipe.name == "p3" else recipe.inference
    inference = dataclasses.replace(base, turned_view=args["turned_view"])
    robot = SimRobot(args["task"], render=args["render"])
    operator = SimulatedOperator(lambda: robot.scene, noise_mm=args["noise_mm"], noise_deg=args["noise_deg"], seed=args["seed"])
    teach(args["task"], robot, operator, out, model, train, TeachConfig(args["demos"], args["steps_per_demo"]), inference)
    teach_s = read_session(out)["wall_s"]  # teaching and training, summed over resumed parts
    precision = json.loads((out / "model" / "config.json").read_text())["precision"]
    result = evaluate_teaching(out, episodes=args["test"], inference=inference)
    s = result["summary"]
    print(f"{name}: {100 * s['success_rate']:.0f}% success ({teach_s / 60:.0f} min of teaching)", flush=True)
    return {
        "model": name, **{k: s[k] for k in ("success_rate", "execution_mm", "execution_deg")}, "corrections": result["corrections"], "teach_minutes": teach_s / 60,
        "threads": torch.get_num_threads(), "noise_mm": args["noise_mm"], "noise_deg": args["noise_deg"], "steps": args["demos"] * args["steps_per_demo"],
        "preset": args["preset"], "lr": train.lr, "ema": train.ema, "seed": args["seed"], "recipe": recipe.name, "precision": precision, "machine": machine(),
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--models", default=",".join(MODELS))
    parser.add_argument("--task", default="block-insertion-cube")
    parser.add_argument("--demos", type=int, default=10)
    parser.add_argument("--steps-per-demo", type=int, default=500)
    parser.add_argument("--test", type=int, default=20)
    parser.add_argument("--noise-mm", type=float, default=0.5, help="the simulated operator's servoing noise per axis")
    parser.add_argument("--noise-deg", type=float, default=0.5)
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--render", default="cameras")
    parser.add_argument("--lr", type=float, default=None, help="for every model (default: each model's recipe's; Table III: 1e-3 for all)")
    parser.add_argument("--batch-size", type=int, default=None, help="for every model (default: each model's recipe's)")
    parser.add_argument(
        "--place-anchor", choices=("crop", "pick"), default=None,
        help="what the transport of every model but the baseline locates (default: the recipe's, crop; 'pick' for runs trained before it existed)",
    )
    parser.add_argument("--ema", type=float, default=None, help="decay of the weights' moving average, for every model (default: each model's recipe's; Table III: 0.999 for all)")
    parser.add_argument("--turned-view", action="store_true", help="propose and test with the turned view too (Table III has none)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=1, help="models taught side by side, the cores split between them")
    parser.add_argument("--out", default="runs/teaching")
    args = parser.parse_args()
    check_models_and_workers(parser, args, MODELS)
    root = Path(args.out)
    root.mkdir(parents=True, exist_ok=True)
    rows_path = root / "rows.json"
    rows: list[dict] = json.loads(rows_path.read_text()) if rows_path.exists() else []
    todo = [name for name in args.models.split(",") if not any(r["model"] == name for r in rows)]

    def record(row: dict) -> None:
        # Merged into what is on disk now, under a lock: another process may teach other models here.
        with open(root / ".rows.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            on_disk = json.loads(rows_path.read_text()) if rows_path.exists() else []
            rows[:] = [r for r in on_disk if r["model"] != row["model"]] + [row]
            atomic_write(rows_path, lambda p: p.write_text(json.dumps(rows, indent=2)))
            atomic_write(root / "table.md", lambda p: p.write_text(table(rows) + "\n"))

    for row in side_by_side(teach_and_evaluate, [(name, vars(args), str(root)) for name in todo], args.workers):
        record(row)  # a model's row lands when it has finished
    print(table(rows))


if __name__ == "__main__":
    main()
