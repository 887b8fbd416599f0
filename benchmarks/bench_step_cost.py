"""What a training step costs and what makes it cheaper, side by side in one run: the FFT correlation
of the transport (today's against the one before it, which multiplied by the conjugate query spectra),
forward and backward at the `cpu` preset's shapes; the latency of one action (`p3.Policy.act`) with
each; then the whole ic-qr exact step (`p3.training.train_step`, the `p3` recipe's settings) today
and with each earlier choice (the conjugate correlation, out-of-place blocks, 1x1 convolutions of
stride 2, NCHW in fp32), with the C4 backbone and with fewer place negatives; in bf16 where the CPU
has it and in fp32.

    python benchmarks/bench_step_cost.py              # both precisions, 2 threads
    python benchmarks/bench_step_cost.py --threads 1 --precisions fp32
    python benchmarks/bench_step_cost.py --batches 1,2,4,8 --recipe p3-fast   # cost per sample by batch size
"""

from __future__ import annotations

import argparse
import time
from contextlib import contextmanager

import torch
from _common import machine
from torch.nn import functional as F

from p3 import recipes
from p3.data import Demonstrations, generate
from p3.model import Transporter
from p3.networks import transport as transport_module
from p3.networks.backbone import Bottleneck, ResNet43
from p3.training import LabelledSteps, TrainingState, bf16_supported, train_step
from p3.training import loop as loop_module


def conjugate_correlate(keys: torch.Tensor, queries: torch.Tensor, h: int, w: int) -> torch.Tensor:
    """The correlation as p3 computed it before: the key spectra times the conjugate query spectra,
    summed over channels in one (B, R, K, ...) product."""
    hp, wp = keys.shape[-2:]
    fk = torch.fft.rfft2(keys, s=(hp, wp))
    fq = torch.fft.rfft2(queries, s=(hp, wp))
    return torch.fft.irfft2((fk[:, None] * fq.conj()).sum(dim=2), s=(hp, wp))[..., :h, :w]


def block_forward(inplace: bool, strided: bool):
    """The bottleneck block as p3 computed it before: with `inplace` False every ReLU and the residual
    sum out of place; with `strided` the 1x1 convolutions of stride 2 on the whole input in place of
    stride-1 ones on its subsampled pixels (the same weights)."""

    def conv(module, x: torch.Tensor, stride: int) -> torch.Tensor:
        return F.conv2d(x, module.weight, module.bias, stride) if strided else module(x)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        s = self.stride
        if s != 1 and not strided:
            x = x[..., ::s, ::s]
        s = s if strided else 1
        shortcut = x if isinstance(self.shortcut, torch.nn.Identity) else conv(self.shortcut, x, s)
        y = F.relu(conv(self.conv1, x, s), inplace=inplace)
        y = F.relu(self.conv2(y), inplace=inplace)
        y = self.conv3(y).add_(shortcut) if inplace else self.conv3(y) + shortcut
        return F.relu(y, inplace=inplace) if self.final_relu else y

    return forward


@contextmanager
def blocks(forward):
    today = Bottleneck.forward
    Bottleneck.forward = forward
    try:
        yield
    finally:
        Bottleneck.forward = today


@contextmanager
def correlation(fn):
    today = transport_module._fft_correlate
    transport_module._fft_correlate = fn
    try:
        yield
    finally:
        transport_module._fft_correlate = today


def median_time(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return sorted(times)[len(times) // 2]


def correlation_rows(repeats: int) -> list[tuple[str, float]]:
    torch.manual_seed(0)
    keys = torch.randn(1, 3, 384, 224, requires_grad=True)
    queries = torch.randn(1, 36, 3, 65, 65, requires_grad=True)
    grad = torch.randn(1, 36, 320, 160)
    rows = []
    for name, fn in (("conjugate product (before)", conjugate_correlate), ("flipped query, summed per channel (today)", transport_module._fft_correlate)):
        rows.append((name, median_time(lambda: fn(keys, queries, 320, 160).backward(grad), repeats)))
    return rows


@contextmanager
def nhwc(on: bool | None):
    """Training's choice of NHWC weights and inputs (None), or forced on or off."""
    today = loop_module.channels_last
    if on is not None:
        loop_module.channels_last = lambda precision, device: on
    try:
        yield
    finally:
        loop_module.channels_last = today


def step_rows(data_root: str, precision: str, repeats: int, recipe_name: str = "p3", layouts: bool = False, batches: list[int] | None = None) -> list[tuple[str, float]]:
    recipe = recipes.get(recipe_name)
    demos = Demonstrations(data_root)
    rows = []
    # name, model settings, training settings, correlation, block forward, NHWC (None: as training does)
    variants = [
        ("today's step", {}, {}, None, None, None),
        ("the conjugate correlation (before)", {}, {}, conjugate_correlate, None, None),
        ("out-of-place ReLUs and sums (before)", {}, {}, None, block_forward(inplace=False, strided=False), None),
        ("stride-2 1x1 convolutions (before)", {}, {}, None, block_forward(inplace=True, strided=True), None),
        ("C4 backbone", {"backbone": "c4"}, {}, None, None, None),
        # Twice the fields: the plain network's weight count (a C4 field of four channels shares one
        # kernel), four times its convolutions' work.
        ("C4 backbone, twice the fields", {"backbone": "c4", "width": 2 * recipe.model_config().width}, {}, None, None, None),
        ("11 place negatives (of 35)", {}, {"place_negatives": 11}, None, None, None),
    ]
    if precision == "fp32":  # bf16 always trained NHWC; fp32 on a CPU did not before
        variants += [
            ("NCHW weights and inputs (before)", {}, {}, None, None, False),
            ("NCHW and stride-2 1x1 convolutions (before)", {}, {}, None, block_forward(inplace=True, strided=True), False),
            ("all four as before", {}, {}, conjugate_correlate, block_forward(inplace=False, strided=True), False),
        ]
    else:
        variants.append(("all three as before", {}, {}, conjugate_correlate, block_forward(inplace=False, strided=True), None))
    if batches:  # today's step at each batch size only (the step's samples share one correlation call)
        variants = [(f"batch {b}", {}, {"batch_size": b}, None, None, None) for b in batches]
    if layouts:  # today's step against the memory layouts and strides only
        variants = [v for v in variants if v[0] == "today's step" or "stride-2" in v[0] and "all" not in v[0] or v[0].startswith("NCHW")]
    steps = []
    for name, model_over, train_over, corr, forward, layout in variants:
        model_cfg = recipe.model_config(**model_over)
        train_cfg = recipe.train_config(**train_over)
        data = LabelledSteps(demos, model_cfg)
        torch.manual_seed(0)
        state = TrainingState.new(Transporter.new(model_cfg), train_cfg)
        with nhwc(layout):
            if loop_module.channels_last(precision, torch.device("cpu")):
                state.to_channels_last()

        def step(state=state, data=data, train_cfg=train_cfg, corr=corr, forward=forward, layout=layout) -> None:
            with correlation(corr or transport_module._fft_correlate), blocks(forward or Bottleneck.forward), nhwc(layout):
                train_step(state, data, train_cfg, torch.device("cpu"), precision)

        step()  # warm-up
        steps.append((name, step))
    # Round-robin: each repeat runs every variant once, so that a slow spell of the machine hits all.
    times = {name: [] for name, _ in steps}
    for _ in range(repeats):
        for name, step in steps:
            t0 = time.perf_counter()
            step()
            times[name].append(time.perf_counter() - t0)
    rows = [(name, sorted(t)[len(t) // 2]) for name, t in times.items()]
    return rows


def compile_rows(data_root: str, repeats: int, recipe_name: str) -> list[tuple[str, float]]:
    """The fp32 step of `recipe_name` eager and with its three ResNet43s under `torch.compile`
    (inductor, static shapes): the compiled one's first steps (compilation), then both round-robin."""
    recipe = recipes.get(recipe_name)
    model_cfg, train_cfg = recipe.model_config(), recipe.train_config()
    data = LabelledSteps(Demonstrations(data_root), model_cfg)
    cpu = torch.device("cpu")
    states = {}
    for name in ("eager", "torch.compile"):
        torch.manual_seed(0)
        state = TrainingState.new(Transporter.new(model_cfg), train_cfg).to_channels_last()
        if name == "torch.compile":
            for owner in (state.model.attention, state.model.transport):
                for attr, child in list(owner.named_children()):
                    if isinstance(child, ResNet43):
                        setattr(owner, attr, torch.compile(child, dynamic=False))
        states[name] = state
    rows = []
    t0 = time.perf_counter()
    for _ in range(3):  # compilation, and the recompilations the first steps trigger
        train_step(states["torch.compile"], data, train_cfg, cpu, "fp32")
    rows.append(("torch.compile: its first 3 steps (compilation)", time.perf_counter() - t0))
    train_step(states["eager"], data, train_cfg, cpu, "fp32")
    times = {name: [] for name in states}
    for _ in range(repeats):
        for name, state in states.items():
            t0 = time.perf_counter()
            train_step(state, data, train_cfg, cpu, "fp32")
            times[name].append(time.perf_counter() - t0)
    return rows + [(f"{name}: a step, median", sorted(t)[len(t) // 2]) for name, t in times.items()]


def latency_rows(precisions: list[str], repeats: int) -> list[tuple[str, str, float, float]]:
    """`p3.Policy.act` of the `p3` recipe's ic-qr model (iterative search), plain and with the turned
    view: (view, precision, seconds as before this issue, seconds today)."""
    import p3
    from p3.config import InferenceConfig

    obs = p3.make_env("block-insertion-cube", render="cameras").reset(1)
    cfg = recipes.get("p3").model_config()
    torch.manual_seed(0)
    rows = []
    for turned in (False, True):
        for precision in precisions:
            policy = p3.Policy(Transporter.new(cfg), InferenceConfig.iterative(turned_view=turned), precision=precision)
            times = []
            for corr, forward in ((conjugate_correlate, block_forward(inplace=False, strided=True)), (transport_module._fft_correlate, Bottleneck.forward)):
                with correlation(corr), blocks(forward):
                    times.append(median_time(lambda: policy.act(obs.height, obs.color), repeats))
            rows.append(("turned view" if turned else "plain", precision, *times))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    parser.add_argument("--precisions", default=None, help="comma-separated, of fp32 and bf16 (default: both where bf16 is native, else fp32)")
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--data", default=None, help="demonstrations to train on (default: 2 generated cube episodes)")
    parser.add_argument("--recipe", default="p3", help="the recipe whose step is timed (default: p3)")
    parser.add_argument("--layouts", action="store_true", help="only the whole steps, today's against the memory layouts and strides of before")
    parser.add_argument("--compile", action="store_true", help="only the fp32 step eager against torch.compile (minutes of compilation)")
    parser.add_argument("--batches", default=None, help="comma-separated batch sizes: only today's whole step at each, per step and per sample")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    precisions = args.precisions.split(",") if args.precisions else (["fp32", "bf16"] if bf16_supported(torch.device("cpu")) else ["fp32"])
    print(f"{machine()}, {torch.get_num_threads()} threads, median of {args.repeats}")
    if args.layouts:
        return steps_table(args, precisions)
    if args.batches:
        return batches_table(args, precisions, [int(b) for b in args.batches.split(",")])
    if args.compile:
        root = args.data or str(generate("block-insertion-cube", 2, "train", __import__("tempfile").mkdtemp() + "/cube", render="ortho", progress=False))
        print(f"\n| `{args.recipe}` recipe, fp32, NHWC | s |\n|---|---|")
        for name, t in compile_rows(root, args.repeats, args.recipe):
            print(f"| {name} | {t:.3f} |", flush=True)
        return None
    print("\n| the transport's correlation, forward + backward, 36 rotations x 3 channels, 384 x 224 keys, 65 x 65 queries | ms | ratio |\n|---|---|---|")
    rows = correlation_rows(args.repeats)
    for name, t in rows:
        print(f"| {name} | {1000 * t:.1f} | {rows[0][1] / t:.2f}x |")
    print("\n| `p3.Policy.act`, ic-qr, `cpu` preset, iterative 3 x 6 / 3 x 12 | precision | before (conjugate correlation, out-of-place blocks, stride-2 1x1 convolutions) | today | ratio |\n|---|---|---|---|---|")
    for view, precision, before, today in latency_rows(precisions, args.repeats):
        print(f"| {view} | {precision} | {1000 * before:.0f} ms | {1000 * today:.0f} ms | {before / today:.2f}x |", flush=True)
    steps_table(args, precisions)


def steps_table(args, precisions: list[str]) -> None:
    root = args.data
    if root is None:
        import tempfile

        root = str(generate("block-insertion-cube", 2, "train", tempfile.mkdtemp() + "/cube", render="ortho", progress=False))
    for precision in precisions:
        print(f"\n| whole step, ic-qr exact, `{args.recipe}` recipe, `cpu` preset, batch 1, {precision} | s | ratio to today's |\n|---|---|---|")
        rows = step_rows(root, precision, args.repeats, args.recipe, args.layouts)
        for name, t in rows:
            print(f"| {name} | {t:.3f} | {rows[0][1] / t:.2f}x |")


def batches_table(args, precisions: list[str], batches: list[int]) -> None:
    root = args.data
    if root is None:
        import tempfile

        root = str(generate("block-insertion-cube", 2, "train", tempfile.mkdtemp() + "/cube", render="ortho", progress=False))
    for precision in precisions:
        print(f"\n| whole step, ic-qr exact, `{args.recipe}` recipe, `cpu` preset, {precision} | s per step | s per sample | samples per second, ratio to batch {batches[0]} |\n|---|---|---|---|")
        rows = step_rows(root, precision, args.repeats, args.recipe, batches=batches)
        first = rows[0][1] / batches[0]
        for (name, t), b in zip(rows, batches):
            print(f"| {name} | {t:.3f} | {t / b:.3f} | {first / (t / b):.2f}x |", flush=True)


if __name__ == "__main__":
    main()
