"""The `p3` command. Each subcommand parses its arguments and calls library functions; no logic here."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path

from p3 import recipes
from p3.config import PICK_LABELS, PRESETS, InferenceConfig, ModelConfig


class _HelpFormatter(argparse.HelpFormatter):
    """Shows every option's default: the value, or for the recipe's settings what each recipe sets."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "default" in text or action.default in (None, argparse.SUPPRESS) or isinstance(action, argparse._StoreTrueAction):
            return text
        return f"{text} (default: {action.default})"


# The options that override one of a recipe's settings, each named as the ModelConfig / TrainConfig
# field it sets (--preset is the preset's name).
MODEL_FLAGS = ("attention", "transport", "place_anchor", "backbone")
TRAIN_FLAGS = ("method", "batch_size", "lr", "lr_schedule", "warmup_steps", "place_negatives", "near_negatives", "near_negative_deg", "augment", "turn_objects", "symmetric_labels", "pick_labels", "position_sigma", "ema", "average_check_every", "seed", "steps")


def _recipe_default(field: str) -> str:
    """What each recipe sets `field` to, for --help: one value where they agree."""
    values = {name: r.settings()[field] for name, r in recipes.RECIPES.items()}
    if len(set(map(repr, values.values()))) == 1:
        return f"default: {next(iter(values.values()))}"
    return "default: " + ", ".join(f"{v} ({name})" for name, v in values.items())


def _info(args: argparse.Namespace) -> int:
    import numpy as np

    import p3

    ws = p3.Workspace()
    print(f"p3 {p3.__version__}")
    print(f"workspace: bounds {ws.bounds} m, pixel size {ws.pixel_size * 1000:g} mm, grid {ws.shape} (rows, cols)")
    for name, cam in zip(("front", "left", "right"), p3.cameras.ravens_default()):
        pos = np.round(cam.pose[:3, 3], 3).tolist()
        print(f"camera {name}: {cam.image_size[1]}x{cam.image_size[0]} px at {pos} m")
    return 0


def _shapes(args: argparse.Namespace) -> int:
    from p3.shapes import table_markdown

    print(table_markdown())
    return 0


def _demos(args: argparse.Namespace) -> int:
    from p3.data import generate

    root = generate(args.task, args.n, args.split, args.out, render=args.render, progress=not args.quiet, seed_start=args.seed_start, workers=args.workers, perturb=args.perturb)
    print(f"{args.n} {args.split} demonstrations of {args.task} in {root}" + (f", places knocked off the oracle's with probability {args.perturb:g} and recovered" if args.perturb else ""))
    return 0


def _import(args: argparse.Namespace) -> int:
    from p3.data import Demonstrations
    from p3.recordings import import_recordings

    root = import_recordings(args.recordings, args.out, task=args.task, progress=not args.quiet)
    demos = Demonstrations(root)
    print(f"{len(demos)} recorded episodes ({sum(ep.steps for ep in demos)} steps) of {demos.task} in {root}, on {demos.workspace.shape[0]} x {demos.workspace.shape[1]} pixels")
    return 0


def _show(args: argparse.Namespace) -> int:
    from p3.show import render_episode_png, render_png, save_png

    if (args.task is None) == (args.data is None):
        raise SystemExit("p3 show: error: give --task (a simulated scene) or --data (an episode of a demonstration directory), not both")
    image = render_png(args.task, args.seed, render=args.render) if args.task else render_episode_png(args.data, args.episode, args.step)
    print(save_png(image, args.out))
    return 0


def _snapshots(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated step numbers, got {text!r}") from None


def _train_configs(args: argparse.Namespace, steps: int | None = None, workspace=None):
    """The recipe named by --recipe with the explicitly given options over it: (recipe, model config,
    train config) on `workspace` (the data's or the robot's). `steps` replaces the recipe's length
    (p3 teach trains per demonstration)."""
    recipe = recipes.get(args.recipe)
    model = {field: getattr(args, field) for field in MODEL_FLAGS if getattr(args, field) is not None}
    train = {field: getattr(args, field) for field in TRAIN_FLAGS if getattr(args, field, None) is not None}
    if steps is not None:
        train["steps"] = steps
    if getattr(args, "snapshots", ()):
        train["snapshots"] = args.snapshots
    if train.get("method", recipe.train_config().method) == "discrete":  # every bin is scored: negatives would be ignored
        given = [f"--{name.replace('_', '-')}" for name in ("place_negatives", "near_negatives", "near_negative_deg") if name in train]
        if given:
            command = getattr(args, "command", "train")
            raise SystemExit(f"p3 {command}: error: {', '.join(given)} apply to exact training only, and this run trains discretely (recipe {recipe.name!r}; --method exact uses them)")
    return recipe, recipe.model_config(args.preset, workspace, **model), recipe.train_config(**train)


def _train(args: argparse.Namespace) -> int:
    from p3.data import Demonstrations
    from p3.training import train

    recipe, model, cfg = _train_configs(args, workspace=Demonstrations(args.data).workspace)  # the model's workspace is its data's
    inference = _one_view_for_c4(args, model, _inference(args, recipe.inference))
    path = train(
        args.data, args.out, model, cfg, episodes=args.episodes, device=args.device, precision=args.precision, progress=not args.quiet,
        recipe=recipe.name, inference=inference,
    )
    print(f"checkpoint: {path}")
    return 0


def _inference(args: argparse.Namespace, base: InferenceConfig) -> InferenceConfig:
    """`base` (a recipe's or a checkpoint's inference) with the explicitly given inference options over
    it; --inference switches the method, starting from that method's defaults (18 / 36 bins; 3 x 6 and
    3 x 12 with step scaling 4)."""
    import dataclasses

    method = args.inference or base.pick.method
    if method != base.pick.method or method != base.place.method:
        fresh = InferenceConfig.discrete() if method == "discrete" else InferenceConfig.iterative()
        base = dataclasses.replace(
            fresh, pick=dataclasses.replace(fresh.pick, refine=base.pick.refine), place=dataclasses.replace(fresh.place, refine=base.place.refine),
            subpixel=base.subpixel, turned_view=base.turned_view, quarter_views=base.quarter_views, pick_candidates=base.pick_candidates,
            repeat_radius_mm=base.repeat_radius_mm,
        )
    if method == "discrete":
        given = [f"--{name.replace('_', '-')}" for name in ("iterations", "pick_scale", "place_scale") if getattr(args, name) is not None]
        if given:
            raise SystemExit(f"p3 {args.command}: error: {', '.join(given)} apply to iterative inference only")
    pick, place = base.pick, base.place
    if args.pick_n is not None:
        pick = dataclasses.replace(pick, n=args.pick_n)
    if args.place_n is not None:
        place = dataclasses.replace(place, n=args.place_n)
    if args.iterations is not None:
        pick, place = dataclasses.replace(pick, iterations=args.iterations), dataclasses.replace(place, iterations=args.iterations)
    if args.pick_scale is not None:
        pick = dataclasses.replace(pick, scale=args.pick_scale)
    if args.place_scale is not None:
        place = dataclasses.replace(place, scale=args.place_scale)
    if args.subangle is not None:
        pick, place = dataclasses.replace(pick, refine=args.subangle), dataclasses.replace(place, refine=args.subangle)
    subpixel = base.subpixel if args.subpixel is None else args.subpixel
    quarter_views = base.quarter_views if args.quarter_views is None else args.quarter_views
    if args.turned_view is None:  # the quarter views come with the turned view unless it is refused
        turned_view = base.turned_view or bool(args.quarter_views)
    elif args.quarter_views and not args.turned_view:
        raise SystemExit(f"p3 {args.command}: error: --quarter-views needs the turned view (together the four turns of the scene): drop --no-turned-view")
    else:
        turned_view = args.turned_view
    if not turned_view and quarter_views:  # --no-turned-view over a checkpoint's quarter views
        quarter_views = False
    pick_candidates = base.pick_candidates if args.pick_candidates is None else args.pick_candidates
    if pick_candidates < 1:
        raise SystemExit(f"p3 {args.command}: error: --pick-candidates must be at least 1 (1: the position logits' argmax), got {pick_candidates}")
    repeat_radius = base.repeat_radius_mm if args.repeat_radius is None else args.repeat_radius
    if not (repeat_radius >= 0 and math.isfinite(repeat_radius)):
        raise SystemExit(f"p3 {args.command}: error: --repeat-radius must be a distance >= 0 in mm (0: off), got {repeat_radius}")
    return InferenceConfig(pick, place, subpixel, turned_view, quarter_views, pick_candidates, repeat_radius)


def _one_view_for_c4(args: argparse.Namespace, model: ModelConfig, inference: InferenceConfig) -> InferenceConfig:
    """A C4 model's turned views repeat its own view (to float rounding; RESULTS.md, "The C4 backbone,
    exact"), so unless the views were asked for, it is meant to be used from one view: a quarter of the
    inference of the recipe's four turns of the scene."""
    from .recipes import one_view_for_c4

    if args.turned_view is not None or args.quarter_views is not None:
        return inference
    one_view = one_view_for_c4(inference, model)
    if one_view != inference:
        print(f"p3 {args.command}: the C4 model is meant to be used from one view (its turned views repeat it); --turned-view keeps them", file=sys.stderr)
    return one_view


def _describe(inference: InferenceConfig) -> str:
    def search(r) -> str:
        return f"{r.n} bins" if r.method == "discrete" else f"{r.iterations} x {r.n}, s={r.scale:g}"

    extras = [
        name for name, on in (("sub-pixel", inference.subpixel), ("sub-angle", inference.pick.refine or inference.place.refine), ("turned view", inference.turned_view), ("quarter views", inference.quarter_views)) if on
    ] + ([f"pick among {inference.pick_candidates} candidates"] if inference.pick_candidates > 1 else []) + (
        [f"no repeated pick within {inference.repeat_radius_mm:g} mm"] if inference.repeat_radius_mm else []
    )
    return f"{inference.pick.method}: pick {search(inference.pick)}, place {search(inference.place)}" + "".join(f", {e}" for e in extras)


def _eval(args: argparse.Namespace) -> int:
    from p3.data import Demonstrations
    from p3.evaluation import evaluate, evaluate_recordings, format_table, write_results
    from p3.model import load_checkpoint, training_device

    model, ckpt = load_checkpoint(args.model, device=str(training_device(args.device)), averaged=args.weights == "averaged")
    # The inference the model was trained for (its recipe's, as `p3 train` recorded it), then the options.
    # --recipe R starts from R's inference as it is today instead (a checkpoint keeps the one of its
    # training, and recipes change: the benchmark tests its units with their recipe's current one).
    stored = ckpt.get("inference")
    trained_recipe = ckpt.get("recipe")
    if args.recipe is not None:
        base = recipes.get(args.recipe).inference
    elif stored:
        base = InferenceConfig.from_dict(stored)
        now = recipes.RECIPES.get(trained_recipe)
        if now is not None and now.inference.to_dict() != base.to_dict() and not args.quiet:
            print(
                f"note: {args.model} records the inference it was trained with ({_describe(base)});"
                f" recipe {trained_recipe}'s is now {_describe(now.inference)}: add --recipe {trained_recipe} to use it",
                file=sys.stderr,
            )
    else:  # written before recipes existed
        base = recipes.get(trained_recipe or recipes.DEFAULT).inference
    inference = _inference(args, base)
    if not args.quiet:
        print(f"inference: {_describe(inference)}", file=sys.stderr)
    demos = Demonstrations(args.data)
    if demos.simulated:
        resume = _in_progress(args.out)  # kept until OUT is written: a stop in between loses no episode
        result = evaluate(model, demos, inference, episodes=args.episodes, progress=not args.quiet, resume_file=resume, keep_resume_file=True)
    else:  # recordings: each module against the recorded poses; nothing can be executed
        print(f"{args.data}: recordings the simulator cannot replay; attention and transport errors against the recorded poses", file=sys.stderr)
        result = evaluate_recordings(model, demos, inference, episodes=args.episodes)
    result["weights"] = args.weights if "attention_ema" in ckpt else "last"  # a model without an average has only its last iterate
    result["model"] = {"path": str(args.model), "step": ckpt.get("step"), "recipe": ckpt.get("recipe")}
    print(format_table({f"{result['task']}: {args.model}": result}))
    if args.out:
        for path in write_results(result, args.out):
            print(f"wrote {path}")
        _in_progress(args.out).unlink(missing_ok=True)
    return 0


def _in_progress(out: str | None) -> Path | None:
    """Where `p3 eval --out OUT` keeps its finished episodes while it runs (OUT.in-progress.jsonl), so
    that a stopped evaluation goes on from them; none without --out."""
    if out is None:
        return None
    base = Path(out)
    if base.suffix in (".json", ".csv"):
        base = base.with_suffix("")
    base.parent.mkdir(parents=True, exist_ok=True)
    return base.with_name(base.name + ".in-progress.jsonl")


def _teach(args: argparse.Namespace) -> int:
    from p3._core import InvalidParameterError
    from p3.sim import task_names
    from p3.teach import SimRobot, SimulatedOperator, TeachConfig, evaluate_teaching, format_corrections, session_inference, teach, training_status

    if args.test is None:  # the end-of-session test runs in the simulator, which knows no other robot's task
        args.test = 0 if args.robot else 20
    if args.test and args.robot and args.task not in task_names():
        raise InvalidParameterError(f"--test runs set-ups of the simulator's task, and {args.task!r} is none of them; with --robot use --test 0 (the default)")
    if not args.evaluate:
        if args.robot:
            from p3.plugins import make
            from p3.teach import Robot

            robot = make(args.robot, "--robot", *args.robot_arg)
            if not isinstance(robot, Robot):
                missing = [m for m in vars(Robot) if not m.startswith("_") and not hasattr(robot, m)]  # the protocol's members
                raise InvalidParameterError(f"--robot {args.robot!r}: not a p3.teach.Robot, it lacks {', '.join(missing)} (README: A robot adapter)")
        else:
            robot = SimRobot(args.task, render=args.render)
        recipe, model, cfg = _train_configs(args, args.demos * args.steps_per_demo, robot.workspace)
        inference = _one_view_for_c4(args, model, _inference(args, recipe.inference))
        if args.operator == "browser":
            from p3.teach.web import BrowserOperator

            operator = BrowserOperator(robot.workspace, host=args.host, port=args.port, status=lambda: training_status(args.out))
            print(f"p3 teach: open {operator.url} in a browser to correct the proposals", flush=True)
        elif args.operator == "oracle":
            if not isinstance(robot, SimRobot):
                raise InvalidParameterError("--operator oracle corrects from the simulator's scene; with --robot use --operator browser or your own (--operator FILE.py:NAME)")
            operator = SimulatedOperator(
                lambda: robot.scene, args.tolerance_mm, args.tolerance_deg, args.noise_mm, args.noise_deg, seed=args.seed or 0
            )
        else:
            from p3.plugins import make

            operator = make(args.operator, "--operator", robot)
        config = TeachConfig(demos=args.demos, steps_per_demo=args.steps_per_demo, wait=not args.no_wait)
        try:
            last = teach(
                args.task, robot, operator, args.out, model, cfg, config, inference, device=args.device, precision=args.precision, progress=not args.quiet,
                recipe=recipe.name,
            )
        finally:
            if args.operator == "browser":
                operator.close()
        print(f"checkpoint: {last}")
    if args.test:
        # The session's own inference, with what was given explicitly over it.
        inference = _inference(args, session_inference(args.out))
        result = evaluate_teaching(args.out, episodes=args.test, inference=inference, progress=not args.quiet)
        s = result["summary"]
        print(format_corrections(result["corrections"]))
        print(
            f"test: {100 * s['success_rate']:.0f}% success over {args.test} set-ups (execution {s['execution_mm']:.2f} mm / {s['execution_deg']:.2f} deg); "
            f"{args.out}/eval.json"
        )
    return 0


def _quickstart(args: argparse.Namespace) -> int:
    from p3.quickstart import run

    run(out=args.out, demos=args.demos, steps=args.steps, baseline_steps=args.baseline_steps, preset=args.preset, test=args.test, side_by_side=args.side_by_side)
    return 0


def _sweep(args: argparse.Namespace) -> int:
    from p3.sweep import COMBINED_INFERENCE, SPLITS, estimate, load_grid, run_sweep

    grid = load_grid(args.grid)
    units = grid.units()
    if args.dry_run:
        rows = sum(len(COMBINED_INFERENCE) if u.module == "combined" else len(grid.inference[u.module]) for u in units) * len(grid.snapshots) * len(SPLITS)
        print(f"{len(units)} units ({len(grid.snapshots)} snapshots each, {rows} result rows over the validation and test episodes):")
        total = 0.0
        steps = max(grid.snapshots)
        for unit, seconds in estimate(grid):
            total += seconds
            print(f"  {unit.key}: about {seconds:.0f} s of training ({seconds / steps:.3f} s per step)")
        print(f"training compute on this machine: about {total / 3600:.2f} CPU-process hours (evaluation not included)")
        return 0
    if args.out is None:
        raise SystemExit("p3 sweep: error: --out is required unless --dry-run")
    path = run_sweep(grid, args.out, workers=args.workers, threads=args.threads, ray_address=args.ray or None, use_ray=args.ray is not None, progress=not args.quiet)
    print(f"results: {path} (pandas: p3.sweep.read_results({str(path)!r}))")
    return 0


def _benchmark(args: argparse.Namespace) -> int:
    from p3.benchmark import episodes_csv, load_benchmark, plot_success, read_stores, run_benchmark, table_compact, table_latex, table_markdown
    from p3.files import atomic_write

    grid = load_benchmark(args.grid)
    if not args.table_only:
        run_benchmark(grid, args.out, workers=args.workers, threads=args.threads, use_ray=args.ray is not None, ray_address=args.ray or None, progress=not args.quiet, rerun_changed=args.rerun_changed)
    rows = read_stores([args.out, *args.also])
    if not rows:
        print(f"{args.out}: no unit is done yet; nothing to tabulate or plot")
        return 0
    table = table_markdown(rows)
    print(table, end="")
    for path, make in ((args.markdown, lambda: table), (args.compact, lambda: table_compact(rows)), (args.latex, lambda: table_latex(rows)), (args.episodes, lambda: episodes_csv(rows))):
        if path:
            text = make()
            atomic_write(Path(path), lambda p, text=text: p.write_text(text))
            print(f"wrote {path}")
    if args.plot:
        print(f"wrote {plot_success(rows, args.plot)}")
    return 0


def _analyze(args: argparse.Namespace) -> int:
    from p3.analysis import analyze, load_table, plot, write_json

    frame = load_table(args.results)
    features = [f.strip() for f in args.features.split(",") if f.strip()] if args.features else None
    result = analyze(frame, args.metric, features=features, seed=args.seed)
    if args.json:
        print(f"wrote {write_json(result, args.json)}")
    if args.plots:
        for path in plot(frame, result, args.plots):
            print(f"wrote {path}")
    return 0


def _tables(args: argparse.Namespace) -> int:
    from p3.analysis import load_table
    from p3.tables import table_one, table_two, to_latex, to_markdown, two_to_latex, two_to_markdown, write

    frame = load_table(args.results)
    markdown, latex = "", ""
    if frame["module"].isin(("attention", "transport")).any():
        one = table_one(frame)
        markdown, latex = "Table I\n\n" + to_markdown(one), to_latex(one)
    if (frame["module"] == "combined").any():
        two = table_two(frame)
        markdown += ("\n" if markdown else "") + "Table II\n\n" + two_to_markdown(two)
        latex += "\n" + two_to_latex(two)
    print(markdown, end="")
    if args.markdown:
        print(f"wrote {write(markdown, args.markdown)}")
    if args.latex:
        print(f"wrote {write(latex, args.latex)}")
    return 0


def _add_model_options(p: argparse.ArgumentParser, steps: bool = True) -> None:
    """--recipe and the options that override single settings of it (every default is the recipe's)."""
    names = ", ".join(recipes.RECIPES)
    p.add_argument(
        "--recipe", choices=tuple(recipes.RECIPES), default=recipes.DEFAULT,
        help=f"named set of every setting below ({names}; README: Recipes): "
        + "; ".join(f"{r.name}: {r.summary}" for r in recipes.RECIPES.values()),
    )
    d = _recipe_default
    p.add_argument("--preset", choices=tuple(PRESETS), default=None, help=f"resolution and width (README: Presets; {d('preset')})")
    p.add_argument("--attention", choices=("ic", "fc"), default=None, help=f"input crop or feature crop ({d('attention')})")
    p.add_argument("--transport", choices=("cr", "qr"), default=None, help=f"crop rotated or query rotated ({d('transport')})")
    p.add_argument(
        "--place-anchor", choices=("crop", "pick"), default=None,
        help="what the transport locates: where the query crop's centre goes, the gripper following from the pick's offset (crop; exact for "
        f"picks between pixel centres), or the gripper's place directly (pick; Transporter Networks) ({d('place_anchor')})",
    )
    p.add_argument(
        "--backbone", choices=("resnet43", "c4"), default=None,
        help=f"the networks: Transporter Networks' ResNet43-8s, or the same of C4 group convolutions, equivariant to quarter turns ({d('backbone')})",
    )
    p.add_argument("--method", choices=("discrete", "exact"), default=None, help=f"training method ({d('method')})")
    if steps:
        p.add_argument("--steps", type=int, default=None, help=f"training steps ({d('steps')})")
    p.add_argument("--batch-size", type=int, default=None, help=f"samples per step ({d('batch_size')})")
    p.add_argument("--lr", type=float, default=None, help=f"Adam's learning rate ({d('lr')})")
    p.add_argument(
        "--lr-schedule", choices=("constant", "cosine"), default=None,
        help=f"the learning rate over the run: constant, or half a cosine down to 0 at the last step ({d('lr_schedule')})",
    )
    p.add_argument("--warmup-steps", type=int, default=None, metavar="N", help=f"rise linearly to --lr over the first N steps ({d('warmup_steps')})")
    p.add_argument(
        "--place-negatives", type=int, default=None, metavar="N",
        help=f"exact training: random rotations the transport's label is scored against per sample ({d('place_negatives')})",
    )
    p.add_argument(
        "--near-negatives", type=int, default=None, metavar="N",
        help=f"exact training: N of the pick's and the place's negatives drawn 1 to --near-negative-deg degrees from the label, to tell small turns apart ({d('near_negatives')})",
    )
    p.add_argument(
        "--near-negative-deg", type=float, default=None, metavar="DEG",
        help=f"exact training: how far from the label the near negatives go, in degrees ({d('near_negative_deg')})",
    )
    p.add_argument("--augment", action=argparse.BooleanOptionalAction, default=None, help=f"SE(2) data augmentation ({d('augment')})")
    p.add_argument(
        "--turn-objects", action=argparse.BooleanOptionalAction, default=None,
        help=f"also turn the picked object in place by random angles: new object-to-slot arrangements (on validation episodes more strict successes on the L and the T, fewer on the double L; RESULTS.md) ({d('turn_objects')})",
    )
    p.add_argument(
        "--symmetric-labels", action=argparse.BooleanOptionalAction, default=None,
        help=f"places equivalent under the object's symmetry are correct, not negatives ({d('symmetric_labels')})",
    )
    p.add_argument(
        "--pick-labels", choices=PICK_LABELS, default=None,
        help=f"the pick's position label: the demonstrated pick, or every valid grasp centre of the picked object (simulator data) ({d('pick_labels')})",
    )
    p.add_argument(
        "--position-sigma", type=float, default=None,
        help=f"soft position labels of this many pixels, for positions between pixel centres (0: one-hot, as in the paper; {d('position_sigma')})",
    )
    p.add_argument("--ema", type=float, default=None, help=f"decay of a moving average of the weights, which the trained model uses (0: none; {d('ema')})")
    p.add_argument(
        "--average-check-every", type=int, default=None, metavar="N",
        help="with --ema: every N steps, restart a module's average where it does much worse than the last iterate on the training "
        f"demonstrations (0: never; {d('average_check_every')})",
    )
    p.add_argument("--seed", type=int, default=None, help=f"training seed ({d('seed')})")
    p.add_argument("--device", default=None, help="cpu or cuda (default: cuda when present)")
    p.add_argument("--precision", choices=("auto", "fp32", "bf16"), default="auto", help="bf16 autocast where supported natively (auto), or force one")


def _add_inference_options(p: argparse.ArgumentParser, default: str) -> None:
    """Options over a base inference: `default` says which (the recipe's or the checkpoint's)."""
    p.add_argument("--inference", choices=("discrete", "iterative"), default=None, help=f"rotation search (default: {default})")
    p.add_argument("--iterations", type=int, default=None, help="iterative: rounds per search, picking and placing alike (default: the checkpoint's, its recipe's; the paper's 3; p3 and p3-fast place in 2)")
    p.add_argument("--pick-n", type=int, default=None, help="rotations per round for picking (default: 18 discrete, 6 iterative)")
    p.add_argument("--place-n", type=int, default=None, help="rotations per round for placing (default: the checkpoint's, its recipe's; 36 discrete, 12 iterative as in the paper; p3 and p3-fast 36 iterative)")
    p.add_argument("--pick-scale", type=float, default=None, help="iterative: step scaling of picking (default: 4)")
    p.add_argument("--place-scale", type=float, default=None, help="iterative: step scaling of placing (default: the checkpoint's, its recipe's; the paper's 4; p3 and p3-fast 6)")
    p.add_argument(
        "--subpixel", action=argparse.BooleanOptionalAction, default=None,
        help=f"refine positions between pixel centres; --no-subpixel: the paper's plain argmax (default: {default})",
    )
    p.add_argument(
        "--subangle", action=argparse.BooleanOptionalAction, default=None,
        help=f"refine the best rotation between the last round's candidates (a parabola; not in the paper) (default: {default})",
    )
    p.add_argument(
        "--turned-view", action=argparse.BooleanOptionalAction, default=None,
        help=f"add the logits of the scene turned by 180 degrees (twice the cost; not in the paper) (default: {default})",
    )
    p.add_argument(
        "--quarter-views", action=argparse.BooleanOptionalAction, default=None,
        help=f"add the logits of the scene turned by +-90 degrees (two more looks, with the turned view the four turns of the scene; not in the paper) (default: {default})",
    )
    p.add_argument(
        "--pick-candidates", type=int, default=None, metavar="K",
        help=f"choose the pick among the K highest pixels of the position logits by position and rotation scores together; 1: the argmax (not in the paper) (default: {default})",
    )
    p.add_argument(
        "--repeat-radius", type=float, default=None, metavar="MM",
        help=f"on an observation identical to the last one picked on (the attempt moved nothing), pick at least MM from the picks made on it; 0: off, the attempt is repeated (not in the paper) (default: {default})",
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="p3",
        description="Precise planar pick-and-place with Transporter Networks.",
        formatter_class=_HelpFormatter,
        allow_abbrev=False,
    )
    parser.add_argument("--version", action="store_true", help="print the version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    _add_parser = sub.add_parser
    # Every default in --help; whole flags only (`--snapshot` is not taken for `--snapshots`).
    sub.add_parser = lambda *a, **k: _add_parser(*a, formatter_class=_HelpFormatter, allow_abbrev=False, **k)
    info = sub.add_parser("info", help="show the version, the default workspace and cameras")
    info.set_defaults(func=_info)
    shapes = sub.add_parser("shapes", help="print the object library as a markdown table (sizes in mm)")
    shapes.set_defaults(func=_shapes)

    sweep = sub.add_parser("sweep", help="run a grid of module trainings and evaluations (resumable)")
    sweep.add_argument("grid", help="grid file (TOML; see examples/grids/)")
    sweep.add_argument("--out", help="sweep directory: demonstrations, units, results.sqlite (required unless --dry-run)")
    sweep.add_argument("--workers", type=int, default=None, help="local worker processes (default: one per core)")
    sweep.add_argument("--threads", type=int, default=None, help="torch threads per local worker (default: the cores split between the workers; 1 leaves a core to a second run beside this one)")
    sweep.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS", help="run the units as Ray tasks (on the cluster at ADDRESS, else a local Ray; default: the local pool)")
    sweep.add_argument("--dry-run", action="store_true", help="print the units and an estimate of their compute")
    sweep.add_argument("--quiet", action="store_true", help="no progress line")
    sweep.set_defaults(func=_sweep)

    bm = sub.add_parser("benchmark", help="the benchmark table: tasks x demonstrations x recipes x seeds, trained and tested (resumable)")
    bm.add_argument("grid", help="benchmark grid (TOML; see examples/benchmarks/)")
    bm.add_argument("--out", required=True, help="benchmark directory: demonstrations, units, benchmark.sqlite")
    bm.add_argument("--workers", type=int, default=None, help="local worker processes (default: one per core)")
    bm.add_argument("--threads", type=int, default=None, help="torch threads per local worker (default: the cores split between the workers; 1 leaves a core to a second run beside this one)")
    bm.add_argument("--ray", nargs="?", const="", default=None, metavar="ADDRESS", help="run the units as Ray tasks (on the cluster at ADDRESS, else a local Ray; default: the local pool)")
    bm.add_argument("--table-only", action="store_true", help="run nothing: the table of the units done so far")
    bm.add_argument("--rerun-changed", action="store_true", help="train again the done units whose recipe has changed since, or evaluate them again from their kept snapshot where only its inference changed (default: refuse, naming them)")
    bm.add_argument("--also", action="append", default=[], metavar="DIR", help="tabulate and plot the units of this benchmark directory too (another grid's, on the same test episodes); repeatable")
    bm.add_argument("--markdown", help="also write the table to this file (default: print only)")
    bm.add_argument("--latex", help="also write the table as LaTeX (booktabs) to this file (default: none)")
    bm.add_argument("--compact", help="also write the table at a glance to this Markdown file: a row a task, each recipe's 1 / 10 / 100 demonstrations in one cell (default: none)")
    bm.add_argument("--plot", help="also plot success against demonstrations per task to this PNG (default: none)")
    bm.add_argument("--episodes", help="also write every test episode (unit, seed, both tests) to this CSV (default: none)")
    bm.add_argument("--quiet", action="store_true", help="no progress bar")
    bm.set_defaults(func=_benchmark)

    an = sub.add_parser("analyze", help="random-forest importance of the hyperparameters and the paper's selection")
    an.add_argument("results", help="sweep directory, its results.sqlite, or a CSV with the same columns")
    an.add_argument("--metric", required=True, help="attention_mm, attention_deg, attention_hit_rate, transport_mm, transport_deg, transport_hit_rate")
    an.add_argument("--features", help="comma-separated hyperparameters (default: task, demos, seed, variant, method, steps, inference)")
    an.add_argument("--json", help="write the importances and the selection to this JSON file (default: print only)")
    an.add_argument("--plots", help="directory for importance and error-against-steps PNGs (default: none)")
    an.add_argument("--seed", type=int, default=0, help="random seed of the forest and the permutations")
    an.set_defaults(func=_analyze)

    tb = sub.add_parser("tables", help="the paper's Tables I and II from a sweep (Markdown and LaTeX)")
    tb.add_argument("results", help="sweep directory, its results.sqlite, or a CSV with the same columns")
    tb.add_argument("--markdown", help="write the table as Markdown to this file (default: print only)")
    tb.add_argument("--latex", help="write the table as LaTeX (booktabs) to this file (default: none)")
    tb.set_defaults(func=_tables)

    demos = sub.add_parser("demos", help="write oracle demonstrations of a task to a directory")
    demos.add_argument("--task", required=True, help="task name, e.g. block-insertion-cube")
    demos.add_argument("--n", type=int, required=True, help="number of episodes")
    demos.add_argument("--split", choices=("train", "test"), default="train", help="train: even seeds, test: odd seeds")
    demos.add_argument("--out", required=True, help="output directory (resumes if it holds some episodes)")
    demos.add_argument("--render", choices=("cameras", "ortho"), default="cameras", help="observation rendering")
    demos.add_argument("--seed-start", type=int, default=0, help="first seed (the split's parity is kept: train even, test odd)")
    demos.add_argument("--workers", type=int, default=None, help="processes recording episodes in parallel (default: one per core)")
    demos.add_argument(
        "--perturb", type=float, default=0.0, metavar="P",
        help="with probability P a place is knocked 3-10 mm and 5-20 degrees off the oracle's, executed but not recorded, and the oracle"
        " recovers from where the object landed: demonstrations of recoveries, which the oracle alone never shows (not in the paper; 0: off)",
    )
    demos.add_argument("--quiet", action="store_true", help="no progress bar")
    demos.set_defaults(func=_demos)

    imp = sub.add_parser("import", help="RGB-D recordings of a robot (README: Your own recordings) to a demonstration directory")
    imp.add_argument("recordings", help="recordings directory: cameras.json and episode_NNN/ folders")
    imp.add_argument("--out", required=True, help="demonstration directory to write (resumes if it holds some episodes)")
    imp.add_argument("--task", default="recorded", help="the task's name in the metadata (recordings are never played in the simulator, whatever the name)")
    imp.add_argument("--quiet", action="store_true", help="no progress bar")
    imp.set_defaults(func=_import)

    show = sub.add_parser("show", help="draw a task's observation with grasp segments, a pick and the targets, or a recorded step with its pick and place")
    show.add_argument("--task", default=None, help="a simulator task: draw its scene of --seed (default: none; or --data)")
    show.add_argument("--seed", type=int, default=0, help="with --task: the scene's seed")
    show.add_argument("--data", default=None, help="a demonstration directory (p3 demos, p3 import, p3 teach's samples): draw one of its steps (default: none)")
    show.add_argument("--episode", type=int, default=0, help="with --data: the episode's position in the directory")
    show.add_argument("--step", type=int, default=0, help="with --data: the step within the episode")
    show.add_argument("--out", required=True, help="PNG file to write")
    show.add_argument("--render", choices=("cameras", "ortho"), default="cameras")
    show.set_defaults(func=_show)

    tr = sub.add_parser("train", help="train the attention and transport modules on demonstrations")
    tr.add_argument("--data", required=True, help="demonstration directory (p3 demos)")
    tr.add_argument("--out", required=True, help="checkpoint directory (resumes from its newest checkpoint)")
    _add_model_options(tr)
    _add_inference_options(tr, "the recipe's; recorded in the checkpoint as what `p3 eval` uses")
    tr.add_argument("--snapshots", type=_snapshots, default=(), help="steps to keep checkpoints at besides the last, e.g. 1000,3000")
    tr.add_argument("--episodes", type=int, default=None, help="use only the first N demonstrations (default: all)")
    _add_threads(tr)
    tr.add_argument("--quiet", action="store_true")
    tr.set_defaults(func=_train)

    ev = sub.add_parser("eval", help="evaluate a checkpoint on test demonstrations in the simulator")
    ev.add_argument("--model", required=True, help="checkpoint file (p3 train)")
    ev.add_argument("--data", required=True, help="test demonstration directory (its seeds and task)")
    _add_inference_options(ev, "what the checkpoint was trained for, its recipe's")
    ev.add_argument(
        "--recipe", choices=tuple(recipes.RECIPES), default=None,
        help="start from this recipe's inference as it is today, not the one recorded in the checkpoint at its training"
        f" (default: the recorded one; for a checkpoint that records none, its recipe's, else {recipes.DEFAULT}'s)",
    )
    ev.add_argument("--episodes", type=int, default=None, help="evaluate only the first N test episodes (default: all)")
    ev.add_argument(
        "--weights", choices=("averaged", "last"), default="averaged",
        help="a model trained with --ema: its averaged weights, or the last iterate (RESULTS.md: the average can break)",
    )
    ev.add_argument(
        "--out", default=None,
        help="write OUT.json and OUT.csv (default: print the table only); stopped, the same command goes on from the finished episodes (OUT.in-progress.jsonl)",
    )
    ev.add_argument("--device", default=None, help="cpu or cuda (default: cuda when present)")
    _add_threads(ev)
    ev.add_argument("--quiet", action="store_true")
    ev.set_defaults(func=_eval)

    te = sub.add_parser("teach", help="interactive teaching: the model proposes, an operator corrects, the model retrains")
    te.add_argument("--task", required=True, help="task name, e.g. block-insertion-cube")
    te.add_argument("--out", required=True, help="teaching directory (resumes a stopped session)")
    te.add_argument(
        "--operator", default="oracle", metavar="{oracle,browser,FILE.py:NAME}",
        help="the simulator's operator, a person in a browser, or NAME(robot) from a file or module (MODULE:NAME)",
    )
    te.add_argument(
        "--robot", default=None, metavar="FILE.py:NAME",
        help="your robot adapter (README: A robot adapter): NAME(*ROBOT_ARGS) from a file or module (MODULE:NAME) gives the p3.teach.Robot (default: the simulator's)",
    )
    te.add_argument("--robot-arg", action="append", default=[], metavar="ROBOT_ARG", help="an argument of --robot's NAME (repeat for several)")
    te.add_argument("--demos", type=int, default=10, help="set-ups to teach")
    te.add_argument("--steps-per-demo", type=int, default=500, help="training steps after each demonstration")
    te.add_argument("--no-wait", action="store_true", help="propose at once from the newest weights instead of waiting for the training of earlier samples")
    te.add_argument("--render", choices=("cameras", "ortho"), default="cameras", help="observation rendering of the simulator")
    te.add_argument("--tolerance-mm", type=float, default=1.0, help="simulated operator: accept proposals this close to a valid pose")
    te.add_argument("--tolerance-deg", type=float, default=1.0)
    te.add_argument("--noise-mm", type=float, default=0.0, help="simulated operator: Gaussian servoing noise per axis")
    te.add_argument("--noise-deg", type=float, default=0.0)
    te.add_argument("--host", default="127.0.0.1", help="browser operator: address to serve the page on (beyond loopback every request needs the token in the printed URL)")
    te.add_argument("--port", type=int, default=8765, help="browser operator: port (0: any free one)")
    te.add_argument("--test", type=int, default=None, help="test set-ups to evaluate on at the end in the simulator (0: none; default 20, 0 with --robot)")
    te.add_argument("--evaluate", action="store_true", help="only evaluate the session's newest model")
    _add_model_options(te, steps=False)
    _add_inference_options(te, "the recipe's; with --evaluate, the session's")
    te.add_argument("--quiet", action="store_true")
    te.set_defaults(func=_teach)

    qs = sub.add_parser("quickstart", help="demos, training of the baseline and the paper's method, evaluation, comparison")
    qs.add_argument("--out", default="p3-quickstart")
    qs.add_argument("--demos", type=int, default=10)
    qs.add_argument("--steps", type=int, default=None, help="training steps of the p3-fast recipe (default: its 1000)")
    qs.add_argument("--baseline-steps", type=int, default=300, help="training steps of the baseline")
    qs.add_argument("--test", type=int, default=20, help="test episodes")
    qs.add_argument("--preset", choices=tuple(PRESETS), default="cpu", help="resolution and width of both models")
    qs.add_argument(
        "--side-by-side", action=argparse.BooleanOptionalAction, default=None,
        help="train the baseline in a worker process on one thread beside the p3-fast recipe (default: with two or more threads)",
    )
    qs.set_defaults(func=_quickstart)
    return parser


def _add_threads(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--threads", type=int, default=None,
        help="torch threads on the CPU (default: torch's, one per physical core, or OMP_NUM_THREADS; 1 leaves the other cores to a run beside this one)",
    )


def _use_threads(args: argparse.Namespace) -> None:
    """Applies --threads before any torch work; a count below one is refused, not clamped."""
    threads = getattr(args, "threads", None)
    if threads is None or args.command not in ("train", "eval"):  # sweep and benchmark pass theirs to their workers
        return
    from p3._validate import int_at_least

    int_at_least(threads, "--threads", 1)
    import torch

    torch.set_num_threads(threads)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.version:
        import p3

        print(p3.__version__)
        return 0
    if args.command is None:
        parser.print_help()
        return 0
    from p3 import P3Error

    try:
        _use_threads(args)
        return int(args.func(args))
    except P3Error as e:
        # Bad input gets one clear line, not a traceback.
        print(f"p3 {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\np3 {args.command}: interrupted (demos, train, sweep, benchmark, teach and eval --out resume where they stopped when run again)", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
