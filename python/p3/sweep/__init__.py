"""The paper's experiment as data: a grid of module trainings (a TOML file), run on a local process pool
(or as Ray tasks), each module snapshot evaluated with every inference setting, one row per (snapshot,
inference setting) in an SQLite results store that pandas reads directly.

A unit of work is one module's training with its snapshots, as in the paper, where attention and
transport are trained and evaluated independently: (task, demonstrations, seed, module, variant,
training method). Demonstrations are generated once per task and shared: a unit with n demonstrations
trains on the first n episodes of the task's training set.

    p3 sweep examples/grids/tiny.toml --out runs/sweep-tiny            # resumable
    p3 sweep examples/grids/cpu.toml --dry-run                         # units and estimated compute

- `grid`: the grid file's keys and the units they make;
- `store`: the SQLite results store;
- `runner`: one unit's training and evaluation, and the sweep;
- `executors`: the local process pool and Ray;
- `estimate`: the compute a grid needs.
"""

from .estimate import estimate
from .grid import COMBINED, COMBINED_INFERENCE, KEYS, PAPER_INFERENCE, TRAIN_KEYS, Grid, GridError, Unit, load_grid
from .runner import prepare_data, run_sweep, run_unit
from .store import SCHEMA, SPLITS, read_results

__all__ = [
    "COMBINED",
    "COMBINED_INFERENCE",
    "KEYS",
    "PAPER_INFERENCE",
    "SCHEMA",
    "SPLITS",
    "TRAIN_KEYS",
    "Grid",
    "GridError",
    "Unit",
    "estimate",
    "load_grid",
    "prepare_data",
    "read_results",
    "run_sweep",
    "run_unit",
]
