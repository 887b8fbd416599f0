"""Training and inference follow the model's device (a training step and an inference on torch's
`meta` device prove that no tensor is built on the CPU behind the model's back; a real CUDA run under
the `gpu` marker), precision selection, sub-pixel refinement of logit peaks, and resuming."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

import p3
from p3.config import InferenceConfig, ModelConfig, RotationSearch, TrainConfig
from p3.inference import predict, predict_pick, predict_place, refine_peak
from p3.model import Transporter
from p3.training import Batch, StepData, TrainingState, attention_loss, resolve_precision, train, train_step, transport_loss

CFG = ModelConfig.preset("tiny")


def random_batch(cfg: ModelConfig, b: int, device: str) -> Batch:
    g = torch.Generator().manual_seed(0)
    h, w = cfg.image_shape
    batch = Batch(
        obs=torch.rand(b, 4, h, w, generator=g),
        pick_px=torch.tensor([[h // 2, w // 2]] * b),
        place_px=torch.tensor([[h // 3, w // 3]] * b),
        pick_theta=torch.rand(b, generator=g) * 3,
        place_theta=torch.rand(b, generator=g) * 6,
    )
    return batch.to(torch.device(device))


@pytest.mark.parametrize("method", ["discrete", "exact"])
@pytest.mark.parametrize("transport", ["cr", "qr"])
def test_losses_build_every_tensor_on_the_batch_device(method, transport):
    cfg = ModelConfig.preset("tiny", transport=transport, attention="fc")
    model = Transporter.new(cfg).to("meta")
    batch = random_batch(cfg, 2, "meta")
    g = torch.Generator().manual_seed(0)
    tc = TrainConfig(method=method)
    for loss_of in (attention_loss, transport_loss):
        loss = loss_of(model, batch, tc, g)
        assert loss.device.type == "meta" and loss.shape == ()
        loss.backward()


def test_inference_builds_every_tensor_on_the_model_device():
    model = Transporter.new(CFG).to("meta").eval()
    obs = torch.rand(1, 4, *CFG.image_shape, device="meta")
    # Values on `meta` are unknowable, so the argmax cannot be read; everything before it must run.
    with pytest.raises(RuntimeError, match="meta"):
        predict(model, obs, InferenceConfig.iterative())
    logits, maps = model.attention.features(obs)
    px = torch.tensor([[3, 4]], device="meta")
    assert model.attention.rotation_logits(maps, px, torch.zeros(1, 6, device="meta")).device.type == "meta"
    assert model.transport.logits(obs, px, torch.zeros(1, 12, device="meta")).device.type == "meta"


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
    assert resolve_precision("auto", cpu) in ("fp32", "bf16")
    with pytest.raises(p3.InvalidParameterError, match="invalid precision"):
        resolve_precision("fp16", cpu)
    monkeypatch.setattr("p3.training.bf16_supported", lambda device: False)
    assert resolve_precision("auto", cpu) == "fp32"
    with pytest.raises(p3.InvalidParameterError, match="needs native bf16 support"):
        resolve_precision("bf16", cpu)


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


def test_predictions_move_off_the_pixel_centre_only_with_subpixel():
    model = Transporter.new(CFG).eval()
    obs = torch.rand(1, 4, *CFG.image_shape, generator=torch.Generator().manual_seed(3))
    ws = model.workspace
    plain, _ = predict_pick(model, obs, RotationSearch("discrete", 18), subpixel=False)
    refined, _ = predict_pick(model, obs, RotationSearch("discrete", 18), subpixel=True)
    centre = ws.pixel_to_world(ws.world_to_pixel([[plain.x, plain.y]]))[0]
    np.testing.assert_allclose([plain.x, plain.y], centre, atol=1e-12)
    assert math.hypot(refined.x - plain.x, refined.y - plain.y) <= ws.pixel_size * math.sqrt(0.5) + 1e-12
    pick = p3.SE2(0.5, 0.0, 0.3)
    place_plain, _ = predict_place(model, obs, pick, RotationSearch("discrete", 12), subpixel=False)
    place_refined, _ = predict_place(model, obs, pick, RotationSearch("discrete", 12), subpixel=True)
    assert place_plain.theta == place_refined.theta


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
    la, lt = train_step(state, StepData(demos, CFG), TrainConfig(batch_size=2), torch.device("cpu"), "bf16")
    assert math.isfinite(la) and math.isfinite(lt)
    assert all(p.dtype == torch.float32 for p in model.transport.parameters())  # autocast keeps fp32 weights
    assert any(not torch.equal(a, b) for a, b in zip(before, model.transport.parameters()))


def test_an_interrupted_run_continues_from_its_resume_state(tmp_path, monkeypatch):
    demos = p3.data.generate("block-insertion-cube", 2, "train", tmp_path / "d", render="ortho", progress=False)
    tc = TrainConfig(steps=5, batch_size=2, method="exact", seed=2)
    straight = train(demos, tmp_path / "straight", CFG, tc, precision="fp32", progress=False, resume_every=2)
    real_step = p3.training.train_step
    calls = []

    def interrupted(state, *args):
        if len(calls) == 4:
            raise KeyboardInterrupt  # killed during the fifth step
        calls.append(1)
        return real_step(state, *args)

    monkeypatch.setattr(p3.training, "train_step", interrupted)
    with pytest.raises(KeyboardInterrupt):
        train(demos, tmp_path / "killed", CFG, tc, precision="fp32", progress=False, resume_every=2)
    assert torch.load(tmp_path / "killed" / "resume.pt", weights_only=True)["step"] == 4
    monkeypatch.setattr(p3.training, "train_step", real_step)
    resumed = train(demos, tmp_path / "killed", CFG, tc, precision="fp32", progress=False, resume_every=2)
    assert not (tmp_path / "killed" / "resume.pt").exists()
    a, b = torch.load(straight, weights_only=True), torch.load(resumed, weights_only=True)
    for name, value in a["transport"].items():
        torch.testing.assert_close(value, b["transport"][name], rtol=0, atol=0)
    (tmp_path / "killed" / "resume.pt").write_bytes(b"garbage")
    with pytest.raises(p3.model.CheckpointError, match="resume.pt"):
        train(demos, tmp_path / "killed", CFG, TrainConfig(steps=9, batch_size=2, method="exact", seed=2), progress=False)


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
