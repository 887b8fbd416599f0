"""The results store: one SQLite file, a row per (unit, snapshot, inference setting, split), and the
units' statuses; written a unit at a time, read as a pandas DataFrame."""

from __future__ import annotations

import os
import sqlite3
from pathlib import Path

from .._core import P3Error
from .grid import Unit


SCHEMA = """
CREATE TABLE IF NOT EXISTS units (
    unit TEXT PRIMARY KEY, status TEXT NOT NULL, error TEXT, seconds REAL
);
CREATE TABLE IF NOT EXISTS results (
    unit TEXT NOT NULL, task TEXT, demos INTEGER, seed INTEGER, module TEXT, variant TEXT, method TEXT,
    preset TEXT, place_anchor TEXT, steps INTEGER, split TEXT NOT NULL, inference TEXT, inference_method TEXT,
    inference_n INTEGER, inference_iterations INTEGER, inference_scale REAL, inference_config TEXT,
    error_mm REAL, error_deg REAL, hit_rate REAL, success REAL, eval_steps INTEGER,
    PRIMARY KEY (unit, steps, inference, split)
);
"""
# Evaluation splits: `validation` episodes are training-stream seeds no unit trained on (where p3 tables
# chooses), `test` episodes the odd seeds it reports on.
SPLITS = ("validation", "test")


def _connect(path: Path) -> sqlite3.Connection:
    db = sqlite3.connect(path, timeout=60)
    db.executescript(SCHEMA)
    return db


def read_results(path: str | os.PathLike):
    """The results store as a pandas DataFrame (pandas is needed for this, not for sweeps)."""
    import pandas as pd

    path = Path(path)
    if path.is_dir():
        path = path / "results.sqlite"
    if not path.is_file():
        raise P3Error(f"{path}: no results store (run p3 sweep first)")
    with sqlite3.connect(path) as db:
        frame = pd.read_sql_query("SELECT * FROM results ORDER BY unit, steps, inference", db)
    if "split" not in frame.columns:  # a store written before validation splits: every row is a test row
        frame["split"] = "test"
    return frame



def _record(db: sqlite3.Connection, unit: Unit, rows: list[dict], error: str | None, seconds: float) -> None:
    """A unit's rows and status in one transaction: a unit is recorded whole or not at all."""
    with db:
        if error is None:
            cols = list(rows[0]) if rows else []
            for row in rows:
                db.execute(
                    f"INSERT OR REPLACE INTO results ({', '.join(cols)}) VALUES ({', '.join('?' * len(cols))})",
                    [row[c] for c in cols],
                )
        db.execute(
            "INSERT OR REPLACE INTO units (unit, status, error, seconds) VALUES (?, ?, ?, ?)",
            (unit.key, "done" if error is None else "failed", error, seconds),
        )

