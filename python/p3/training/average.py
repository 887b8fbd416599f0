"""The check of the weights' moving average: on the training demonstrations, the averaged weights
against the last iterate, and a module's average restarted where it has broken."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from .._core import InvalidParameterError
from ..data import Demonstrations
from ..files import atomic_write
from ..model import Transporter
from .state import TrainingState


AVERAGE_TOLERANCE_MM = 5.0
AVERAGE_TOLERANCE_DEG = 10.0


def average_errors(averaged: Transporter, last: Transporter, demos: Demonstrations, episodes: int | None = None) -> dict[str, dict[str, float]]:
    """The mean errors (mm, degrees) of each module on the training demonstrations themselves, plain
    discrete inference, with the averaged weights and with the last iterate: `{module: {"averaged_mm",
    "averaged_deg", "last_mm", "last_deg"}}`. Episodes from the simulator are replayed along the
    oracle's trajectories (`evaluate_module`); recordings are measured against their recorded poses
    (`evaluate_recorded`)."""
    from ..config import InferenceConfig
    from ..evaluation import evaluate_module, evaluate_recorded  # evaluation imports the simulator; only needed here

    # Replayed in the simulator where it knows the episodes; recordings against their own poses.
    evaluate_steps = evaluate_module if demos.simulated else evaluate_recorded

    result: dict[str, dict[str, float]] = {}
    for module in ("attention", "transport"):
        row = {}
        for name, model in (("averaged", averaged), ("last", last)):
            summary = evaluate_steps(model, demos, module, InferenceConfig.discrete(), episodes)["summary"]
            row[f"{name}_mm"], row[f"{name}_deg"] = summary[f"{module}_mm"], summary[f"{module}_deg"]
        result[module] = row
    return result


def average_broken(errors: dict[str, float]) -> bool:
    """Whether one module's `average_errors` show broken averaged weights."""
    return errors["averaged_mm"] > errors["last_mm"] + AVERAGE_TOLERANCE_MM or errors["averaged_deg"] > errors["last_deg"] + AVERAGE_TOLERANCE_DEG


def check_average(state: TrainingState, demos: Demonstrations, episodes: int | None = None) -> list[dict]:
    """Restarts the average of every trained module whose averaged weights have broken (see
    `AVERAGE_TOLERANCE_MM`): a sudden move of the weights inside the average's window leaves an average
    of weights from both sides that fits neither. Returns one record per module, with `restarted`."""
    if state.averaged is None:
        raise InvalidParameterError("this training state keeps no weight average")
    errors = average_errors(state.averaged, state.model, demos, episodes)
    state.model.attention.train()  # evaluation left the weights in eval mode
    state.model.transport.train()
    records = []
    for module, e in errors.items():
        broken = average_broken(e)
        if broken:
            getattr(state.averaged, module).load_state_dict(getattr(state.model, module).state_dict())
        records.append({"step": state.step, "module": module, **{k: round(v, 4) for k, v in e.items()}, "restarted": broken})
    return records



AVERAGE_CHECKS_FILE = "average-checks.json"


def _record_average_check(out: Path, records: list[dict]) -> None:
    """Appends one step's checks to `average-checks.json` in the run directory and reports every
    restart (always: it changes the model)."""
    path = out / AVERAGE_CHECKS_FILE
    done = [r for r in (json.loads(path.read_text()) if path.exists() else []) if r["step"] != records[0]["step"]]  # a resumed run redoes its step
    atomic_write(path, lambda p: p.write_text(json.dumps(done + records, indent=2)))
    for r in records:
        if r["restarted"]:
            sys.stderr.write(
                f"\nstep {r['step']}: the {r['module']}'s averaged weights broke on the training demonstrations "
                f"({r['averaged_mm']:.1f} mm / {r['averaged_deg']:.1f} deg against the last iterate's {r['last_mm']:.1f} mm / "
                f"{r['last_deg']:.1f} deg); its average restarts from the last iterate\n"
            )

