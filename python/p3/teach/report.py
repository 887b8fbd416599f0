"""What a teaching session did: the corrections' summary, and the session's model tested in the
simulator on set-ups it was never taught."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from .._validate import int_at_least
from ..config import InferenceConfig
from ..data import generate
from ..evaluation import evaluate, write_results
from ..model import load_checkpoint
from ..training import latest_checkpoint
from .session import TeachError, _settings, read_log


def corrections_summary(log: list[dict]) -> dict:
    """How many proposals the operator corrected and by how much, per demonstration and overall."""

    def stats(entries: list[dict]) -> dict:
        fixed = [e for e in entries if not e["accepted"]]
        return {
            "proposals": len(entries),
            "corrected": len(fixed),
            "mean_mm": float(np.mean([e["mm"] for e in fixed])) if fixed else 0.0,
            "mean_deg": float(np.mean([e["deg"] for e in fixed])) if fixed else 0.0,
        }

    per_demo = []
    for d in log:
        row = {"demo": d["demo"], "seed": d["seed"], "stored": d["stored"], "seconds": d["seconds"]}
        for kind in ("pick", "place"):
            row[kind] = stats([s[kind] for s in d["steps"] if s[kind] is not None])
        per_demo.append(row)
    total = {kind: stats([s[kind] for d in log for s in d["steps"] if s[kind] is not None]) for kind in ("pick", "place")}
    return {"demonstrations": len(log), "per_demo": per_demo, **total}


def format_corrections(summary: dict) -> str:
    """The corrections as a Markdown table, one row per demonstration."""
    lines = [
        "| demo | stored steps | pick corrected | pick mm | pick deg | place corrected | place mm | place deg |",
        "|---|---|---|---|---|---|---|---|",
    ]

    def cells(s: dict) -> str:
        return f"{s['corrected']}/{s['proposals']} | {s['mean_mm']:.2f} | {s['mean_deg']:.2f}"

    for row in summary["per_demo"]:
        lines.append(f"| {row['demo'] + 1} | {row['stored']} | {cells(row['pick'])} | {cells(row['place'])} |")
    lines.append(f"| all | {sum(r['stored'] for r in summary['per_demo'])} | {cells(summary['pick'])} | {cells(summary['place'])} |")
    return "\n".join(lines)


def evaluate_teaching(out: str | os.PathLike, episodes: int = 20, inference: InferenceConfig | None = None, render: str | None = None, progress: bool = True) -> dict:
    """Evaluates a teaching session's newest model on `episodes` test set-ups in the simulator (odd
    seeds, never taught) and writes `eval.json`/`eval.csv` with the corrections' summary. Returns the
    evaluation with `corrections` added."""
    out = Path(out)
    int_at_least(episodes, "episodes", 1)
    settings = _settings(out)
    last = latest_checkpoint(out / "model")
    if last is None:
        raise TeachError(f"{out}: nothing trained yet")
    model, ckpt = load_checkpoint(last)
    if inference is None:
        inference = InferenceConfig.from_dict(settings["inference"])
    if render is None:
        render = json.loads((out / "samples" / "metadata.json").read_text()).get("render", "cameras")
    from ..sim import task_names

    if settings["task"] not in task_names():
        raise TeachError(
            f"{out}: the test set-ups are played in the simulator, which has no task {settings['task']!r}; "
            "evaluate the model on held-out recordings instead (p3 eval --data RECORDINGS)"
        )
    test = generate(settings["task"], episodes, "test", out / f"test-{episodes}", render=render, progress=False)
    result = evaluate(model, test, inference, progress=progress)
    result["checkpoint"] = {"path": str(last), "step": int(ckpt["step"])}
    result["corrections"] = corrections_summary(read_log(out))
    write_results(result, out / "eval")
    return result
