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


def test_the_selection_log_says_why_it_stopped_and_what_it_dropped():
    lines = []
    result = analyze(planted(1), "transport_deg", log=lines.append)
    text = "\n".join(lines)
    # Each drop is logged as it happens, then the reason the selection stopped (steps' 0.5-degree effect
    # is below the threshold once variant and method are fixed), which the result carries too.
    assert "drop variant = 'cr'" in text and "drop method = 'discrete'" in text
    assert result["stopped"] and f"stop: {result['stopped']}" in text
    assert result["stopped"].startswith("no hyperparameter matters")
    assert result["nothing_selected_because"] is None and result["undecided"] == ["steps"]


def null_table(seed: int) -> pd.DataFrame:
    """The planted table's rows with an error that no hyperparameter affects."""
    frame = planted(seed)
    frame["error_deg"] = 10.0 + np.random.default_rng(100 + seed).normal(0, 1.0, len(frame))
    return frame


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_a_table_without_effects_selects_nothing_and_says_why(seed):
    from p3.analysis import MIN_IMPORTANCE

    lines = []
    result = analyze(null_table(seed), "transport_deg", seed=seed, log=lines.append)
    assert all(r["permutation"] < MIN_IMPORTANCE for r in result["importance"]), result["importance"]
    assert result["selection"] == [] and result["selected"] == {}
    assert result["nothing_selected_because"].startswith("no hyperparameter matters")
    assert f"selected: nothing ({result['nothing_selected_because']})" in lines


def test_importance_is_measured_on_held_out_rows():
    # A forest scored on the rows it was fitted on finds importance in pure noise (it memorised them);
    # held out, the same noise is worth nothing.
    from p3.analysis import _importances

    frame = null_table(0)
    importance = _importances(frame, ["variant", "method", "seed"], frame["error_deg"].to_numpy(), seed=0)
    assert max(r["permutation"] for r in importance) < 0.01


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


def table_frame() -> pd.DataFrame:
    """Both modules and both task groups; the planted best: qr / exact / iterative for the transport,
    fc / exact / iterative for the attention, each half the baseline's error."""
    rows = []
    for task in ("block-insertion-cube", "block-insertion-l", "assembling-kits"):
        for module, variants in (("attention", ("ic", "fc")), ("transport", ("cr", "qr"))):
            for variant in variants:
                for method in ("discrete", "exact"):
                    for inference in ("discrete", "iterative"):
                        best = variant in ("fc", "qr") and method == "exact" and inference == "iterative"
                        rows.append(dict(module=module, task=task, demos=10, seed=0, variant=variant, method=method, inference_method=inference, inference=inference, steps=2000, error_mm=2.0 if best else 4.0, error_deg=3.0 if best else 6.0, hit_rate=0.5))
                        rows.append({**rows[-1], "steps": 1000, "error_mm": 9.0, "error_deg": 9.0})
    return pd.DataFrame(rows)


def test_table_one_groups_the_insertions_by_symmetry_as_the_paper_does():
    from p3.sim import task_names
    from p3.tables import task_group

    groups = {t: task_group(t) for t in task_names()}
    assert groups == {
        "block-insertion-l": "insertion, no symmetry", "block-insertion-t": "insertion, no symmetry",
        "block-insertion-cuboid": "insertion, 2 symmetries", "block-insertion-long-cuboid": "insertion, 2 symmetries",
        "block-insertion-double-l": "insertion, 2 symmetries", "block-insertion-cube": "insertion, 4 symmetries",
        "block-insertion-cross": "insertion, 4 symmetries", "assembling-kits": "kits", "assembling-kits-unseen": "kits",
    }


def test_table_one_compares_the_baseline_with_the_best_configuration():
    from p3.tables import table_one, to_latex, to_markdown

    rows = table_one(table_frame())
    groups = ["insertion, no symmetry", "insertion, 4 symmetries", "kits"]  # the L's, the cube's, in the paper's order
    assert [(r["group"], r["module"]) for r in rows] == [(g, m) for g in groups for m in ("attention", "transport")]
    for r in rows:
        assert r["steps"] == 2000  # the last snapshot
        assert r["baseline_mm"] == 4.0 and r["best_mm"] == 2.0 and r["improvement_mm"] == pytest.approx(50.0)
        assert r["best"].startswith(("fc / exact / iterative", "qr / exact / iterative"))
    md = to_markdown(rows)
    assert "| insertion, 4 symmetries | transport | 4.00 | **2.00** | +50% |" in md
    tex = to_latex(rows)
    assert "\\textbf{2.00}" in tex and tex.startswith("\\begin{tabular}") and "50\\%" in tex


def test_the_tables_cli_writes_markdown_and_latex(tmp_path, capsys):
    csv = tmp_path / "results.csv"
    table_frame().to_csv(csv, index=False)
    assert main(["tables", str(csv), "--markdown", str(tmp_path / "t.md"), "--latex", str(tmp_path / "t.tex")]) == 0
    md = (tmp_path / "t.md").read_text()
    assert md.startswith("Table I") and md.count("| insertion, no symmetry |") == 2 and md.count("| insertion, 4 symmetries |") == 2 and md.count("| kits |") == 2
    assert "Table II" not in md  # no combined models in these rows
    assert "\\bottomrule" in (tmp_path / "t.tex").read_text()


def test_table_one_names_a_missing_baseline():
    from p3.tables import table_one

    frame = table_frame()
    with pytest.raises(AnalysisError, match="no baseline rows"):
        table_one(frame[frame["variant"] != "cr"])


def test_table_two_compares_the_combined_models_per_task_and_demonstrations():
    from p3.tables import table_two, two_to_markdown

    rows = []
    for task in ("block-insertion-cube", "block-insertion-l"):
        for demos in (1, 10):
            rows.append(dict(module="combined", task=task, demos=demos, seed=0, variant="ic-cr", method="discrete", inference_method="discrete", inference="discrete", steps=2000, error_mm=3.0, error_deg=9.0))
            for k, v in enumerate(("ic-cr", "fc-cr", "ic-qr", "fc-qr")):
                rows.append(dict(module="combined", task=task, demos=demos, seed=0, variant=v, method="exact", inference_method="iterative", inference="iterative", steps=2000, error_mm=2.0, error_deg=5.0 - k))
    table = table_two(pd.DataFrame(rows))
    assert [(r["task"], r["demos"]) for r in table] == [("block-insertion-cube", 1), ("block-insertion-cube", 10), ("block-insertion-l", 1), ("block-insertion-l", 10)]
    assert table[0]["baseline"] == (3.0, 9.0) and table[0]["fc-qr"] == (2.0, 2.0)
    md = two_to_markdown(table)
    assert "| **2.00** / **2.00** |" in md and "| 3.00 / 9.00 |" in md  # fc-qr wins both; the baseline neither
    with pytest.raises(AnalysisError, match="no combined models"):
        table_two(pd.DataFrame(rows[:0], columns=["module"]))


def test_conditions_are_ranked_but_never_dropped():
    frame = planted()
    frame.loc[frame["task"] == "block-insertion-l", "error_deg"] += 50.0  # the L is much harder
    result = analyze(frame, "transport_deg", log=lambda *_: None)
    assert result["importance"][0]["feature"] == "task"
    assert "task" not in [s["feature"] for s in result["selection"]] and "task" not in result["selected"]
    assert result["selection"][0] == {"feature": "variant", "dropped": "cr"}
    # The L's 50 degrees do not hide exact training's 2 (nor the steps' planted 0.5): the choices are
    # ranked on what the task leaves.
    assert result["selected"] == {"variant": "qr", "method": "exact", "steps": 2000}


def test_table_one_chooses_on_validation_and_reports_on_test():
    # On the validation episodes qr / exact / discrete looks best; on the test episodes it is no better
    # than the baseline. The table must name it and report its test errors: choosing on the test rows
    # (qr / exact / iterative there) would flatter the improvement.
    from p3.tables import table_one, to_markdown

    test = table_frame().assign(split="test")
    validation = test.copy().assign(split="validation")
    pick = (validation["variant"] == "qr") & (validation["method"] == "exact") & (validation["inference"] == "discrete")
    validation.loc[pick, "error_deg"] = 0.5
    validation["error_deg"] += 100.0 * ~pick  # the validation errors are not the reported ones, the baseline's neither
    frame = pd.concat([test, validation], ignore_index=True)
    rows = table_one(frame)
    transport = [r for r in rows if r["module"] == "transport"]
    for r in transport:
        assert r["best"] == "qr / exact / discrete"
        assert r["best_deg"] == 6.0 and r["improvement_deg"] == pytest.approx(0.0)  # its test error, the baseline's
    assert "chosen on the validation episodes" in to_markdown(rows)
    # A store without validation rows is chosen on its test rows, and the caption says so.
    assert "biased upwards" in to_markdown(table_one(test))
