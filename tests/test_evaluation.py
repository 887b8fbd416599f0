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
