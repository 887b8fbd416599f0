"""The paper's Tables I and II from a sweep's results, as Markdown and LaTeX.

Table I: per task group (the insertions by their block's rotational symmetry, as the paper groups
them, and the kits) and module, the baseline's errors against the best configuration's, with the
improvement in percent (the better entry of each pair in bold, as the paper marks it). Table II: the
execution errors of the combined models per task and number of demonstrations: the baseline (ic-cr,
discrete training and inference) and ic-cr, fc-cr, ic-qr, fc-qr with exact training and iterative
inference (the lowest translation and the lowest rotation of a row in bold).

The baseline is Transporter Networks as the paper runs it: discrete training and discrete inference, the
input-crop attention (`ic`) and the crop-rotated transport (`cr`), its place read as the gripper's (the
sweep gives the baseline units the pick anchor). The best configuration of a module is the (variant,
training method, inference setting) with the lowest mean rotation error over the group's tasks on the
validation episodes (held-out training-stream seeds), every row at the largest snapshot of the sweep;
both it and the baseline are then reported on the test episodes, so that the choice does not flatter
the improvement. Means run over tasks, demonstration counts and seeds alike.

    p3 tables runs/sweep-cpu --markdown table1.md --latex table1.tex
"""

from __future__ import annotations

import os
from pathlib import Path

from .analysis import AnalysisError
from .files import atomic_write

__all__ = ["table_one", "table_two", "to_latex", "to_markdown", "two_to_latex", "two_to_markdown"]

BASELINE = {"attention": "ic", "transport": "cr"}


# The paper's Table I groups the insertion tasks by their block's rotational symmetry, the kits apart.
GROUPS = ("insertion, no symmetry", "insertion, 2 symmetries", "insertion, 4 symmetries", "kits")


def task_group(task: str) -> str:
    """The task's group in Table I: the kits, or the insertions by the order of their block's symmetry
    (the L and the T have none; the cuboids and the double L two; the cube and the cross four)."""
    from . import shapes

    if task.startswith("assembling-kits"):
        return "kits"
    order = shapes.get(task.removeprefix("block-insertion-")).symmetry_order
    return GROUPS[{1: 0, 2: 1, 4: 2}[order]]


def _splits(frame) -> tuple[object, object, str]:
    """The rows to choose on and the rows to report, and a caption saying which they are. A store
    written before validation splits has test rows only: it is chosen on them, and the caption says so."""
    split = frame["split"] if "split" in frame.columns else None
    if split is None or not (split == "validation").any():
        test = frame if split is None else frame[split == "test"]
        return test, test, "best configuration chosen on the test episodes it reports (no validation rows): the improvement is biased upwards"
    validation, test = frame[split == "validation"], frame[split == "test"]
    if test.empty:
        raise AnalysisError("validation rows but no test rows in these results")
    return validation, test, "best configuration chosen on the validation episodes (held-out training-stream seeds), errors reported on the test episodes (odd seeds)"


def table_one(frame) -> list[dict]:
    """One row per (task group, module): baseline and best errors (mm, degrees) on the test episodes,
    improvement (%), the best configuration chosen on the validation episodes (`_splits`); each row
    has a `caption` saying where it chose."""
    needed = {"module", "task", "variant", "method", "inference_method", "inference", "steps", "error_mm", "error_deg"}
    missing = needed - set(frame.columns)
    if missing:
        raise AnalysisError(f"the table lacks column(s) {sorted(missing)}")
    modules = frame[frame["module"].isin(tuple(BASELINE))]
    last = modules[modules["steps"] == modules["steps"].max()].copy()
    last["group"] = last["task"].map(task_group)
    choose, report, caption = _splits(last)
    config = ["variant", "method", "inference"]
    out = []
    for (group, module), rows in sorted(report.groupby(["group", "module"]), key=lambda kv: (GROUPS.index(kv[0][0]), kv[0][1])):
        base = rows[(rows["variant"] == BASELINE[module]) & (rows["method"] == "discrete") & (rows["inference_method"] == "discrete")]
        if base.empty:
            raise AnalysisError(f"{group} {module}: no baseline rows ({BASELINE[module]}, discrete training, discrete inference)")
        candidates = choose[(choose["group"] == group) & (choose["module"] == module)]
        best_key = candidates.groupby(config)["error_deg"].mean().idxmin()
        best = rows.set_index(config).loc[[best_key]][["error_mm", "error_deg"]].mean()
        b_mm, b_deg = float(base["error_mm"].mean()), float(base["error_deg"].mean())
        out.append(
            {
                "group": group,
                "module": module,
                "baseline_mm": b_mm,
                "baseline_deg": b_deg,
                "best": " / ".join(str(k) for k in best_key),
                "best_mm": float(best["error_mm"]),
                "best_deg": float(best["error_deg"]),
                "improvement_mm": 100.0 * (b_mm - float(best["error_mm"])) / b_mm if b_mm else 0.0,
                "improvement_deg": 100.0 * (b_deg - float(best["error_deg"])) / b_deg if b_deg else 0.0,
                "steps": int(rows["steps"].iloc[0]),
                "caption": f"{caption}; {len(rows['seed'].unique())} seed(s), step {int(rows['steps'].iloc[0])}",
            }
        )
    return out


def _pair(a: float, b: float, bold) -> tuple[str, str]:
    """The two entries, the smaller one marked."""
    sa, sb = f"{a:.2f}", f"{b:.2f}"
    return (bold(sa), sb) if a < b else (sa, bold(sb)) if b < a else (sa, sb)


def to_markdown(rows: list[dict]) -> str:
    lines = [
        "| task group | module | baseline mm | best mm | improvement | baseline deg | best deg | improvement | best configuration |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    bold = lambda s: f"**{s}**"  # noqa: E731
    for r in rows:
        bm, om = _pair(r["baseline_mm"], r["best_mm"], bold)
        bd, od = _pair(r["baseline_deg"], r["best_deg"], bold)
        lines.append(f"| {r['group']} | {r['module']} | {bm} | {om} | {r['improvement_mm']:+.0f}% | {bd} | {od} | {r['improvement_deg']:+.0f}% | {r['best']} |")
    captions = sorted({r["caption"] for r in rows})
    return "\n".join(lines) + "\n" + "".join(f"\n{c}.\n" for c in captions)


def to_latex(rows: list[dict]) -> str:
    bold = lambda s: f"\\textbf{{{s}}}"  # noqa: E731
    lines = [
        "\\begin{tabular}{llrrrrrr}",
        "\\toprule",
        "Task group & Module & \\multicolumn{3}{c}{Translation (mm)} & \\multicolumn{3}{c}{Rotation (deg)} \\\\",
        " & & Baseline & Best & Impr. & Baseline & Best & Impr. \\\\",
        "\\midrule",
    ]
    for r in rows:
        bm, om = _pair(r["baseline_mm"], r["best_mm"], bold)
        bd, od = _pair(r["baseline_deg"], r["best_deg"], bold)
        lines.append(f"{r['group']} & {r['module']} & {bm} & {om} & {r['improvement_mm']:+.0f}\\% & {bd} & {od} & {r['improvement_deg']:+.0f}\\% \\\\")
    lines += ["\\bottomrule", "\\end{tabular}"] + [f"% {c}." for c in sorted({r["caption"] for r in rows})]
    return "\n".join(lines) + "\n"


def write(text: str, path: str | os.PathLike) -> Path:
    return atomic_write(Path(path), lambda p: p.write_text(text))


TABLE_TWO = ("ic-cr", "fc-cr", "ic-qr", "fc-qr")


def table_two(frame) -> list[dict]:
    """One row per (task, demonstrations): execution mm and degrees (means over seeds, last snapshot)
    of the baseline and of each combined variant present."""
    rows = frame[frame["module"] == "combined"]
    if "split" in rows.columns:
        rows = rows[rows["split"] == "test"]  # nothing is chosen here: the validation rows are not needed
    if rows.empty:
        raise AnalysisError("no combined models in these results (the grid key 'combined' lists them)")
    last = rows[rows["steps"] == rows["steps"].max()]
    out = []
    for (task, demos), g in last.groupby(["task", "demos"]):
        entry = {"task": task, "demos": int(demos)}
        base = g[(g["variant"] == "ic-cr") & (g["method"] == "discrete") & (g["inference_method"] == "discrete")]
        entry["baseline"] = (float(base["error_mm"].mean()), float(base["error_deg"].mean())) if len(base) else None
        for v in TABLE_TWO:
            ours = g[(g["variant"] == v) & (g["method"] == "exact") & (g["inference_method"] == "iterative")]
            entry[v] = (float(ours["error_mm"].mean()), float(ours["error_deg"].mean())) if len(ours) else None
        out.append(entry)
    return out


def _two_cells(r: dict, bold) -> list[str]:
    """`mm / deg` per model; the lowest translation and the lowest rotation of the row each in bold
    (one model may win one and lose the other)."""
    keys = ("baseline", *TABLE_TWO)
    present = [r[k] for k in keys if r[k] is not None]
    best_mm = min(v[0] for v in present)
    best_deg = min(v[1] for v in present)
    cells = []
    for k in keys:
        v = r[k]
        if v is None:
            cells.append("-")
            continue
        mm = bold(f"{v[0]:.2f}") if v[0] == best_mm else f"{v[0]:.2f}"
        deg = bold(f"{v[1]:.2f}") if v[1] == best_deg else f"{v[1]:.2f}"
        cells.append(f"{mm} / {deg}")
    return cells


def two_to_markdown(rows: list[dict]) -> str:
    head = "| task | demos | baseline | " + " | ".join(TABLE_TWO) + " |"
    lines = [head, "|---|---|" + "---|" * (1 + len(TABLE_TWO)), ]
    for r in rows:
        lines.append(f"| {r['task']} | {r['demos']} | " + " | ".join(_two_cells(r, lambda t: f"**{t}**")) + " |")
    lines.append("")
    lines.append("Execution error, mm / degrees: the object's final pose against its target.")
    return "\n".join(lines) + "\n"


def two_to_latex(rows: list[dict]) -> str:
    lines = [
        "\\begin{tabular}{lr" + "r" * (1 + len(TABLE_TWO)) + "}",
        "\\toprule",
        "Task & Demos & Baseline & " + " & ".join(TABLE_TWO) + " \\\\",
        "\\midrule",
    ]
    for r in rows:
        lines.append(f"{r['task']} & {r['demos']} & " + " & ".join(_two_cells(r, lambda t: f"\\textbf{{{t}}}")) + " \\\\")
    lines += ["\\bottomrule", "\\end{tabular}"]
    return "\n".join(lines) + "\n"
