"""The success rate is a rate over episodes: a failed attempt and its successful retry are one
successful episode, not 50%."""

import dataclasses

import pytest
import torch

from p3 import P3Error
from p3.config import InferenceConfig, ModelConfig
from p3.data import Demonstrations, generate
from p3.evaluation import evaluate, summarize, summary_of
from p3.model import Transporter


def step(seed, t, success, failure=""):
    errors = dict.fromkeys(("attention_mm", "attention_deg", "transport_mm", "transport_deg", "execution_mm", "execution_deg"), 1.0)
    return {"seed": seed, "step": t, **errors, "success": success, "failure": failure}


# Seed 1: the jaws hit something on the first attempt, the retry succeeds. Seed 3: three failed attempts.
STEPS = [step(1, 0, False, "collision_on_descent"), step(1, 1, True), step(3, 0, False, "not_flat"), step(3, 1, False, "not_flat"), step(3, 2, False, "not_flat")]


def test_success_rate_counts_episodes_not_attempts():
    episodes = [{"seed": 1, "steps": 2, "success": True}, {"seed": 3, "steps": 3, "success": False}]
    s = summarize(STEPS, episodes)
    assert s["success_rate"] == 0.5  # over attempts it would be 1/5
    assert (s["steps"], s["episodes"]) == (5, 2)


def test_evaluations_written_before_episodes_were_recorded_are_recounted():
    old = {"task": "block-insertion-l", "steps": STEPS, "summary": {"success_rate": 0.2}}
    assert summary_of(old)["success_rate"] == 0.5
    current = {"task": "assembling-kits", "steps": STEPS, "episodes": [], "summary": {"success_rate": 0.0}}
    assert summary_of(current) is current["summary"]  # recorded episodes are taken as they are
    with pytest.raises(P3Error, match="predates its episode records"):
        summary_of({"task": "assembling-kits", "steps": STEPS, "summary": {}})  # several objects: not derivable


def test_evaluate_records_one_outcome_per_episode(tmp_path):
    test = Demonstrations(generate("block-insertion-cube", 2, "test", tmp_path, render="ortho", progress=False))
    torch.manual_seed(0)
    model = Transporter.new(ModelConfig.preset("tiny"))
    result = evaluate(model, test, InferenceConfig.discrete(), progress=False)
    episodes = result["episodes"]
    assert [e["seed"] for e in episodes] == [ep.seed for ep in test]
    for e in episodes:
        attempts = [r for r in result["steps"] if r["seed"] == e["seed"]]
        assert e["steps"] == len(attempts) >= 1
        assert e["success"] == any(r["success"] for r in attempts)  # one object: success in some attempt
    assert result["summary"]["success_rate"] == sum(e["success"] for e in episodes) / len(episodes)
    assert result["summary"]["episodes"] == 2


def test_evaluate_module_means_leave_out_non_finite_errors(tmp_path, monkeypatch):
    # One step's transport error is NaN (as for a place the metric cannot rate): the means are those
    # of the other steps, as `summarize` takes them, not NaN.
    import numpy as np

    from p3 import evaluation
    from p3.evaluation import evaluate_module

    demos = generate("block-insertion-cube", 3, "test", tmp_path / "t", render="ortho", progress=False)
    model = Transporter.new(ModelConfig.preset("tiny"))
    real, calls = evaluation.metrics.transport_error, []

    def transport_error(*args):
        mm, deg, hit = real(*args)
        calls.append((float(mm[0]), float(deg[0])))
        if len(calls) == 2:
            return np.array([np.nan]), np.array([np.nan]), hit
        return mm, deg, hit

    monkeypatch.setattr(evaluation.metrics, "transport_error", transport_error)
    summary = evaluate_module(model, demos, "transport", InferenceConfig.discrete(), episodes=3)["summary"]
    kept = [c for i, c in enumerate(calls) if i != 1]
    assert len(calls) == 3 and summary["steps"] == 3
    assert summary["transport_mm"] == pytest.approx(np.mean([mm for mm, _ in kept]))
    assert summary["transport_deg"] == pytest.approx(np.mean([deg for _, deg in kept]))


class Interrupting:
    """A real model's policy that is stopped (as by Ctrl-C or the end of a session) at its `stop_at`-th
    pick, and counts the picks and places it was asked for."""

    def __init__(self, policy, stop_at=None):
        self.policy, self.stop_at, self.picks, self.places = policy, stop_at, 0, 0

    def check_workspace(self, workspace, what):
        self.policy.check_workspace(workspace, what)

    def pick(self, obs, scene):
        self.picks += 1
        if self.picks == self.stop_at:
            raise KeyboardInterrupt
        return self.policy.pick(obs, scene)

    def place(self, obs, scene, pick):
        self.places += 1
        return self.policy.place(obs, scene, pick)


def same(a, b):
    """Equal, NaN included (a NaN error is written as NaN)."""
    import json

    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


@pytest.fixture(scope="module")
def resumable(tmp_path_factory):
    """Three test episodes, a model, its inference and its evaluation run through."""
    root = tmp_path_factory.mktemp("resume")
    test = Demonstrations(generate("block-insertion-cube", 3, "test", root / "test", render="ortho", progress=False))
    torch.manual_seed(0)
    model = Transporter.new(ModelConfig.preset("tiny"))
    inference = InferenceConfig.discrete(4, 8)
    return test, model, inference, evaluate(model, test, inference, progress=False)


def stopped(policy_of, test, resume, key, after_episodes, whole, already=0, **kw):
    """Runs the evaluation into `resume` (which holds `already` finished episodes) until the first pick
    of episode `after_episodes` stops it."""
    from p3.evaluation import evaluate_policy

    stop_at = sum(e["steps"] for e in whole["episodes"][already:after_episodes]) + 1
    with pytest.raises(KeyboardInterrupt):
        evaluate_policy(Interrupting(policy_of(), stop_at=stop_at), test, progress=False, resume_file=resume, resume_key=key, **kw)
    assert len(resume.read_text().splitlines()) == 1 + after_episodes  # the header and the finished episodes


def test_a_stopped_evaluation_goes_on_from_its_finished_episodes(tmp_path, resumable):
    import json

    from p3.evaluation import ModelPolicy, _evaluation_key, evaluate_policy

    test, model, inference, whole = resumable
    attempts = [e["steps"] for e in whole["episodes"]]
    resume, key = tmp_path / "partial.jsonl", _evaluation_key(model, inference)
    stopped(lambda: ModelPolicy(model, inference), test, resume, key, 1, whole)
    # Stopped again, in the third episode, after a stop that cut the last line off while it was
    # written: the cut line is dropped and the file rewritten, so the second episode follows the first.
    with open(resume, "a") as f:
        f.write('{"rows": [{"seed": ')
    stopped(lambda: ModelPolicy(model, inference), test, resume, key, 2, whole, already=1)
    assert all(json.loads(line) for line in resume.read_text().splitlines())
    went_on = Interrupting(ModelPolicy(model, inference))
    resumed = evaluate_policy(went_on, test, progress=False, resume_file=resume, resume_key=key)
    assert went_on.picks == attempts[2]  # only the third episode was run again
    assert same(resumed["episodes"], whole["episodes"]) and same(resumed["steps"], whole["steps"]) and same(resumed["summary"], whole["summary"])
    assert not resume.exists()  # removed once complete


def test_evaluate_passes_its_resume_file_on(tmp_path, resumable, monkeypatch):
    from p3 import evaluation
    from p3.evaluation import ModelPolicy, _evaluation_key

    test, model, inference, whole = resumable
    resume = tmp_path / "partial.jsonl"
    stopped(lambda: ModelPolicy(model, inference), test, resume, _evaluation_key(model, inference), 2, whole)
    picks = []
    real_pick = ModelPolicy.pick
    monkeypatch.setattr(evaluation.ModelPolicy, "pick", lambda self, obs, scene: picks.append(1) or real_pick(self, obs, scene))
    result = evaluate(model, test, inference, progress=False, resume_file=resume)
    assert len(picks) == whole["episodes"][2]["steps"] and same(result["episodes"], whole["episodes"])


def test_a_partial_evaluation_of_another_policy_or_test_is_not_reused(tmp_path, resumable):
    from p3.evaluation import ModelPolicy, _evaluation_key, evaluate_policy

    test, model, inference, whole = resumable
    torch.manual_seed(1)
    other = Transporter.new(ModelConfig.preset("tiny"))
    key = _evaluation_key(model, inference)
    assert key == _evaluation_key(model, inference)
    assert key != _evaluation_key(other, inference) and key != _evaluation_key(model, InferenceConfig.discrete(4, 12))
    place_anchor = "crop" if model.cfg.place_anchor != "crop" else "pick"
    assert key != _evaluation_key(Transporter(dataclasses.replace(model.cfg, place_anchor=place_anchor), model.attention, model.transport), inference)
    all_picks = sum(e["steps"] for e in whole["episodes"])

    def rerun(resume, test=test, **kw):
        ran = Interrupting(ModelPolicy(model, inference))
        result = evaluate_policy(ran, test, progress=False, resume_file=resume, resume_key=key, **kw)
        return ran.picks, result

    # Another model's episodes.
    resume = tmp_path / "other-model.jsonl"
    stopped(lambda: ModelPolicy(other, inference), test, resume, _evaluation_key(other, inference), 1, evaluate(other, test, inference, progress=False))
    picks, result = rerun(resume)
    assert picks == all_picks and same(result["summary"], whole["summary"])
    # This model's episodes, but with the transport's errors where they are not asked for.
    resume = tmp_path / "transport-errors.jsonl"
    stopped(lambda: ModelPolicy(model, inference), test, resume, key, 2, whole)
    assert rerun(resume, transport_errors=False)[0] == all_picks
    # This model's episodes of other seeds.
    resume = tmp_path / "other-seeds.jsonl"
    others = Demonstrations(generate("block-insertion-cube", 3, "test", tmp_path / "others", seed_start=101, render="ortho", progress=False))
    stopped(lambda: ModelPolicy(model, inference), others, resume, key, 2, evaluate(model, others, inference, progress=False))
    assert rerun(resume)[0] == all_picks
    # Fewer episodes asked for than the file holds: those asked for, none run.
    resume = tmp_path / "fewer.jsonl"
    stopped(lambda: ModelPolicy(model, inference), test, resume, key, 2, whole)
    picks, result = rerun(resume, episodes=1)
    assert picks == 0 and same(result["episodes"], whole["episodes"][:1])
    with pytest.raises(P3Error, match="resume_key"):
        evaluate_policy(ModelPolicy(model, inference), test, progress=False, resume_file=tmp_path / "nameless.jsonl")


def test_without_transport_errors_the_outcomes_and_execution_are_the_same(resumable):
    import math

    from p3.evaluation import ModelPolicy, evaluate_policy

    test, model, inference, whole = resumable
    lean_policy = Interrupting(ModelPolicy(model, inference))
    lean = evaluate_policy(lean_policy, test, progress=False, transport_errors=False)
    assert lean_policy.places == lean_policy.picks  # one place a step: its own pick's
    assert same(lean["episodes"], whole["episodes"])
    kept = ("seed", "step", "attention_mm", "attention_deg", "execution_mm", "execution_deg", "success", "failure")
    assert same([{k: r[k] for k in kept} for r in lean["steps"]], [{k: r[k] for k in kept} for r in whole["steps"]])
    assert all(math.isnan(r["transport_mm"]) and math.isnan(r["transport_deg"]) for r in lean["steps"])
    assert math.isnan(lean["summary"]["transport_mm"]) and not math.isnan(whole["summary"]["transport_mm"])
