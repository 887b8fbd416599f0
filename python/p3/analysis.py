"""The paper's analysis of a sweep: a random-forest regressor from the hyperparameters to one metric, the
hyperparameters ranked by GINI (impurity) and permutation importance, and the iterative selection that
filters out the worst value of the most influential hyperparameter until one configuration remains or
no hyperparameter matters.

    p3 analyze runs/sweep-cpu --metric transport_deg --json analysis.json --plots plots/
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._core import P3Error
from .files import atomic_write

__all__ = ["AnalysisError", "METRICS", "analyze", "load_table"]

# Metric name -> (module whose rows it reads, column, whether lower is better).
METRICS = {
    "attention_mm": ("attention", "error_mm", True),
    "attention_deg": ("attention", "error_deg", True),
    "attention_hit_rate": ("attention", "hit_rate", False),
    "transport_mm": ("transport", "error_mm", True),
    "transport_deg": ("transport", "error_deg", True),
    "transport_hit_rate": ("transport", "hit_rate", False),
}
# Hyperparameters the analysis may use; those with a single value in the rows are left out.
FEATURES = ("task", "demos", "seed", "variant", "method", "steps", "inference", "place_anchor")
NUMERIC = ("demos", "seed", "steps")
# Conditions, not choices: they explain part of the metric (and so are ranked), but the selection never
# drops one of their values (a task or a number of demonstrations is given, not chosen).
CONDITIONS = ("task", "demos", "seed")
# The stopping rule: the hyperparameters matter while a forest predicts the metric from them out of
# sample (cross-validated R^2 at least MIN_CV_R2), and the most influential choice while shuffling it
# costs at least MIN_IMPORTANCE of the out-of-fold R^2 of what the conditions leave unexplained (1% of
# that variance).
MIN_CV_R2 = 0.2
MIN_IMPORTANCE = 0.01
MIN_ROWS = 8


class AnalysisError(P3Error):
    """A results table that cannot be analysed as asked (missing columns, unknown metric or feature)."""


def load_table(path: str | os.PathLike):
    """A sweep's results as a DataFrame: a sweep directory, its `results.sqlite`, or a CSV with the
    same columns."""
    import pandas as pd

    from .sweep import read_results

    path = Path(path)
    if path.suffix.lower() == ".csv":
        try:
            return pd.read_csv(path)
        except (OSError, ValueError) as e:
            raise AnalysisError(f"{path}: unreadable CSV ({e})") from None
    return read_results(path)


@dataclass
class _Encoded:
    x: np.ndarray
    groups: dict[str, list[int]]  # feature -> its columns in x


def _encode(frame, features: list[str]) -> _Encoded:
    """Numeric hyperparameters as one column each (log scale for counts); categorical ones one-hot, so
    that the forest does not read an order into names."""
    cols, groups = [], {}
    for f in features:
        start = len(cols)
        if f in NUMERIC:
            cols.append(np.log1p(frame[f].to_numpy(dtype=float)))
        else:
            for value in sorted(frame[f].astype(str).unique()):
                cols.append((frame[f].astype(str) == value).to_numpy(dtype=float))
        groups[f] = list(range(start, len(cols)))
    return _Encoded(np.stack(cols, axis=1), groups)


def _importances(frame, features: list[str], y: np.ndarray, seed: int, repeats: int = 5) -> list[dict]:
    """GINI importance (of a forest fitted on every row) and held-out permutation importance per
    hyperparameter, most important first (by permutation). Held out: each row is predicted by a forest
    fitted on the other folds (5-fold), and a hyperparameter's importance is how much the R^2 of those
    out-of-fold predictions drops when its columns (its one-hot columns together) are shuffled among
    the rows of each fold before predicting; the mean over `repeats` shuffles, at most that R^2 itself.
    Where the out-of-fold predictions explain nothing (R^2 <= 0), every importance is 0: such forests
    rely on noise. (On the
    rows a forest was fitted on, shuffling anything costs R^2, since the forest has memorised them.)"""
    from sklearn.ensemble import RandomForestRegressor
    from sklearn.metrics import r2_score
    from sklearn.model_selection import KFold

    enc = _encode(frame, features)
    rng = np.random.default_rng(seed)
    folds = list(KFold(n_splits=min(5, len(y) // 2), shuffle=True, random_state=seed).split(enc.x))
    forests = [RandomForestRegressor(n_estimators=100, min_samples_leaf=2, random_state=seed, n_jobs=1).fit(enc.x[fit], y[fit]) for fit, _ in folds]

    def out_of_fold(shuffled: list[int] | None) -> np.ndarray:
        pred = np.empty_like(y)
        for forest, (_, held) in zip(forests, folds):
            x = enc.x[held].copy()
            if shuffled is not None:
                x[:, shuffled] = x[rng.permutation(len(held))][:, shuffled]
            pred[held] = forest.predict(x)
        return pred

    base = r2_score(y, out_of_fold(None))
    # No hyperparameter explains more than the forest does out of fold (shuffling can make the
    # predictions worse than the mean's, which a weak forest's R^2 drop would otherwise count).
    permutation = {f: float(min(base, np.mean([base - r2_score(y, out_of_fold(enc.groups[f])) for _ in range(repeats)]))) if base > 0 else 0.0 for f in features}
    whole = RandomForestRegressor(n_estimators=200, random_state=seed, n_jobs=1).fit(enc.x, y)
    out = [{"feature": f, "gini": float(whole.feature_importances_[enc.groups[f]].sum()), "permutation": permutation[f]} for f in features]
    return sorted(out, key=lambda r: -r["permutation"])


def _cv_r2(frame, features: list[str], y: np.ndarray, seed: int) -> float:
    """Cross-validated R^2 of a forest on these rows: how much of the metric the hyperparameters
    explain for rows the forest has not seen."""
    from sklearn.ensemble import RandomForestRegressor
    from sklearn.model_selection import KFold, cross_val_score

    x = _encode(frame, features).x
    folds = KFold(n_splits=min(5, len(y) // 2), shuffle=True, random_state=seed)
    forest = RandomForestRegressor(n_estimators=100, random_state=seed, n_jobs=1)
    return float(np.mean(cross_val_score(forest, x, y, cv=folds, scoring="r2")))


def analyze(frame, metric: str, features: list[str] | None = None, seed: int = 0, log=print) -> dict:
    """Importance of each hyperparameter for `metric` and the paper's iterative selection; returns
    `{"metric", "importance", "selection", "selected", "undecided", "stopped", "nothing_selected_because"}`
    and logs every step through `log`. `selected` holds the hyperparameters the selection narrowed to
    one value; it is empty, with the reason in `nothing_selected_because`, when the stopping rule fires
    before anything is dropped. Rows of a `split` column's validation episodes are analysed where the
    table has them (choices are made there; `p3 tables` reports on the test episodes)."""
    if metric not in METRICS:
        raise AnalysisError(f"unknown metric {metric!r}; known: {', '.join(METRICS)}")
    module, column, lower_better = METRICS[metric]
    missing = {"module", column} - set(frame.columns)
    if missing:
        raise AnalysisError(f"the table lacks column(s) {sorted(missing)}")
    rows = frame[frame["module"] == module].copy()
    if "split" in rows.columns and rows["split"].nunique() > 1:
        rows = rows[rows["split"] == ("validation" if (rows["split"] == "validation").any() else "test")]
    if len(rows) < MIN_ROWS:
        raise AnalysisError(f"{metric}: {len(rows)} {module} rows; the analysis needs at least {MIN_ROWS}")
    asked = features if features is not None else [f for f in FEATURES if f in rows.columns]
    unknown = [f for f in asked if f not in rows.columns]
    if unknown:
        raise AnalysisError(f"unknown feature(s) {unknown}; the table has {sorted(rows.columns)}")
    varying = [f for f in asked if rows[f].nunique() > 1]
    if not varying:
        raise AnalysisError(f"none of {asked} takes more than one value in the {module} rows")
    log(f"{metric}: {len(rows)} {module} rows, features {', '.join(varying)} ({'lower' if lower_better else 'higher'} is better)")
    importance = _importances(rows, varying, rows[column].to_numpy(dtype=float), seed)
    for r in importance:
        log(f"  {r['feature']:<10} permutation {r['permutation']:.3f}  gini {r['gini']:.3f}")
    log(
        f"selection (conditions {', '.join(c for c in CONDITIONS if c in varying)} are ranked, never dropped): "
        f"drop the worst value of the most influential hyperparameter while the hyperparameters predict the metric "
        f"(cross-validated R^2 at least {MIN_CV_R2}), its permutation importance is at least {MIN_IMPORTANCE} and {MIN_ROWS} rows remain"
    )
    selection = []
    current = rows
    stop = ""
    while True:
        live = [f for f in varying if current[f].nunique() > 1]
        if not live or len(current) < MIN_ROWS:
            stop = "one configuration remains" if not live else "too few rows remain"
            log(f"  stop: {stop}")
            break
        y = current[column].to_numpy(dtype=float)
        r2 = _cv_r2(current, live, y, seed)
        if r2 < MIN_CV_R2:
            stop = f"no hyperparameter matters (cross-validated R^2 {r2:.2f} over {', '.join(live)}, below {MIN_CV_R2})"
            log(f"  stop: {stop}")
            break
        choices = [f for f in live if f not in CONDITIONS]
        if not choices:
            stop = f"only conditions ({', '.join(live)}) still vary"
            log(f"  stop: {stop}")
            break
        # The choices are ranked on what the conditions leave: a hard task must not hide a real effect
        # of a choice under the threshold (a share of the variance the task explains).
        conditions = [f for f in live if f in CONDITIONS]
        left = y - current.groupby(conditions)[column].transform("mean").to_numpy(dtype=float) if conditions else y
        ranked = _importances(current, choices, left, seed)
        top = ranked[0]
        if top["permutation"] < MIN_IMPORTANCE:
            stop = f"no hyperparameter matters (the largest held-out permutation importance is {top['permutation']:.3f}, {top['feature']}, below {MIN_IMPORTANCE})"
            log(f"  stop: {stop}")
            break
        means = current.groupby(current[top["feature"]])[column].mean()
        worst = means.idxmax() if lower_better else means.idxmin()
        selection.append({"feature": top["feature"], "dropped": _plain(worst)})
        log(f"  {top['feature']} matters most ({top['permutation']:.3f}): drop {top['feature']} = {_plain(worst)!r} (mean {means[worst]:.3f}); {len(current) - int((current[top['feature']] == worst).sum())} rows remain")
        current = current[current[top["feature"]] != worst]
    # Selected: the hyperparameters the selection narrowed to one value. Those still varying showed no
    # effect: none of their values is chosen over another (picking the lowest mean would pick noise).
    choices = [f for f in varying if f not in CONDITIONS]
    selected = {f: _plain(current[f].iloc[0]) for f in choices if selection and current[f].nunique() == 1}
    undecided = [f for f in choices if f not in selected]
    reason = stop if not selection else None
    if reason:
        log(f"selected: nothing ({reason})")
    else:
        log(f"selected: {selected}" + (f"; no effect found for {', '.join(undecided)}" if undecided else ""))
    return {"metric": metric, "importance": importance, "selection": selection, "selected": selected, "undecided": undecided, "stopped": stop, "nothing_selected_because": reason}


def _plain(value):
    """numpy scalars as Python values, for JSON."""
    return value.item() if hasattr(value, "item") else value


def write_json(result: dict, path: str | os.PathLike) -> Path:
    return atomic_write(Path(path), lambda p: p.write_text(json.dumps(result, indent=2)))


def plot(frame, result: dict, out: str | os.PathLike) -> list[Path]:
    """Two PNGs: the importances, and the metric against training steps per variant and method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    metric = result["metric"]
    module, column, _ = METRICS[metric]
    paths = []
    imp = result["importance"]
    fig, ax = plt.subplots(figsize=(6, 0.5 + 0.45 * len(imp)))
    names = [r["feature"] for r in imp][::-1]
    ax.barh(np.arange(len(names)) - 0.2, [r["permutation"] for r in imp][::-1], 0.4, label="permutation (R^2 drop)")
    ax.barh(np.arange(len(names)) + 0.2, [r["gini"] for r in imp][::-1], 0.4, label="GINI")
    ax.set_yticks(np.arange(len(names)), names)
    ax.set_title(f"Hyperparameter importance for {metric}")
    ax.legend(loc="lower right")
    fig.tight_layout()
    paths.append(atomic_write(out / f"importance-{metric}.png", lambda p: fig.savefig(p, format="png", dpi=120)))
    plt.close(fig)
    rows = frame[frame["module"] == module]
    fig, ax = plt.subplots(figsize=(6, 4))
    for (variant, method), g in rows.groupby(["variant", "method"]):
        curve = g.groupby("steps")[column].mean()
        ax.plot(curve.index, curve.values, marker="o", label=f"{variant} {method}")
    ax.set_xlabel("training steps")
    ax.set_ylabel(metric)
    ax.set_title(f"{metric} against steps (mean over the other hyperparameters)")
    ax.legend()
    fig.tight_layout()
    paths.append(atomic_write(out / f"steps-{metric}.png", lambda p: fig.savefig(p, format="png", dpi=120)))
    plt.close(fig)
    return paths
