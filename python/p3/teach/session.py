"""The teaching directory's files: the settings a resumed session must match, the log of every
proposal and correction, the session's wall time, the background training's status."""

from __future__ import annotations

import json
import os
from pathlib import Path

from .._core import P3Error
from ..config import InferenceConfig, ModelConfig, TrainConfig
from ..files import atomic_write

SETTINGS_FILE = "teach.json"
LOG_FILE = "log.json"
STATUS_FILE = "training.json"
SESSION_FILE = "session.json"
TICK_S = 10.0  # how often the wall time is recorded while the training runs (what a kill can lose)


class TeachError(P3Error):
    """A teaching directory does not match the session's settings, or the background training failed."""



def _write_json(path: Path, value: object) -> None:
    atomic_write(path, lambda p: p.write_text(json.dumps(value, indent=2)))


def _read_json(path: Path, what: str) -> object:
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise TeachError(f"{path}: unreadable {what} ({type(e).__name__}: {e})") from None


def read_log(out: str | os.PathLike) -> list[dict]:
    """The finished demonstrations of a teaching directory, each with its steps' proposals and
    corrections (empty when none is finished)."""
    path = Path(out) / LOG_FILE
    if not path.exists():
        return []
    log = _read_json(path, "teaching log")
    if not isinstance(log, list):
        raise TeachError(f"{path}: not a teaching log")
    return log


def read_session(out: str | os.PathLike) -> dict:
    """`wall_s`: seconds spent teaching and training (over every resumed part), `finished`."""
    path = Path(out) / SESSION_FILE
    value = _read_json(path, "session record") if path.exists() else {"wall_s": 0.0, "finished": False}
    if not isinstance(value, dict):
        raise TeachError(f"{path}: not a session record")
    return value


def training_status(out: str | os.PathLike) -> dict:
    """The background training's progress (`step`, `target`, `samples`, `running`, `s_per_step`) and
    the dataset size, for progress displays."""
    out = Path(out)
    status = {"step": 0, "target": 0, "running": False}
    path = out / STATUS_FILE
    if path.exists():
        try:
            status.update(json.loads(path.read_text()))
        except (OSError, json.JSONDecodeError):
            pass  # being replaced right now: the next read sees it
    samples = out / "samples"
    status["dataset"] = sum(1 for p in samples.glob("episode_*.npz")) if samples.is_dir() else 0
    return status


def _check_settings(out: Path, settings: dict) -> None:
    path = out / SETTINGS_FILE
    if not path.exists():
        _write_json(path, settings)
        return
    old = _read_json(path, "teaching settings")
    if not isinstance(old, dict):
        raise TeachError(f"{path}: not teaching settings")
    # Settings added to the configs since the session began take their defaults.
    for key, config in (("train", TrainConfig), ("model", ModelConfig)):
        if isinstance(old.get(key), dict):
            defaults = json.loads(json.dumps(config().to_dict()))
            old[key] = {**{k: v for k, v in defaults.items() if k in settings[key]}, **old[key]}
    for key in ("task", "model", "train", "steps_per_demo"):
        if old.get(key) != settings[key]:
            raise TeachError(f"{path}: this session was started with {key} {old.get(key)!r}, not {settings[key]!r}: use another directory")
    if old.get("demos") != settings["demos"]:
        _write_json(path, settings)  # more (or fewer) demonstrations: the same session goes on



def _settings(out: Path) -> dict:
    settings = _read_json(out / SETTINGS_FILE, "teaching settings") if (out / SETTINGS_FILE).exists() else None
    if not isinstance(settings, dict):
        raise TeachError(f"{out}: not a teaching directory (no {SETTINGS_FILE})")
    return settings


def session_inference(out: str | os.PathLike) -> InferenceConfig:
    """The inference a teaching session proposes with (its `teach.json`)."""
    return InferenceConfig.from_dict(_settings(Path(out))["inference"])


