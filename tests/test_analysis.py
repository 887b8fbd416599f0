"""The analysis on synthetic tables with a planted effect, and on a real tiny sweep through the CLI."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from p3.analysis import AnalysisError, analyze
from p3.cli import main


def planted(seed: int = 0) -> pd.DataFrame:
    """Transport rows over every combination, the error planted: qr 6 degrees lower than cr, exact
    training 2 lower than discrete, more steps a little lower; the task and the seed do not matter."""
    rng = np.random.default_rng(seed)
    rows = []
    for task in ("block-insertion-cube", "block-insertion-l"):
        for variant in ("cr", "qr"):
            for method in ("discrete", "exact"):
                for steps in (1000, 2000):
                    for s in range(4):
                        err = 20.0 - 6.0 * (variant == "qr") - 2.0 * (method == "exact") - 0.5 * (steps == 2000) + rng.normal(0, 0.3)
                        rows.append(dict(module="transport", task=task, demos=10, seed=s, variant=variant, method=method, steps=steps, inference="discrete 36", error_mm=1.0, error_deg=err, hit_rate=0.5))
    return pd.DataFrame(rows)


def test_the_planted_effect_ranks_first_and_keeps_its_best_value():
    result = analyze(planted(), "transport_deg", log=lambda *_: None)
    assert result["importance"][0]["feature"] == "variant"
    assert [r["feature"] for r in result["importance"]][:2] == ["variant", "method"]
    assert result["selection"][0] == {"feature": "variant", "dropped": "cr"}
    assert result["selected"]["variant"] == "qr" and result["selected"]["method"] == "exact"
    # Hyperparameters without an effect are not selected on: the selection stops before them.
    assert "task" not in [s["feature"] for s in result["selection"]]
    assert "seed" not in [s["feature"] for s in result["selection"]]


def test_the_selection_log_states_the_stopping_rule():
    lines = []
    analyze(planted(1), "transport_deg", log=lines.append)
    text = "\n".join(lines)
    assert "permutation importance is at least" in text and "stop:" in text


def test_bad_requests_name_the_problem():
    with pytest.raises(AnalysisError, match="unknown metric"):
        analyze(planted(), "transport_furlongs", log=lambda *_: None)
    with pytest.raises(AnalysisError, match="unknown feature"):
        analyze(planted(), "transport_deg", features=["colour"], log=lambda *_: None)
    with pytest.raises(AnalysisError, match="attention rows"):
        analyze(planted(), "attention_deg", log=lambda *_: None)


def test_the_cli_reads_a_csv_and_writes_the_json_and_plots(tmp_path, capsys):
    csv = tmp_path / "results.csv"
    planted().to_csv(csv, index=False)
    out = tmp_path / "analysis.json"
    assert main(["analyze", str(csv), "--metric", "transport_deg", "--features", "variant,method,task", "--json", str(out), "--plots", str(tmp_path / "plots")]) == 0
    result = json.loads(out.read_text())
    assert set(result) >= {"importance", "selection", "selected"}
    assert [r["feature"] for r in result["importance"]][0] == "variant"
    assert {"feature", "gini", "permutation"} == set(result["importance"][0])
    assert sorted(p.name for p in (tmp_path / "plots").glob("*.png")) == ["importance-transport_deg.png", "steps-transport_deg.png"]


def test_the_cli_names_an_unknown_metric(tmp_path, capsys):
    csv = tmp_path / "results.csv"
    planted().to_csv(csv, index=False)
    assert main(["analyze", str(csv), "--metric", "nope"]) == 2
    assert "unknown metric" in capsys.readouterr().err
