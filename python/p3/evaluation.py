"""Evaluation of a trained model on test episodes, closed loop in the simulator: at each step the
attention error of the predicted pick, the transport error of the place predicted from the oracle's
(true) pick, and the execution error after simulating the predicted pick and place; or one module
alone along the demonstrations' own trajectories (`evaluate_module`, what sweeps record). The closed
loop runs any `Policy` (`evaluate_policy`); `evaluate` runs a model's (`ModelPolicy`)."""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path
from typing import Protocol

import numpy as np
import torch

from . import metrics, se2
from ._core import SE2, Observation, Oracle, P3Error, Scene, Workspace
from .config import InferenceConfig
from .data import Demonstrations
from .files import atomic_write
from .progress import bar
from .inference import RepeatedPicks, infer_pick, infer_place
from .model import Transporter, prepare_observations
from .sim import make_env

__all__ = ["ModelPolicy", "Policy", "evaluate", "evaluate_module", "evaluate_policy", "evaluate_recorded", "evaluate_recordings", "format_table", "summarize", "summary_of", "write_results"]


class Policy(Protocol):
    """What the closed loop asks at each step: a pick for the observation, and the place for a given
    pick (the loop asks for the place of its own pick and of the oracle's true one). Both in the world
    frame. The scene is the simulator's state, for policies that read it (an oracle); a learned policy
    sees the observation only."""

    def pick(self, obs: Observation, scene: Scene) -> SE2: ...

    def place(self, obs: Observation, scene: Scene, pick: SE2) -> SE2: ...

    def check_workspace(self, workspace: Workspace, what: str) -> None:
        """Raises where observations on `workspace` (from `what`) do not fit the policy."""


class ModelPolicy:
    """A trained model's policy: `infer_pick` and `infer_place` under an inference setting, on the
    model's device. The observation is prepared once per step, not once per question."""

    def __init__(self, model: Transporter, inference: InferenceConfig) -> None:
        self.model, self.inference = model.eval(), inference
        self.device = next(model.attention.parameters()).device
        self._obs: Observation | None = None
        self._x = None
        self._repeats = RepeatedPicks()

    def _prepared(self, obs: Observation):
        if obs is not self._obs:
            self._obs, self._x = obs, prepare_observations(obs.height, obs.color, self.model.cfg.downsample).to(self.device)
        return self._x

    def check_workspace(self, workspace: Workspace, what: str) -> None:
        self.model.cfg.check_workspace(workspace, what)

    def pick(self, obs: Observation, scene: Scene) -> SE2:
        inf = self.inference
        if not inf.repeat_radius_mm:
            return infer_pick(self.model, self._prepared(obs), inf)[0]
        pick = infer_pick(self.model, self._prepared(obs), inf, avoid=self._repeats.before(obs.height, obs.color))[0]
        self._repeats.picked(pick)
        return pick

    def place(self, obs: Observation, scene: Scene, pick: SE2) -> SE2:
        inf = self.inference
        return infer_place(self.model, self._prepared(obs), pick, inf)[0]


def evaluate(
    model: Transporter, data: str | os.PathLike | Demonstrations, inference: InferenceConfig, episodes: int | None = None, progress: bool = True,
    resume_file: str | os.PathLike | None = None, transport_errors: bool = True, keep_resume_file: bool = False,
) -> dict:
    """Per-step errors, per-episode outcomes and their summary over the seeds of a test directory:
    errors are means over the steps (every attempt), the success rate is over the episodes.
    Translations in mm, rotations in degrees.

    `transport_errors` False leaves out the transport's error from the oracle's pick (NaN in the
    rows): one place inference a step fewer, the same outcomes. `resume_file`: where finished episodes
    are kept while the evaluation runs, so that a stopped one goes on from them (`evaluate_policy`);
    keyed by the model's weights, settings and inference (and the task, the data's rendering and p3's
    version), so that another model's partial evaluation is not reused. `keep_resume_file`: as in
    `evaluate_policy`."""
    key = _evaluation_key(model, inference) if resume_file is not None else ""
    result = evaluate_policy(
        ModelPolicy(model, inference), data, episodes, progress, resume_file=resume_file, resume_key=key, transport_errors=transport_errors,
        keep_resume_file=keep_resume_file,
    )
    return {"task": result["task"], "inference": inference.to_dict(), "steps": result["steps"], "episodes": result["episodes"], "summary": result["summary"]}


def _evaluation_key(model: Transporter, inference: InferenceConfig) -> str:
    """A digest of everything of the model's policy an episode's outcome depends on: the inference, the
    model's settings (some, such as the place anchor, are in no weight) and the weights."""
    import hashlib

    settings = inference.to_dict()
    if not settings["repeat_radius_mm"]:  # added since the first resume files: off, their key stays theirs
        del settings["repeat_radius_mm"]
    digest = hashlib.sha256(json.dumps([settings, model.cfg.to_dict()], sort_keys=True, default=str).encode())
    for module in (model.attention, model.transport):
        for name, tensor in module.state_dict().items():
            digest.update(name.encode())
            digest.update(tensor.detach().to("cpu").contiguous().view(-1).view(torch.uint8).numpy().tobytes())
    return digest.hexdigest()


RESUME_FORMAT = 1  # in the first line of a resume file; one more whenever its rows or outcomes change
# incompatibly (an added outcome that the summaries take only where every episode has it does not)


def _resumed_episodes(path: Path, header: dict, seeds: list[int]) -> list[dict]:
    """The finished episodes a resume file holds under `header`, in order, as far as they are the first
    of `seeds`; the file rewritten to exactly those (a line cut off by a stop is dropped), or started
    afresh where it is another evaluation's or unreadable."""
    kept: list[dict] = []
    try:
        lines = path.read_text().splitlines() if path.exists() else []
    except (OSError, UnicodeDecodeError):
        lines = []
    try:
        same = bool(lines) and json.loads(lines[0]) == header
    except json.JSONDecodeError:
        same = False
    for line in lines[1:] if same else []:
        try:
            episode = json.loads(line)
            ok = isinstance(episode, dict) and {"rows", "outcome"} <= set(episode) and len(kept) < len(seeds) and episode["outcome"]["seed"] == seeds[len(kept)]
        except (json.JSONDecodeError, KeyError, TypeError):
            ok = False
        if not ok:
            break
        kept.append(episode)
    text = "".join(json.dumps(line) + "\n" for line in [header, *kept])
    atomic_write(path, lambda p: p.write_text(text))
    return kept


def evaluate_policy(
    policy: Policy, data: str | os.PathLike | Demonstrations, episodes: int | None = None, progress: bool = True,
    resume_file: str | os.PathLike | None = None, resume_key: str = "", transport_errors: bool = True,
    keep_resume_file: bool = False,
) -> dict:
    """`evaluate` for any policy: the closed loop over the seeds of a test directory, with the task, the
    per-step rows, the per-episode outcomes and their summary. With `resume_file`, each finished episode
    is appended to it, and the episodes it holds for `resume_key` are not run again (an episode's
    outcome depends on its seed alone, so the rows are those of an evaluation run through); the file is
    removed when the evaluation completes, or with `keep_resume_file` left for the caller to remove once
    it has stored the result (a stop in between then costs nothing: the file holds every episode, and
    the next run reads them all and runs none). `transport_errors`: as in `evaluate`."""
    demos = data if isinstance(data, Demonstrations) else Demonstrations(data)
    env = make_env(demos.task, render=demos.metadata.get("render", "cameras"))
    policy.check_workspace(env.workspace, f"the simulator of {demos.task}")
    rows, outcomes = [], []
    chosen = list(demos)[: episodes if episodes is not None else len(demos)]
    resume = None if resume_file is None else Path(resume_file)
    if resume is not None:
        if not resume_key:
            raise P3Error("evaluate_policy: a resume_file needs a resume_key that names the policy (its weights and settings)")
        from . import __version__

        header = {
            "p3_evaluation": RESUME_FORMAT, "key": resume_key, "task": demos.task, "render": demos.metadata.get("render", "cameras"),
            "transport_errors": transport_errors, "p3": __version__,
        }
        for episode in _resumed_episodes(resume, header, [ep.seed for ep in chosen]):
            rows += episode["rows"]
            outcomes.append(episode["outcome"])
    shown = bar(len(chosen), "evaluation", "episode", progress)
    shown.update(len(outcomes))
    for ep in chosen[len(outcomes):]:
        obs = env.reset(ep.seed)
        steps_before = len(rows)
        for t in range(env.max_steps):
            scene = env.scene
            if not scene.grasp_segments():
                break  # what is left cannot be grasped (e.g. pushed against a wall): nothing to measure
            pick = policy.pick(obs, scene)
            att = metrics.attention_error(scene, [pick.as_array()])
            transport = (float("nan"), float("nan"))
            if transport_errors:
                i, true_pick = Oracle(scene, seed=ep.seed * 1000 + t).sample_pick()
                place_true = policy.place(obs, scene, true_pick)
                tr = metrics.transport_error(scene, i, true_pick, [place_true.as_array()])
                transport = (float(tr[0][0]), float(tr[1][0]))
            place = policy.place(obs, scene, pick)
            result = env.step(pick, place)
            ex = result.execution_error or (float("nan"), float("nan"))
            rows.append(
                {
                    "seed": ep.seed,
                    "step": t,
                    "attention_mm": float(att[0][0]),
                    "attention_deg": float(att[1][0]),
                    "transport_mm": transport[0],
                    "transport_deg": transport[1],
                    "execution_mm": float(ex[0]),
                    "execution_deg": float(ex[1]),
                    "success": bool(result.success),
                    "failure": result.failure or "",
                }
            )
            obs = result.observation
            if result.done:
                break
        # An episode succeeds when every object ends in its slot within the task's steps (a retry after
        # a failed attempt counts, as in the simulator's episode); its steps are attempts, not trials.
        # `placed`: the fraction of the objects flat in their slots, p3's strict test object by object
        # (kits: the strict counterpart of the loose test's fraction; one object: the success itself).
        placed = 1.0 - len(env.scene.pending()) / len(env.scene.objects)
        outcomes.append({"seed": ep.seed, "steps": len(rows) - steps_before, "success": not env.scene.pending(), "loose": metrics.loose_success(env.scene), "placed": placed})
        if resume is not None:
            with open(resume, "a") as f:  # NaN errors are written as NaN, which json reads back
                f.write(json.dumps({"rows": rows[steps_before:], "outcome": outcomes[-1]}) + "\n")
                f.flush()
                os.fsync(f.fileno())
        shown.update(1)
        shown.set_postfix_str(f"{sum(o['success'] for o in outcomes)} succeeded", refresh=False)
    shown.close()
    if resume is not None and not keep_resume_file:
        resume.unlink(missing_ok=True)
    return {"task": demos.task, "steps": rows, "episodes": outcomes, "summary": summarize(rows, outcomes)}


def evaluate_module(
    model: Transporter,
    data: str | os.PathLike | Demonstrations,
    module: str,
    inference: InferenceConfig,
    episodes: int | None = None,
) -> dict:
    """One module alone, as the paper evaluates them: along the oracle's own trajectory of each test
    episode (the demonstration), the attention error of the predicted pick or the transport error of
    the place predicted from the oracle's pick, at every step. Returns the per-step rows and the means
    (`{module}_mm`, `{module}_deg`, `hit_rate`)."""
    if module not in ("attention", "transport"):
        raise P3Error(f"invalid module: expected 'attention' or 'transport', got {module!r}")
    demos = data if isinstance(data, Demonstrations) else Demonstrations(data)
    env = make_env(demos.task, render=demos.metadata.get("render", "cameras"))
    model.cfg.check_workspace(env.workspace, f"the simulator of {demos.task}")
    model.eval()
    device = next(model.attention.parameters()).device
    rows = []
    for ep in list(demos)[: episodes if episodes is not None else len(demos)]:
        obs = env.reset(ep.seed)
        for t in range(env.max_steps):
            scene = env.scene
            if not scene.grasp_segments():
                break
            oracle = Oracle(scene, seed=ep.seed * 1000 + t)  # the demonstration's own oracle
            i, true_pick = oracle.sample_pick()
            true_place = oracle.sample_place(i, true_pick)
            x = prepare_observations(obs.height, obs.color, model.cfg.downsample).to(device)
            if module == "attention":
                pick, _ = infer_pick(model, x, inference)
                err = metrics.attention_error(scene, [pick.as_array()])
            else:
                place, _ = infer_place(model, x, true_pick, inference)
                err = metrics.transport_error(scene, i, true_pick, [place.as_array()])
            rows.append({"seed": ep.seed, "step": t, f"{module}_mm": float(err[0][0]), f"{module}_deg": float(err[1][0]), "hit": bool(err[2][0])})
            result = env.step(true_pick, true_place)
            obs = result.observation
            if result.done:
                break
    summary = {
        f"{module}_mm": _finite_mean(rows, f"{module}_mm"),
        f"{module}_deg": _finite_mean(rows, f"{module}_deg"),
        "hit_rate": _finite_mean(rows, "hit"),
        "steps": len(rows),
    }
    return {"task": demos.task, "module": module, "inference": inference.to_dict(), "steps": rows, "summary": summary}


HIT_MM = 10.0  # a prediction this close to its label counts as a hit, as the simulator's metrics count one


def evaluate_recorded(model: Transporter, data: str | os.PathLike | Demonstrations, module: str, inference: InferenceConfig, episodes: int | None = None) -> dict:
    """One module on recorded steps, without a simulator: at every step, on the observation before it,
    the predicted pick against the recorded pick (distance in mm; rotation modulo pi, the gripper's
    symmetry), or the place predicted from the recorded pick against the recorded place (distance;
    rotation modulo the object's symmetry order k, turned about the gripper; none for k = 0). A
    recording knows one right answer per step where the simulator knows every valid pose
    (`evaluate_module`), so the two are not the same measure: another valid pick counts here as an
    error, and for an object held off its centre a place turned by 2*pi/k about the gripper counts as
    right. Returns rows and means as `evaluate_module` does (`hit`: within 10 mm)."""
    if module not in ("attention", "transport"):
        raise P3Error(f"invalid module: expected 'attention' or 'transport', got {module!r}")
    demos = data if isinstance(data, Demonstrations) else Demonstrations(data)
    model.cfg.check_workspace(demos.workspace, f"{demos.root}")
    model.eval()
    device = next(model.attention.parameters()).device
    rows = []
    for n, ep in enumerate(list(demos)[: episodes if episodes is not None else len(demos)]):
        for t in range(ep.steps):
            x = prepare_observations(ep.height[t], ep.color[t], model.cfg.downsample).to(device)
            recorded_pick = SE2(*ep.pick[t])
            if module == "attention":
                pose, _ = infer_pick(model, x, inference)
                label, order = ep.pick[t], 2
            else:
                pose, _ = infer_place(model, x, recorded_pick, inference)
                label, order = ep.place[t], int(ep.symmetry[t])  # 0: continuous symmetry, any rotation is right
            mm = 1000.0 * float(np.hypot(pose.x - label[0], pose.y - label[1]))
            deg = 0.0 if order == 0 else float(np.degrees(se2.angle_distance(pose.theta, label[2], order)))
            rows.append({"seed": ep.seed if ep.seed is not None else n, "step": t, f"{module}_mm": mm, f"{module}_deg": deg, "hit": mm < HIT_MM})
    summary = {f"{module}_mm": _finite_mean(rows, f"{module}_mm"), f"{module}_deg": _finite_mean(rows, f"{module}_deg"), "hit_rate": _finite_mean(rows, "hit"), "steps": len(rows)}
    return {"task": demos.task, "module": module, "inference": inference.to_dict(), "steps": rows, "summary": summary}


def evaluate_recordings(model: Transporter, data: str | os.PathLike | Demonstrations, inference: InferenceConfig, episodes: int | None = None) -> dict:
    """`evaluate` for recordings the simulator cannot replay: both modules against the recorded poses
    (`evaluate_recorded`), one row per step with both errors; no execution error or success (nothing
    is executed), NaN in the summary."""
    demos = data if isinstance(data, Demonstrations) else Demonstrations(data)
    parts = {m: evaluate_recorded(model, demos, m, inference, episodes) for m in ("attention", "transport")}
    rows = [{k: v for k, v in {**a, **t}.items() if k != "hit"} for a, t in zip(parts["attention"]["steps"], parts["transport"]["steps"])]
    summary = summarize(rows, [])
    return {"task": demos.task, "inference": inference.to_dict(), "recorded": True, "steps": rows, "episodes": [], "summary": summary}


def _finite_mean(rows: list[dict], key: str) -> float:
    """The mean of `key` over the rows where it is finite (an attempt that never got to execute has no
    execution error); NaN where none is."""
    values = np.array([r[key] for r in rows], float)
    values = values[np.isfinite(values)]
    return float(values.mean()) if len(values) else float("nan")


def summarize(rows: list[dict], episodes: list[dict]) -> dict:
    """Mean errors over the steps (attempts) and the success rate over the episodes."""
    keys = ("attention_mm", "attention_deg", "transport_mm", "transport_deg", "execution_mm", "execution_deg")
    out = {k: _finite_mean(rows, k) if rows and k in rows[0] else float("nan") for k in keys}
    out["success_rate"] = float(np.mean([e["success"] for e in episodes])) if episodes else float("nan")
    # ravens' loose test (1 cm, 15 degrees; kits: the fraction of objects), where the episodes have it
    loose = [e["loose"] for e in episodes if "loose" in e]
    out["loose_success_rate"] = float(np.mean(loose)) if loose else float("nan")
    # Over every episode or none: a resumed evaluation of an older p3 has it for some episodes only.
    placed = [e.get("placed") for e in episodes]
    out["objects_placed_rate"] = float(np.mean(placed)) if placed and None not in placed else float("nan")
    out["steps"] = len(rows)
    out["episodes"] = len(episodes)
    return out


def summary_of(result: dict) -> dict:
    """The summary of an evaluation as `evaluate` computes it now. Evaluations written before the
    episodes were recorded averaged success over steps (a failed attempt and its successful retry
    made 50%); for them the episodes are rebuilt from the steps, which is exact for the insertion
    tasks (one object: the episode succeeds when one of its steps does) and refused for the others."""
    if "episodes" in result:
        return result["summary"]
    if not result["task"].startswith("block-insertion-"):
        raise P3Error(f"{result['task']}: this evaluation predates its episode records; evaluate it again")
    by_seed: dict[int, list[dict]] = {}
    for r in result["steps"]:
        by_seed.setdefault(int(r["seed"]), []).append(r)
    episodes = [{"seed": seed, "steps": len(rs), "success": any(r["success"] for r in rs)} for seed, rs in by_seed.items()]
    return summarize(result["steps"], episodes)


def format_table(results: dict[str, dict]) -> str:
    """A markdown table of mean errors, one row per named result; success under both tests, and the
    fraction of objects flat in their slots (the kits' five; for one object the success itself)."""
    lines = [
        "| model | attention mm | attention deg | transport mm | transport deg | execution mm | execution deg | success | loose success (1 cm, 15 deg) | objects flat in their slots |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r in results.items():
        s = r["summary"]
        lines.append(
            f"| {name} | {s['attention_mm']:.2f} | {s['attention_deg']:.2f} | {s['transport_mm']:.2f} | {s['transport_deg']:.2f} | "
            f"{s['execution_mm']:.2f} | {s['execution_deg']:.2f} | {_percent(s['success_rate'])} | {_percent(s.get('loose_success_rate'))} | {_percent(s.get('objects_placed_rate'))} |"
        )
    return "\n".join(lines)


def _percent(rate: float | None) -> str:
    return "-" if rate is None or rate != rate else f"{100 * rate:.0f}%"


def write_results(result: dict, out: str | os.PathLike) -> tuple[Path, Path]:
    """Writes `out.json` (everything) and `out.csv` (per-step rows), atomically. `out` is a path
    without the extension; dots in it stay (`runs/m.v2` writes `runs/m.v2.json`), a given `.json` or
    `.csv` is dropped."""
    base = Path(out)
    if base.suffix in (".json", ".csv"):
        base = base.with_suffix("")
    base.parent.mkdir(parents=True, exist_ok=True)
    json_path, csv_path = base.with_name(base.name + ".json"), base.with_name(base.name + ".csv")
    atomic_write(json_path, lambda p: p.write_text(json.dumps(result, indent=2)))
    buf = io.StringIO()
    if result["steps"]:
        writer = csv.DictWriter(buf, fieldnames=list(result["steps"][0]))
        writer.writeheader()
        writer.writerows(result["steps"])
    atomic_write(csv_path, lambda p: p.write_text(buf.getvalue()))
    return json_path, csv_path
