"""Training and inference follow the model's device (the losses and a whole inference run on torch's
`meta` device under a dispatch mode that sees every operation: none of them mixes a tensor on the CPU
with the model's, and the losses build nothing on the CPU but the CPU generator's draws; a real CUDA run
under the `gpu` marker), precision selection, sub-pixel refinement of logit peaks, and resuming."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest
import torch
from torch.utils._python_dispatch import TorchDispatchMode

import p3
from p3.config import InferenceConfig, ModelConfig, RotationSearch, TrainConfig
from p3.inference import predict, predict_pick, predict_place, refine_peak
from stand_ins import Channel
from p3.model import Transporter
from p3.training import Batch, LabelledSteps, TrainingState, attention_loss, bf16_supported, resolve_precision, train, train_step, transport_loss

CFG = ModelConfig.preset("tiny")


def random_batch(cfg: ModelConfig, b: int, device: str, between_centres: bool = False) -> Batch:
    """`between_centres`: with continuous labels off the pixel centres and the places equivalent under a
    fourfold symmetry (one of them invalid), as the soft and the symmetric labels read them."""
    g = torch.Generator().manual_seed(0)
    h, w = cfg.image_shape
    batch = Batch(
        obs=torch.rand(b, 4, h, w, generator=g),
        pick_px=torch.tensor([[h // 2, w // 2]] * b),
        place_px=torch.tensor([[h // 3, w // 3]] * b),
        pick_theta=torch.rand(b, generator=g) * 3,
        place_theta=torch.rand(b, generator=g) * 6,
    )
    if between_centres:
        batch.pick_rc = batch.pick_px + torch.rand(b, 2, generator=g)
        batch.place_rc = batch.place_px + torch.rand(b, 2, generator=g)
        batch.equivalent_px = batch.place_px[:, None] + torch.tensor([[1, 0], [0, 1], [-1, 0]])
        batch.equivalent_rotations = torch.tensor([math.pi / 2, math.pi, 3 * math.pi / 2]).expand(b, 3)
        batch.equivalent_valid = torch.tensor([True, True, False]).expand(b, 3)
    return batch.to(torch.device(device))


def _tensors(value) -> list[torch.Tensor]:
    """The tensors in an operation's arguments or results (nested in lists, tuples and dicts)."""
    if isinstance(value, torch.Tensor):
        return [value]
    if isinstance(value, (list, tuple)):
        return [t for v in value for t in _tensors(v)]
    if isinstance(value, dict):
        return [t for v in value.values() for t in _tensors(v)]
    return []


class DeviceWatch(TorchDispatchMode):
    """Sees every aten operation while active. `mixed`: the operations whose tensor arguments lie on
    more than one device (a tensor built on the CPU meeting the model's: torch refuses most of these,
    but not indexing a tensor with CPU indices), an explicit copy `.to(device)` excepted. `cpu_built`: the operations that produced a CPU tensor. On `meta`, where values are
    unknowable, reading a value (`int(t)`, `float(t)`) is answered so that code can go on past it: the
    result of an argmax as the flat index 5/9 of the way along its input (inside the image, away from
    its border), any other value as 0; `argmax_reads` counts the argmaxes read."""

    def __init__(self) -> None:
        super().__init__()
        self.mixed: list[tuple[str, list[str]]] = []
        self.cpu_built: set[str] = set()
        self.argmax_reads = 0
        self._argmax: dict[int, tuple[torch.Tensor, int]] = {}

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        inputs = _tensors(args) + _tensors(kwargs)
        if len({t.device.type for t in inputs}) > 1 and func is not torch.ops.aten._to_copy.default:
            self.mixed.append((str(func), [f"{t.device.type}{tuple(t.shape)}" for t in inputs]))
        if func is torch.ops.aten._local_scalar_dense.default and inputs[0].device.type == "meta":
            t = inputs[0]
            known = self._argmax.get(id(t))
            if known is None or known[0] is not t:
                return 0.0 if t.dtype.is_floating_point else 0
            self.argmax_reads += 1
            return known[1]
        out = func(*args, **kwargs)
        if func is torch.ops.aten.argmax.default and inputs[0].device.type == "meta":
            self._argmax[id(out)] = (out, inputs[0].numel() * 5 // 9)
        self.cpu_built.update(str(func) for t in _tensors(out) if t.device.type == "cpu")
        return out


@pytest.mark.parametrize("labels", ["one-hot", "soft", "symmetric", "near negatives"])
@pytest.mark.parametrize("method", ["discrete", "exact"])
@pytest.mark.parametrize("transport", ["cr", "qr"])
def test_losses_build_every_tensor_on_the_batch_device(method, transport, labels):
    cfg = ModelConfig.preset("tiny", transport=transport, attention="fc")
    model = Transporter.new(cfg).to("meta")
    batch = random_batch(cfg, 2, "meta", between_centres=labels not in ("one-hot", "near negatives"))
    g = torch.Generator().manual_seed(0)
    tc = TrainConfig(
        method=method, position_sigma=0.5 if labels == "soft" else 0.0, symmetric_labels=labels == "symmetric", near_negatives=4 if labels == "near negatives" else 0
    )
    for loss_of, module in ((attention_loss, model.attention), (transport_loss, model.transport)):
        with DeviceWatch() as watch:
            loss = loss_of(model, batch, tc, g)
            loss.backward()
        assert loss.device.type == "meta" and loss.shape == ()
        assert watch.mixed == [], watch.mixed
        # The exact method's random rotations are drawn on the CPU (the generator's device) and moved.
        assert watch.cpu_built <= {"aten.rand.generator"}, watch.cpu_built
        grads = [p.grad for p in module.parameters()]
        assert all(gr is not None and gr.device.type == "meta" for gr in grads)


@pytest.mark.parametrize("turned_view", [False, True])
@pytest.mark.parametrize("transport", ["cr", "qr"])
def test_inference_builds_every_tensor_on_the_model_device(transport, turned_view):
    cfg = ModelConfig.preset("tiny", transport=transport)
    model = Transporter.new(cfg).to("meta").eval()
    obs = torch.rand(1, 4, *cfg.image_shape, device="meta")
    with DeviceWatch() as watch:
        pick, place = predict(model, obs, InferenceConfig.iterative(turned_view=turned_view))
    assert watch.mixed == [], watch.mixed
    # It ran to the end: the pick is the centre of the pixel its argmax was answered with (refinement
    # reads flat logits, all 0), and each round of both rotation searches read its argmax.
    h, w = cfg.image_shape
    row, col = divmod(h * w * 5 // 9, w)
    (x0, _), (y0, _), _ = model.workspace.bounds
    ps = model.workspace.pixel_size
    assert (pick.x, pick.y) == pytest.approx((x0 + (col + 0.5) * ps, y0 + (row + 0.5) * ps), abs=1e-12)
    assert math.isfinite(place.x) and math.isfinite(place.y)
    rounds = InferenceConfig.iterative().pick.iterations + InferenceConfig.iterative().place.iterations
    assert watch.argmax_reads == 1 + rounds


@pytest.mark.gpu
def test_a_training_step_and_an_inference_on_cuda(tmp_path):
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device")
    demos = p3.data.generate("block-insertion-cube", 1, "train", tmp_path / "d", render="ortho", progress=False)
    ckpt = train(demos, tmp_path / "m", CFG, TrainConfig(steps=2, batch_size=2, method="exact"), device="cuda", progress=False)
    model, _ = p3.model.load_checkpoint(ckpt, device="cuda")
    ep = p3.data.Demonstrations(demos)[0]
    obs = p3.model.prepare_observations(ep.height[:1], ep.color[:1], CFG.downsample).cuda()
    pick, place = predict(model.eval(), obs, InferenceConfig.iterative())
    assert math.isfinite(pick.x) and math.isfinite(place.theta)


def test_precision_auto_follows_the_processor_and_bf16_is_refused_where_unsupported(monkeypatch):
    cpu = torch.device("cpu")
    assert resolve_precision("fp32", cpu) == "fp32"
    native = bf16_supported(cpu)
    assert resolve_precision("auto", cpu) == ("bf16" if native else "fp32")
    if native:
        assert resolve_precision("bf16", cpu) == "bf16"
    with pytest.raises(p3.InvalidParameterError, match="invalid precision"):
        resolve_precision("fp16", cpu)
    # Patched where resolve_precision looks it up (the module that defines it).
    monkeypatch.setattr(sys.modules[resolve_precision.__module__], "bf16_supported", lambda device: False)
    assert resolve_precision("auto", cpu) == "fp32"
    with pytest.raises(p3.InvalidParameterError, match="needs native bf16 support"):
        resolve_precision("bf16", cpu)
    monkeypatch.setattr(sys.modules[resolve_precision.__module__], "bf16_supported", lambda device: True)
    assert resolve_precision("auto", cpu) == "bf16"


@pytest.mark.parametrize("peak", [(10.3, 7.8), (20.0, 5.45), (4.62, 12.5)])
def test_refinement_recovers_a_peak_between_pixel_centres(peak):
    rows, cols = torch.meshgrid(torch.arange(32.0), torch.arange(16.0), indexing="ij")
    logits = -((rows - peak[0]) ** 2 + (cols - peak[1]) ** 2) / (2 * 1.5**2)  # a Gaussian's log
    flat = int(logits.argmax())
    row, col = flat // 16, flat % 16
    d_row, d_col = refine_peak(logits, row, col)
    assert abs(row + d_row - peak[0]) < 0.1 and abs(col + d_col - peak[1]) < 0.1


def test_refinement_keeps_the_pixel_at_borders_and_on_plateaus():
    logits = torch.zeros(8, 8)
    assert refine_peak(logits, 3, 3) == (0.0, 0.0)  # flat
    logits[0, 0] = 5.0
    assert refine_peak(logits, 0, 0) == (0.0, 0.0)  # no neighbour on one side


def test_predictions_move_to_a_known_peak_between_pixel_centres_only_with_subpixel():
    """Pick logits that are a Gaussian's log about a known point between pixel centres (the position
    network replaced by one that passes the observation's channel 0 through): the plain pick is
    the centre of the argmax pixel, the refined one moves from it to the peak, along x by the column's
    offset and along y by the row's."""
    cfg = ModelConfig.preset("tiny", attention="ic")
    model = Transporter.new(cfg).eval()
    model.attention.norm, model.attention.position = torch.nn.Identity(), Channel(0)
    h, w = cfg.image_shape
    peak = (20.3, 11.85)  # (row, col); pixel (i, j) spans [i, i + 1) x [j, j + 1): pixel (20, 11), off by (-0.2, +0.35)
    rows, cols = torch.meshgrid(torch.arange(h) + 0.5, torch.arange(w) + 0.5, indexing="ij")
    obs = torch.rand(1, 4, h, w, generator=torch.Generator().manual_seed(3))
    obs[0, 0] = -((rows - peak[0]) ** 2 + (cols - peak[1]) ** 2) / (2 * 2.0**2)
    ws = model.workspace
    (x0, _), (y0, _), _ = ws.bounds
    ps = ws.pixel_size
    plain, _ = predict_pick(model, obs, RotationSearch("discrete", 18), subpixel=False)
    refined, _ = predict_pick(model, obs, RotationSearch("discrete", 18), subpixel=True)
    np.testing.assert_allclose([plain.x, plain.y], [x0 + 11.5 * ps, y0 + 20.5 * ps], atol=1e-12)
    np.testing.assert_allclose([refined.x, refined.y], [x0 + peak[1] * ps, y0 + peak[0] * ps], atol=0.01 * ps)
    np.testing.assert_allclose([refined.x - plain.x, refined.y - plain.y], [0.35 * ps, -0.2 * ps], atol=0.01 * ps)
    assert refined.theta == plain.theta
    # The place: refinement moves the position only, never the rotation found.
    pick = p3.SE2(0.5, 0.0, 0.3)
    random_model = Transporter.new(CFG).eval()
    place_plain, _ = predict_place(random_model, obs, pick, RotationSearch("discrete", 12), subpixel=False)
    place_refined, _ = predict_place(random_model, obs, pick, RotationSearch("discrete", 12), subpixel=True)
    assert place_plain.theta == place_refined.theta


# The hang this guards against sits in oneDNN's C++, where no signal reaches Python: the thread
# method ends the whole run with every thread's stack instead of letting CI wait out its limit.
@pytest.mark.timeout(900, method="thread")
def test_fp32_training_on_a_cpu_is_nhwc_and_learns_what_nchw_learns(tmp_path, monkeypatch):
    """NHWC in fp32 on a CPU changes the convolutions' kernels, not the numbers beyond float rounding;
    batch 4 of the tiny preset is a shape whose 1x1 stride-2 NHWC backward never finished in oneDNN."""
    from p3.training import loop, precision

    cpu = torch.device("cpu")
    assert precision.channels_last("fp32", cpu) and precision.channels_last("bf16", cpu) and not precision.channels_last("fp32", torch.device("cuda"))
    demos = p3.data.Demonstrations(p3.data.generate("block-insertion-l", 2, "train", tmp_path / "d", render="ortho", progress=False))
    tc = TrainConfig(steps=3, batch_size=4, method="exact", seed=3)
    runs = {}
    for nhwc in (False, True):
        monkeypatch.setattr(loop, "channels_last", lambda p, d, nhwc=nhwc: nhwc)
        torch.manual_seed(0)
        state = TrainingState.new(Transporter.new(CFG), tc)
        if nhwc:
            state.to_channels_last()
        data = LabelledSteps(demos, CFG)
        batch = data.batch(torch.tensor([0, 1, 1, 0]))
        batch.obs = batch.obs.contiguous(memory_format=torch.channels_last if nhwc else torch.contiguous_format)
        grads = []
        for module, loss_of in ((state.model.attention, attention_loss), (state.model.transport, transport_loss)):
            loss_of(state.model, batch, tc, torch.Generator().manual_seed(1)).backward()
            grads += [p.grad.clone() for p in module.parameters()]
        state.model.attention.zero_grad(), state.model.transport.zero_grad()
        losses = [train_step(state, data, tc, cpu, "fp32") for _ in range(3)]
        runs[nhwc] = losses, grads, [p for p in state.model.transport.parameters()]
    assert any(p.is_contiguous(memory_format=torch.channels_last) and not p.is_contiguous() for p in runs[True][2])
    assert all(p.is_contiguous() for p in runs[False][2])
    monkeypatch.undo()  # and `train` itself, with training's own choice, trains NHWC (torch.save keeps the strides)
    saved = torch.load(train(demos, tmp_path / "run", CFG, TrainConfig(steps=1, batch_size=2), precision="fp32", progress=False), weights_only=True)
    convs = [v for v in saved["transport"].values() if v.dim() == 4 and v.shape[-1] > 1]
    assert convs and all(v.is_contiguous(memory_format=torch.channels_last) and not v.is_contiguous() for v in convs)
    np.testing.assert_allclose(runs[True][0], runs[False][0], rtol=1e-4)  # three steps' losses
    scale = max(float(g.abs().max()) for g in runs[False][1])  # (a logit's bias has gradient 0 up to rounding)
    for a, b in zip(runs[True][1], runs[False][1]):  # the first gradients
        torch.testing.assert_close(a, b, rtol=1e-3, atol=1e-5 * scale)


def test_two_steps_and_a_resumed_one_equal_three_steps(tmp_path):
    demos = p3.data.generate("block-insertion-l", 2, "train", tmp_path / "d", render="ortho", progress=False)
    tc = TrainConfig(steps=3, batch_size=2, method="exact", seed=5)
    straight = train(demos, tmp_path / "straight", CFG, tc, precision="fp32", progress=False)
    train(demos, tmp_path / "resumed", CFG, TrainConfig(steps=2, batch_size=2, method="exact", seed=5), precision="fp32", progress=False)
    resumed = train(demos, tmp_path / "resumed", CFG, tc, precision="fp32", progress=False)
    a, b = torch.load(straight, weights_only=True), torch.load(resumed, weights_only=True)
    assert a["step"] == b["step"] == 3
    for key in ("attention", "transport"):
        for name, value in a[key].items():
            torch.testing.assert_close(value, b[key][name], rtol=0, atol=0, msg=f"{key}.{name}")
    for key in ("opt_attention", "opt_transport"):
        for i, state in a[key]["state"].items():
            for name, value in state.items():
                torch.testing.assert_close(value, b[key]["state"][i][name], rtol=0, atol=0)
    assert torch.equal(a["generator"], b["generator"])
    # And resuming really continued: a 2-step run differs from the 3-step one.
    two = torch.load(tmp_path / "resumed" / "step-000002.pt", weights_only=True)
    assert not torch.equal(two["generator"], a["generator"])


def test_a_training_step_in_bf16_changes_the_weights_and_stays_finite(tmp_path):
    if resolve_precision("auto", torch.device("cpu")) != "bf16":
        pytest.skip("this CPU has no native bf16")
    demos = p3.data.Demonstrations(p3.data.generate("block-insertion-cube", 1, "train", tmp_path / "d", render="ortho", progress=False))
    model = Transporter.new(CFG).to_channels_last()
    before = [p.detach().clone() for p in model.transport.parameters()]
    state = TrainingState.new(model, TrainConfig(batch_size=2))
    la, lt = train_step(state, LabelledSteps(demos, CFG), TrainConfig(batch_size=2), torch.device("cpu"), "bf16")
    assert math.isfinite(la) and math.isfinite(lt)
    assert all(p.dtype == torch.float32 for p in model.transport.parameters())  # autocast keeps fp32 weights
    assert any(not torch.equal(a, b) for a, b in zip(before, model.transport.parameters()))


def test_an_interrupted_run_continues_from_its_resume_state(tmp_path, monkeypatch):
    demos = p3.data.generate("block-insertion-cube", 2, "train", tmp_path / "d", render="ortho", progress=False)
    tc = TrainConfig(steps=5, batch_size=2, method="exact", seed=2)
    straight = train(demos, tmp_path / "straight", CFG, tc, precision="fp32", progress=False, resume_every=2)
    loop = sys.modules[train.__module__]  # where train looks train_step up
    real_step = loop.train_step
    calls = []

    def interrupted(state, *args):
        if len(calls) == 4:
            raise KeyboardInterrupt  # killed during the fifth step
        calls.append(1)
        return real_step(state, *args)

    monkeypatch.setattr(loop, "train_step", interrupted)
    with pytest.raises(KeyboardInterrupt):
        train(demos, tmp_path / "killed", CFG, tc, precision="fp32", progress=False, resume_every=2)
    assert torch.load(tmp_path / "killed" / "resume.pt", weights_only=True)["step"] == 4
    monkeypatch.setattr(loop, "train_step", real_step)
    resumed = train(demos, tmp_path / "killed", CFG, tc, precision="fp32", progress=False, resume_every=2)
    assert not (tmp_path / "killed" / "resume.pt").exists()
    a, b = torch.load(straight, weights_only=True), torch.load(resumed, weights_only=True)
    for name, value in a["transport"].items():
        torch.testing.assert_close(value, b["transport"][name], rtol=0, atol=0)
    (tmp_path / "killed" / "resume.pt").write_bytes(b"garbage")
    with pytest.raises(p3.model.CheckpointError, match="resume.pt"):
        train(demos, tmp_path / "killed", CFG, TrainConfig(steps=9, batch_size=2, method="exact", seed=2), progress=False)


@pytest.mark.slow
def test_an_overfitted_demonstration_is_found_between_pixel_centres(tmp_path):
    """One demonstration whose pick and place lie off the pixel centres (here 0.99/0.90 and 0.46/0.81
    of a pixel), overfitted with soft position labels: refined positions are within a quarter of a
    pixel, the plain argmax is not."""
    demos = p3.data.generate("block-insertion-l", 1, "train", tmp_path / "d", render="ortho", progress=False)
    cfg = ModelConfig.preset("tiny", transport="qr")
    tc = TrainConfig(method="exact", steps=250, batch_size=2, lr=1e-3, augment=False, position_sigma=0.5)
    model, _ = p3.model.load_checkpoint(train(demos, tmp_path / "m", cfg, tc, precision="fp32", progress=False))
    ep = p3.data.Demonstrations(demos)[0]
    obs = p3.model.prepare_observations(ep.height[:1], ep.color[:1], cfg.downsample)
    ps = cfg.pixel_size
    errors = {}
    for subpixel in (False, True):
        pick, place = predict(model.eval(), obs, InferenceConfig.iterative(subpixel=subpixel))
        errors[subpixel] = (math.hypot(pick.x - ep.pick[0, 0], pick.y - ep.pick[0, 1]) / ps, math.hypot(place.x - ep.place[0, 0], place.y - ep.place[0, 1]) / ps)
    assert max(errors[True]) < 0.25, errors
    assert max(errors[False]) > 0.25, errors  # the labels really are off-centre
