"""demos -> train a few steps -> eval, through the command line, in seconds."""

import json
import subprocess
import sys

import pytest
import torch


def p3(*args, **kw):
    return subprocess.run([sys.executable, "-m", "p3.cli", *args], capture_output=True, text=True, **kw)


def test_demos_train_eval(tmp_path):
    train_dir, test_dir, ckpt_dir = tmp_path / "train", tmp_path / "test", tmp_path / "model"
    for split, out, n in (("train", train_dir, "2"), ("test", test_dir, "1")):
        r = p3("demos", "--task", "block-insertion-cube", "--n", n, "--split", split, "--out", str(out), "--render", "ortho", "--quiet")
        assert r.returncode == 0, r.stderr
    r = p3("train", "--data", str(train_dir), "--out", str(ckpt_dir), "--preset", "tiny", "--method", "exact", "--steps", "2", "--batch-size", "2",
           "--ema", "0.9", "--average-check-every", "1", "--turn-objects", "--quiet")
    assert r.returncode == 0, r.stderr
    ckpt = ckpt_dir / "step-000002.pt"
    assert ckpt.is_file() and "checkpoint:" in r.stdout
    trained = json.loads((ckpt_dir / "config.json").read_text())["train"]
    assert trained["ema"] == 0.9 and trained["turn_objects"] is True and trained["average_check_every"] == 1
    checks = json.loads((ckpt_dir / "average-checks.json").read_text())
    assert [(c["step"], c["module"]) for c in checks] == [(1, "attention"), (1, "transport"), (2, "attention"), (2, "transport")]
    r = p3("eval", "--model", str(ckpt), "--data", str(test_dir), "--inference", "iterative", "--turned-view", "--out", str(tmp_path / "eval"), "--quiet")
    assert r.returncode == 0, r.stderr
    assert "| model | attention mm" in r.stdout
    result = json.loads((tmp_path / "eval.json").read_text())
    assert result["task"] == "block-insertion-cube" and result["steps"]
    assert result["inference"]["turned_view"] is True
    assert (tmp_path / "eval.csv").read_text().startswith("seed,step,attention_mm")
    assert result["weights"] == "averaged"
    # The last iterate instead of the average, recorded as such.
    r = p3("eval", "--model", str(ckpt), "--data", str(test_dir), "--weights", "last", "--out", str(tmp_path / "last"), "--quiet")
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "last.json").read_text())["weights"] == "last"
    r = p3("eval", "--model", str(ckpt), "--data", str(test_dir), "--weights", "newest")
    assert r.returncode == 2 and "invalid choice" in r.stderr
    # Bad configuration values come back as one clear line naming the field.
    r = p3("train", "--data", str(train_dir), "--out", str(tmp_path / "m2"), "--preset", "tiny", "--steps", "0")
    assert r.returncode == 2 and "invalid steps" in r.stderr
    r = p3("train", "--data", str(train_dir), "--out", str(tmp_path / "m3"), "--preset", "tiny", "--ema", "1.5")
    assert r.returncode == 2 and "invalid ema" in r.stderr
    r = p3("train", "--data", str(train_dir), "--out", str(tmp_path / "m4"), "--preset", "tiny", "--average-check-every", "-5")
    assert r.returncode == 2 and "invalid average_check_every" in r.stderr
    r = p3("eval", "--model", str(ckpt), "--data", str(test_dir), "--pick-scale", "1.0")
    assert r.returncode == 2 and "invalid scale" in r.stderr


@pytest.mark.parametrize("order", ["--side-by-side", pytest.param("--no-side-by-side", marks=pytest.mark.slow)])
def test_quickstart_runs_the_whole_pipeline(tmp_path, order):
    # The real job at a tiny scale: both models, their evaluation, the table and the heatmaps; the
    # baseline in a worker process beside the p3-fast recipe, or one after the other.
    out = tmp_path / "qs"
    r = p3("quickstart", "--out", str(out), "--demos", "2", "--steps", "3", "--baseline-steps", "2", "--test", "2", "--preset", "tiny", order)
    assert r.returncode == 0, r.stderr
    assert ("side by side" if order == "--side-by-side" else "one after the other") in r.stdout
    table = (out / "comparison.md").read_text()
    assert "baseline (ic-cr" in table and "p3-fast recipe (ic-qr" in table and "turned view" in table
    for name in ("eval-discrete.json", "eval-exact.json", "eval-exact-turned.json", "heatmaps.png", "model-exact/step-000003.pt", "model-discrete/step-000002.pt"):
        assert (out / name).is_file(), name
    assert (out / "heatmaps.png").read_bytes()[:4] == b"\x89PNG"
    assert json.loads((out / "eval-exact.json").read_text())["inference"]["pick"]["method"] == "iterative"
    assert json.loads((out / "eval-exact-turned.json").read_text())["inference"]["turned_view"] is True
    ckpt = torch.load(out / "model-exact" / "step-000003.pt", map_location="cpu", weights_only=True)
    assert ckpt["recipe"] == "p3-fast" and (ckpt["train"]["lr_schedule"], ckpt["train"]["place_negatives"], ckpt["train"]["symmetric_labels"]) == ("cosine", 11, True)
    assert ckpt["inference"]["quarter_views"] and ckpt["inference"]["turned_view"]  # `p3 eval` of it uses the recipe's views, not the table's plain row


def test_a_stopped_p3_eval_goes_on_from_its_finished_episodes(tmp_path, monkeypatch):
    from p3 import evaluation
    from p3.cli import main

    train_dir, test_dir = tmp_path / "train", tmp_path / "test"
    for split, out, n in (("train", train_dir, "1"), ("test", test_dir, "2")):
        assert main(["demos", "--task", "block-insertion-cube", "--n", n, "--split", split, "--out", str(out), "--render", "ortho", "--quiet"]) == 0
    assert main(["train", "--data", str(train_dir), "--out", str(tmp_path / "m"), "--preset", "tiny", "--steps", "1", "--quiet"]) == 0
    command = ["eval", "--model", str(tmp_path / "m" / "step-000001.pt"), "--data", str(test_dir), "--inference", "discrete", "--no-quarter-views", "--no-turned-view", "--quiet"]
    assert main([*command, "--out", str(tmp_path / "whole")]) == 0
    whole = json.loads((tmp_path / "whole.json").read_text())
    assert main(command) == 0 and not list(tmp_path.glob("*.in-progress.jsonl"))  # without --out: nothing kept
    picks, real_pick = [], evaluation.ModelPolicy.pick

    def pick(self, obs, scene):
        picks.append(1)
        if stop_at is not None and len(picks) == stop_at:
            raise KeyboardInterrupt
        return real_pick(self, obs, scene)

    monkeypatch.setattr(evaluation.ModelPolicy, "pick", pick)
    stop_at = whole["episodes"][0]["steps"] + 1  # Ctrl-C in the second episode
    assert main([*command, "--out", str(tmp_path / "e")]) == 130  # interrupted
    assert (tmp_path / "e.in-progress.jsonl").is_file() and not (tmp_path / "e.json").exists()
    picks.clear()
    stop_at = None
    assert main([*command, "--out", str(tmp_path / "e")]) == 0  # the same command again
    assert len(picks) == whole["episodes"][1]["steps"]  # the second episode only
    resumed = json.loads((tmp_path / "e.json").read_text())
    assert json.dumps(resumed["episodes"]) == json.dumps(whole["episodes"]) and json.dumps(resumed["steps"]) == json.dumps(whole["steps"])
    assert not (tmp_path / "e.in-progress.jsonl").exists()
    # Stopped after the last episode, while OUT was written: the episodes are kept, none runs again.
    real_write = evaluation.write_results

    def stopped_write(result, out):
        raise KeyboardInterrupt

    monkeypatch.setattr(evaluation, "write_results", stopped_write)
    assert main([*command, "--out", str(tmp_path / "f")]) == 130
    assert (tmp_path / "f.in-progress.jsonl").is_file()
    monkeypatch.setattr(evaluation, "write_results", real_write)
    picks.clear()
    assert main([*command, "--out", str(tmp_path / "f")]) == 0 and picks == []
    assert json.loads((tmp_path / "f.json").read_text())["episodes"] == resumed["episodes"]
    assert not (tmp_path / "f.in-progress.jsonl").exists()


def test_p3_eval_says_when_the_recipe_inference_has_changed_since_training(tmp_path, capsys):
    # A checkpoint keeps the inference of its training; its recipe's may have changed since (the
    # benchmark tests with today's). `p3 eval` says so, and --recipe uses today's.
    from p3 import recipes
    from p3.cli import main

    train_dir, test_dir = tmp_path / "train", tmp_path / "test"
    for split, out in (("train", train_dir), ("test", test_dir)):
        assert main(["demos", "--task", "block-insertion-cube", "--n", "1", "--split", split, "--out", str(out), "--render", "ortho", "--quiet"]) == 0
    assert main(["train", "--data", str(train_dir), "--out", str(tmp_path / "m"), "--recipe", "p3-fast", "--preset", "tiny", "--steps", "1", "--quiet"]) == 0
    path = tmp_path / "m" / "step-000001.pt"
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    today = recipes.get("p3-fast").inference.to_dict()
    assert ckpt["inference"] == today
    eval_command = ["eval", "--model", str(path), "--data", str(test_dir), "--episodes", "1"]

    def inference_of(out):
        return json.loads((tmp_path / f"{out}.json").read_text())["inference"]

    capsys.readouterr()
    assert main([*eval_command, "--out", str(tmp_path / "unchanged")]) == 0  # recorded = today's: no note
    assert "records the inference" not in capsys.readouterr().err and inference_of("unchanged") == today
    older = json.loads(json.dumps(today))
    older["place"]["n"], older["pick_candidates"] = 12, 1  # what p3-fast's inference once was
    assert older != today
    ckpt["inference"] = older
    torch.save(ckpt, path)
    assert main([*eval_command, "--out", str(tmp_path / "recorded")]) == 0
    err = capsys.readouterr().err
    assert "records the inference it was trained with" in err and "add --recipe p3-fast" in err
    assert inference_of("recorded") == older
    assert main([*eval_command, "--quiet", "--out", str(tmp_path / "quiet")]) == 0
    assert "records the inference" not in capsys.readouterr().err
    assert main([*eval_command, "--recipe", "p3-fast", "--out", str(tmp_path / "today")]) == 0
    assert "records the inference" not in capsys.readouterr().err and inference_of("today") == today
    assert main([*eval_command, "--recipe", "paper", "--out", str(tmp_path / "paper")]) == 0  # any recipe's, not the checkpoint's
    assert inference_of("paper") == recipes.get("paper").inference.to_dict() != today
    # A checkpoint that records no inference: its recipe's; one that records no recipe either: the default's.
    del ckpt["inference"]
    ckpt["recipe"] = "paper"
    torch.save(ckpt, path)
    assert main([*eval_command, "--out", str(tmp_path / "no-inference")]) == 0
    assert "records the inference" not in capsys.readouterr().err and inference_of("no-inference") == recipes.get("paper").inference.to_dict()
    del ckpt["recipe"]
    torch.save(ckpt, path)
    assert main([*eval_command, "--out", str(tmp_path / "no-recipe")]) == 0
    assert inference_of("no-recipe") == recipes.get(recipes.DEFAULT).inference.to_dict()


def test_threads_sets_torch_threads_for_train_and_eval_and_refuses_zero(tmp_path, capsys, monkeypatch):
    import p3.evaluation
    import p3.training
    from p3.cli import main

    train_dir, test_dir = tmp_path / "train", tmp_path / "test"
    for split, out in (("train", train_dir), ("test", test_dir)):
        assert main(["demos", "--task", "block-insertion-cube", "--n", "1", "--split", split, "--out", str(out), "--render", "ortho", "--quiet"]) == 0
    during = []  # the threads while the work runs, not only after it

    def watched(function):
        def run(*args, **kwargs):
            during.append((function.__name__, torch.get_num_threads()))
            return function(*args, **kwargs)
        return run

    monkeypatch.setattr(p3.training, "train", watched(p3.training.train))
    monkeypatch.setattr(p3.evaluation, "evaluate", watched(p3.evaluation.evaluate))
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        assert main(["train", "--data", str(train_dir), "--out", str(tmp_path / "m"), "--preset", "tiny", "--steps", "1", "--threads", "1", "--quiet"]) == 0
        torch.set_num_threads(2)
        model = str(tmp_path / "m" / "step-000001.pt")
        assert main(["eval", "--model", model, "--data", str(test_dir), "--episodes", "1", "--threads", "1", "--quiet"]) == 0
        assert during == [("train", 1), ("evaluate", 1)]
        capsys.readouterr()
        for command in (["train", "--data", str(train_dir), "--out", str(tmp_path / "m0")], ["eval", "--model", model, "--data", str(test_dir)]):
            assert main([*command, "--threads", "0", "--quiet"]) == 2  # one line, as every bad input of p3
            assert "invalid --threads: expected an integer >= 1, got 0" in capsys.readouterr().err
        assert not (tmp_path / "m0").exists()  # refused before anything was written
    finally:
        torch.set_num_threads(before)
