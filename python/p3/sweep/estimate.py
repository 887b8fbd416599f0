"""The estimate of a grid's training compute on this machine (`p3 sweep --dry-run`)."""

from __future__ import annotations

import dataclasses
import tempfile
import time
from pathlib import Path

from .grid import Grid, Unit, _model_config


def estimate(grid: Grid, repeats: int = 3) -> list[tuple[Unit, float]]:
    """Seconds each unit would train on this machine: a few steps of each (module, variant, method)
    timed on one generated demonstration, times the unit's steps. Evaluation is not included."""
    import torch

    from ..data import Demonstrations, generate
    from ..training import LabelledSteps, TrainingState, resolve_precision, train_step
    from ..training.precision import channels_last
    from ..model import Transporter

    # The step time depends on the module, variant, method and preset, not on the task (all share the
    # workspace's image size): one task is timed for all.
    per_step: dict[tuple, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        task = grid.tasks[0]
        demos = Demonstrations(generate(task, 1, "train", Path(tmp) / task, render=grid.render, progress=False))
        device = torch.device("cpu")
        precision = resolve_precision(grid.precision, device)
        for u in grid.units():
            key = (u.module, u.variant, u.method)
            if key in per_step:
                continue
            model_cfg, modules = _model_config(grid, u)
            cfg = dataclasses.replace(grid.train_config(u, modules), steps=repeats + 2, snapshots=())
            state = TrainingState.new(Transporter.new(model_cfg), cfg)
            if channels_last(precision, device):
                state.to_channels_last()  # the average too, as training does
            data = LabelledSteps(demos, model_cfg)
            for _ in range(2):  # warm-up: the first steps build the kernels
                train_step(state, data, cfg, device, precision)
            t0 = time.perf_counter()
            for _ in range(repeats):
                train_step(state, data, cfg, device, precision)
            per_step[key] = (time.perf_counter() - t0) / repeats
    steps = max(grid.snapshots)
    return [(u, per_step[(u.module, u.variant, u.method)] * steps) for u in grid.units()]
