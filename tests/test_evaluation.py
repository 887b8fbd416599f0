"""The success rate is a rate over episodes: a failed attempt and its successful retry are one
successful episode, not 50%."""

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
    pick, and counts the picks it was asked for."""

    def __init__(self, policy, stop_at=None):
        self.policy, self.stop_at, self.picks = policy, stop_at, 0

    def check_workspace(self, workspace, what):
        self.policy.check_workspace(workspace, what)

    def pick(self, obs, scene):
        self.picks += 1
        if self.picks == self.stop_at:
            raise KeyboardInterrupt
        return self.policy.pick(obs, scene)

    def place(self, obs, scene, pick):
        return self.policy.place(obs, scene, pick)


def test_a_stopped_evaluation_goes_on_from_its_finished_episodes(tmp_path):
    import json

    from p3.evaluation import ModelPolicy, _evaluation_key, evaluate_policy

    test = Demonstrations(generate("block-insertion-cube", 3, "test", tmp_path / "test", render="ortho", progress=False))
    torch.manual_seed(0)
    model = Transporter.new(ModelConfig.preset("tiny"))
    inference = InferenceConfig.discrete(4, 8)
    whole = evaluate(model, test, inference, progress=False)
    first_attempts = [e["steps"] for e in whole["episodes"]]
    resume = tmp_path / "partial.jsonl"
    key = _evaluation_key(model, inference)
    # Stopped in the third episode: the first two are kept.
    with pytest.raises(KeyboardInterrupt):
        evaluate_policy(Interrupting(ModelPolicy(model, inference), stop_at=sum(first_attempts[:2]) + 1), test, progress=False, resume_file=resume, resume_key=key)
    assert len(resume.read_text().splitlines()) == 1 + 2  # the header and two episodes
    # A stop while an episode was being written leaves a cut-off line: it is dropped, not read.
    with open(resume, "a") as f:
        f.write('{"rows": [{"seed": ')
    went_on = Interrupting(ModelPolicy(model, inference))
    resumed = evaluate_policy(went_on, test, progress=False, resume_file=resume, resume_key=key)
    assert went_on.picks == first_attempts[2]  # only the third episode was run again
    assert json.dumps(resumed["episodes"]) == json.dumps(whole["episodes"])
    assert json.dumps(resumed["steps"]) == json.dumps(whole["steps"]) and resumed["summary"] == whole["summary"]
    assert not resume.exists()  # removed once complete


def test_a_partial_evaluation_of_other_weights_or_inference_is_not_reused(tmp_path):
    from p3.evaluation import ModelPolicy, _evaluation_key, evaluate_policy

    test = Demonstrations(generate("block-insertion-cube", 2, "test", tmp_path / "test", render="ortho", progress=False))
    torch.manual_seed(0)
    model = Transporter.new(ModelConfig.preset("tiny"))
    torch.manual_seed(1)
    other = Transporter.new(ModelConfig.preset("tiny"))
    inference = InferenceConfig.discrete(4, 8)
    key = _evaluation_key(model, inference)
    assert key == _evaluation_key(model, inference)
    assert key != _evaluation_key(other, inference) and key != _evaluation_key(model, InferenceConfig.discrete(4, 12))
    resume = tmp_path / "partial.jsonl"
    stop_at = evaluate(other, test, inference, progress=False)["episodes"][0]["steps"] + 1  # in the second episode
    with pytest.raises(KeyboardInterrupt):
        evaluate_policy(Interrupting(ModelPolicy(other, inference), stop_at=stop_at), test, progress=False, resume_file=resume, resume_key=_evaluation_key(other, inference))
    assert len(resume.read_text().splitlines()) == 2  # the other model's first episode
    ran = Interrupting(ModelPolicy(model, inference))
    result = evaluate_policy(ran, test, progress=False, resume_file=resume, resume_key=key)
    assert ran.picks == sum(e["steps"] for e in result["episodes"])  # every episode run: the other model's was not reused
    assert result["summary"] == evaluate(model, test, inference, progress=False)["summary"]


def test_without_transport_errors_the_outcomes_and_execution_are_the_same(tmp_path):
    import math

    test = Demonstrations(generate("block-insertion-cube", 2, "test", tmp_path, render="ortho", progress=False))
    torch.manual_seed(0)
    model = Transporter.new(ModelConfig.preset("tiny"))
    inference = InferenceConfig.discrete(4, 8)
    full = evaluate(model, test, inference, progress=False)
    lean = evaluate(model, test, inference, progress=False, transport_errors=False)
    assert lean["episodes"] == full["episodes"]
    kept = ("seed", "step", "attention_mm", "attention_deg", "execution_mm", "execution_deg", "success", "failure")
    assert [{k: r[k] for k in kept} for r in lean["steps"]] == [{k: r[k] for k in kept} for r in full["steps"]]
    assert all(math.isnan(r["transport_mm"]) and math.isnan(r["transport_deg"]) for r in lean["steps"])
    assert math.isnan(lean["summary"]["transport_mm"]) and not math.isnan(full["summary"]["transport_mm"])
