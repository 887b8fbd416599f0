"""The networks' conventions and machinery: rotation directions end to end, batched correlation, each
variant overfitting one demonstration, configuration errors, checkpoints."""

import math

import numpy as np
import pytest
import torch
from torch import nn

import p3
from p3.config import InferenceConfig, ModelConfig, RotationSearch, TrainConfig
from p3.inference import candidate_angles, predict, predict_pick, predict_place, refine_angle
from p3.model import CheckpointError, Transporter, load_checkpoint, prepare_observations
from p3.networks import rotated_crops
from p3.networks.transport import correlate
from p3.training import train

CFG = ModelConfig.preset("tiny")


def l_shape(h, w, centre, theta, arm=5, channel=0):
    """An (1, 4, h, w) image with an L of ones in `channel`, its corner at `centre` (row, col), turned
    counter-clockwise (world convention: +x along columns, +y along rows) by `theta`."""
    img = torch.zeros(1, 4, h, w)
    c, s = math.cos(theta), math.sin(theta)
    for k in range(arm * 4 + 1):
        for dx, dy in ((k / 4, 0.0), (0.0, k / 8)):  # a long arm along x and a short one along y
            x, y = c * dx - s * dy, s * dx + c * dy
            img[0, channel, int(round(centre[0] + y)), int(round(centre[1] + x))] = 1.0
    return img


def test_rotating_a_crop_by_a_positive_angle_turns_it_counter_clockwise():
    img = torch.zeros(1, 1, 21, 21)
    img[0, 0, 10, 14] = 1.0  # 4 px along +x (columns) from the centre
    out = rotated_crops(img, torch.tensor([[10, 10]]), torch.tensor([[math.pi / 2]]), 9)[0, 0, 0]
    assert out[4 + 4, 4] == pytest.approx(1.0)  # now 4 px along +y (rows)
    assert out.sum() == pytest.approx(1.0)


class Fixed(nn.Module):
    """A stand-in position network: a logit map with one peak."""

    def __init__(self, shape, peak):
        super().__init__()
        self.map = torch.full((1, 1, *shape), -10.0)
        self.map[0, 0, peak[0], peak[1]] = 10.0

    def forward(self, x):
        return self.map.expand(x.shape[0], -1, -1, -1)


class Channel(nn.Module):
    """A stand-in feature network: one raw observation channel (undoing the input normalisation)."""

    def __init__(self, channel, norm):
        super().__init__()
        self.channel, self.norm = channel, norm

    def forward(self, x):
        raw = x * self.norm.std + self.norm.mean
        return raw[:, self.channel : self.channel + 1]


@pytest.mark.parametrize("theta", [0.3, 1.2, 2.6])
def test_the_pick_rotation_search_finds_the_angle_of_an_asymmetric_object(theta):
    h, w = CFG.image_shape
    model = Transporter.new(ModelConfig.preset("tiny", crop_size=13))
    centre = (h // 2, w // 2)
    model.attention.position = Fixed((h, w), centre)
    # R_pick's kernel is the object seen at yaw 0: its score peaks when the crop is turned back by theta.
    template = model.attention.norm(l_shape(h, w, centre, 0.0))
    crop = rotated_crops(template, torch.tensor([centre]), torch.zeros(1, 1), 13)[0, 0]
    with torch.no_grad():
        model.attention.rotation.weight.copy_((crop - crop.mean())[None])
        model.attention.rotation.bias.zero_()
    obs = l_shape(h, w, centre, theta)
    for search in (RotationSearch("discrete", 180), RotationSearch("iterative", 6, 3, 4)):
        pick, _ = predict_pick(model, obs, search)
        assert abs(math.remainder(pick.theta - theta, math.pi)) < math.radians(6), search


@pytest.mark.parametrize("transport", ["cr", "qr"])
@pytest.mark.parametrize(("delta", "pick_theta"), [(0.5, 0.0), (2.0, 1.1), (-2.5, 2.4), (1.0, -2.8)])
def test_the_transport_finds_the_rotation_and_position_of_the_place(transport, delta, pick_theta):
    """The object turns by delta between pick and place whatever the gripper's yaw, so the place's
    yaw is the pick's plus delta (a composition that dropped or subtracted the pick's yaw fails here)."""
    h, w = CFG.image_shape
    cfg = ModelConfig.preset("tiny", transport=transport, key_channels=1)
    norm = p3.networks.InputNorm()
    model = Transporter.new(cfg)
    # The query sees the picked object (channel 0), the key sees the object at its place (channel 1).
    model.transport.key, model.transport.query = Channel(1, norm), Channel(0, norm)
    pick_px, place_px = (20, 10), (44, 22)
    obs = l_shape(h, w, pick_px, 0.0, channel=0) + l_shape(h, w, place_px, delta, channel=1)
    ws = model.workspace
    pick = p3.SE2(*ws.pixel_to_world([pick_px])[0], pick_theta)
    for search in (RotationSearch("discrete", 72), RotationSearch("iterative", 12, 3, 4)):
        place, _ = predict_place(model, obs, pick, search)
        assert abs(math.remainder(place.theta - (pick_theta + delta), 2 * math.pi)) < math.radians(8), search
        np.testing.assert_array_equal(ws.world_to_pixel([[place.x, place.y]])[0], place_px)


def test_fft_correlation_equals_the_grouped_convolution_and_batches_are_independent():
    torch.manual_seed(0)
    keys, queries = torch.randn(3, 2, 31, 25), torch.randn(3, 5, 2, 9, 9)  # odd sides: irfft2 needs its output size
    torch.testing.assert_close(correlate(keys, queries, fft=True), correlate(keys, queries, fft=False), atol=1e-4, rtol=1e-4)
    # and so are the gradients, which training follows
    grads = []
    for fft in (True, False):
        k, q = keys.clone().requires_grad_(), queries.clone().requires_grad_()
        (correlate(k, q, fft=fft) * torch.linspace(-1, 1, 23 * 17).view(23, 17)).sum().backward()
        grads.append((k.grad, q.grad))
    for fft_grad, conv_grad in zip(*grads):
        torch.testing.assert_close(fft_grad, conv_grad, atol=1e-4, rtol=1e-4)
    model = Transporter.new(CFG)
    obs = torch.rand(3, 4, *CFG.image_shape)
    px = torch.tensor([[5, 5], [30, 20], [60, 1]])
    rot = torch.rand(3, 4)
    batched = model.transport.logits(obs, px, rot)
    for i in range(3):
        torch.testing.assert_close(batched[i : i + 1], model.transport.logits(obs[i : i + 1], px[i : i + 1], rot[i : i + 1]), atol=1e-4, rtol=1e-4)


@pytest.mark.parametrize("memory_format", [torch.contiguous_format, torch.channels_last])
def test_a_stride_2_block_equals_its_1x1_convolutions_of_stride_2(memory_format):
    """The stride-2 bottleneck subsamples its input before its 1x1 convolutions: the same output and
    gradients as convolving the whole input with stride 2 (what the weights were trained as), in
    both memory formats; odd sides keep their last row, as a stride-2 convolution does."""
    from torch.nn import functional as F

    from p3.networks.backbone import Bottleneck

    torch.manual_seed(0)
    block = Bottleneck(4, (8, 8, 16), stride=2).double().to(memory_format=memory_format)
    x = torch.randn(3, 4, 17, 10, dtype=torch.float64).contiguous(memory_format=memory_format).requires_grad_()
    xs = x.detach().clone().requires_grad_()
    y = block(x)
    ref = F.relu(F.conv2d(xs, block.conv1.weight, block.conv1.bias, 2))
    ref = F.relu(block.conv2(ref))
    ref = F.relu(block.conv3(ref) + F.conv2d(xs, block.shortcut.weight, block.shortcut.bias, 2))
    assert y.shape == ref.shape == (3, 16, 9, 5)
    torch.testing.assert_close(y, ref, rtol=1e-12, atol=1e-12)
    g = torch.randn_like(y)
    (wy,) = torch.autograd.grad(y, block.conv1.weight, g, retain_graph=True)
    (wr,) = torch.autograd.grad(ref, block.conv1.weight, g, retain_graph=True)
    torch.testing.assert_close(wy, wr, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(torch.autograd.grad(y, x, g)[0], torch.autograd.grad(ref, xs, g)[0], rtol=1e-12, atol=1e-12)


def test_iterative_angles_follow_the_paper():
    s = RotationSearch("iterative", 6, 3, 4)
    first = candidate_angles(s, math.pi, 0, 0.0)
    np.testing.assert_allclose(first, np.arange(6) * math.pi / 6)
    second = candidate_angles(s, math.pi, 1, 1.0)
    np.testing.assert_allclose(np.diff(second), math.pi / 6 / 4)
    assert np.mean(second) == pytest.approx(1.0)
    third = candidate_angles(s, math.pi, 2, 1.0)
    np.testing.assert_allclose(np.diff(third), math.pi / 6 / 16)
    for pick_s, place_s in ((6, 12), (4, 8), (2, 4)):
        cfg = InferenceConfig.iterative(pick_s, place_s)
        assert (cfg.pick.iterations, cfg.pick.n, cfg.place.n) == (3, 6, 12)
        for i in (1, 2):
            np.testing.assert_allclose(np.diff(candidate_angles(cfg.pick, math.pi, i, 0.3)), math.pi / 6 / pick_s**i)
            np.testing.assert_allclose(np.diff(candidate_angles(cfg.place, 2 * math.pi, i, 0.3)), 2 * math.pi / 12 / place_s**i)


@pytest.mark.parametrize(("pick_s", "place_s"), [(6, 12), (4, 8), (2, 4)])
def test_inference_tries_the_angles_of_each_round(pick_s, place_s):
    """The angles the networks are actually asked about, round by round, are the configured search's:
    the first round spans the range, each next one is the last step over s, centred on the best."""
    model = Transporter.new(CFG).eval()
    cfg = InferenceConfig.iterative(pick_s, place_s)
    tried = {"pick": [], "place": []}
    rotation_logits, queries = model.attention.rotation_logits, model.transport.queries
    model.attention.rotation_logits = lambda maps, px, angles: tried["pick"].append(angles[0].tolist()) or rotation_logits(maps, px, angles)
    model.transport.queries = lambda base, px, rotations: tried["place"].append(rotations[0].tolist()) or queries(base, px, rotations)
    obs = torch.rand(1, 4, *CFG.image_shape, generator=torch.Generator().manual_seed(0))
    predict(model, obs, cfg)
    for key, span, n, s in (("pick", math.pi, 6, pick_s), ("place", 2 * math.pi, 12, place_s)):
        rounds = tried[key]
        assert len(rounds) == 3 and all(len(r) == n for r in rounds)
        np.testing.assert_allclose(rounds[0], np.arange(n) * span / n, atol=1e-6)
        for i in (1, 2):
            np.testing.assert_allclose(np.diff(rounds[i]), span / n / s**i, rtol=1e-4)
            # Centred on one of the last round's angles.
            assert np.min(np.abs(np.array(rounds[i - 1]) - np.mean(rounds[i]))) < 1e-5


@pytest.mark.parametrize("true", [0.3, -0.0123, 0.049])
def test_refine_angle_finds_the_vertex_of_a_quadratic_score_within_half_a_step(true):
    step = math.radians(2.0)
    angles = torch.arange(-5, 6, dtype=torch.float64) * step  # candidate 5 is angle 0
    scores = -((angles - true) ** 2)
    k = int(torch.argmax(scores))
    offset = refine_angle(scores, k, step, cyclic=False)
    if abs(true) <= 5 * step:
        assert float(angles[k]) + offset == pytest.approx(true, abs=1e-12)
    else:  # the best candidate is the last one: no neighbour beyond it, no offset
        assert k == 10 and offset == 0.0
    # A full circle wraps around: the best at candidate 0 is refined with the last one as its neighbour.
    ring = torch.arange(12, dtype=torch.float64) * (2 * math.pi / 12)
    wrapped = -(torch.remainder(ring - (-0.1) + math.pi, 2 * math.pi) - math.pi) ** 2  # the true angle -0.1, just before 0
    assert refine_angle(wrapped, 0, 2 * math.pi / 12, cyclic=True) == pytest.approx(-0.1, abs=1e-12)
    assert refine_angle(wrapped, 0, 2 * math.pi / 12, cyclic=False) == 0.0
    assert refine_angle(torch.zeros(5), 2, step, cyclic=False) == 0.0  # flat: no vertex
    # Not a parabola: a neighbour almost as high as the best and the other far below puts the vertex
    # beyond the midpoint, where the offset stops at half a step.
    assert refine_angle(torch.tensor([1.0 - 1e-6, 1.0, -100.0]), 1, step, cyclic=False) == pytest.approx(-step / 2)
    assert refine_angle(torch.tensor([float("nan"), 1.0, 0.0]), 1, step, cyclic=False) == 0.0
    assert refine_angle(torch.tensor([0.0, 1.0]), 1, step, cyclic=True) == 0.0  # too few candidates


@pytest.mark.parametrize("search", ["iterative", "discrete"])
@pytest.mark.parametrize("subangle", [False, True])
def test_the_searches_refine_their_last_angle_only_when_asked(monkeypatch, subangle, search):
    """Scores quadratic in the angle about off-grid truths: with `subangle` both searches land on them
    (to float32 rounding), without it on the last round's nearest candidate (up to half its step off,
    1.875 degrees / 2 with the recipes' iterative search). The discrete search's truths lie just
    before 0, so that its best bin is the first and its neighbour the last one (the wrap around)."""
    import p3.inference as inference

    pick_true, place_true = (1.0123, -2.2345) if search == "iterative" else (-0.01, -0.02)
    model = Transporter.new(CFG).eval()

    def wrapped(angles, true, period):
        return torch.remainder(angles - true + period / 2, period) - period / 2

    model.attention.rotation_logits = lambda maps, px, angles: -(wrapped(angles, pick_true, math.pi) ** 2)
    model.transport.queries = lambda base, px, rotations: rotations  # handed to the correlation below

    def correlate(keys, rotations):
        # Pixel (20, 10) peaks at the true rotation; every other pixel lower, at another rotation, so
        # that scores read off the wrong pixel would refine towards the wrong angle.
        logits = (-(wrapped(rotations[0], place_true + 0.3, 2 * math.pi) ** 2) - 1.0)[:, None, None].expand(-1, *CFG.image_shape).clone()
        logits[:, 20, 10] = -(wrapped(rotations[0], place_true, 2 * math.pi) ** 2)
        return logits[None]

    monkeypatch.setattr(inference, "correlate", correlate)
    cfg = InferenceConfig.iterative(4, 4, subangle=subangle) if search == "iterative" else InferenceConfig.discrete(18, 36, subangle=subangle)
    obs = torch.rand(1, 4, *CFG.image_shape, generator=torch.Generator().manual_seed(0))
    pick, place = predict(model, obs, cfg)
    pick_error = abs(math.remainder(pick.theta - pick_true, math.pi))
    place_error = abs(math.remainder(place.theta - pick.theta - place_true, 2 * math.pi))
    if search == "iterative":
        pick_step, place_step = math.pi / 6 / 4**2, 2 * math.pi / 12 / 4**2
    else:
        pick_step, place_step = math.pi / 18, 2 * math.pi / 36
    if subangle:
        assert pick_error < 1e-5 and place_error < 1e-5
    else:
        assert 1e-4 < pick_error <= pick_step / 2 and 1e-4 < place_error <= place_step / 2
    assert cfg.pick.refine is cfg.place.refine is subangle and InferenceConfig.from_dict(cfg.to_dict()) == cfg


def test_inference_settings_of_an_older_p3_read_without_refinement():
    old = InferenceConfig.iterative(4, 4).to_dict()
    for search in ("pick", "place"):
        del old[search]["refine"]
    del old["quarter_views"]
    assert InferenceConfig.from_dict(old) == InferenceConfig.iterative(4, 4)
    four = InferenceConfig.iterative(4, 4, turned_view=True, quarter_views=True)
    assert InferenceConfig.from_dict(four.to_dict()) == four
    with pytest.raises(p3.InvalidParameterError, match="invalid quarter_views"):
        InferenceConfig(quarter_views=1)
    with pytest.raises(p3.InvalidParameterError, match="invalid refine"):
        RotationSearch("iterative", 6, 3, 4, refine="yes")


@pytest.fixture(scope="module")
def one_demo(tmp_path_factory):
    return p3.data.generate("block-insertion-l", 1, "train", tmp_path_factory.mktemp("one"), render="ortho", progress=False)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("attention", "transport", "method"),
    [("ic", "cr", "discrete"), ("ic", "qr", "exact"), ("fc", "cr", "exact"), ("fc", "qr", "discrete")],
)
def test_each_variant_overfits_one_demonstration(one_demo, tmp_path, attention, transport, method):
    cfg = ModelConfig.preset("tiny", attention=attention, transport=transport)
    ckpt = train(one_demo, tmp_path, cfg, TrainConfig(method=method, steps=250, batch_size=2, lr=1e-3, augment=False), progress=False)
    model, _ = load_checkpoint(ckpt)
    ep = p3.data.Demonstrations(one_demo)[0]
    pick, place = predict(model.eval(), prepare_observations(ep.height[:1], ep.color[:1], cfg.downsample), InferenceConfig.iterative())
    ps = cfg.pixel_size
    assert math.hypot(pick.x - ep.pick[0, 0], pick.y - ep.pick[0, 1]) <= ps
    assert math.hypot(place.x - ep.place[0, 0], place.y - ep.place[0, 1]) <= ps
    # A 2-jaw grasp at theta and theta + pi is the same grasp: predict_pick reports it in [-pi/2, pi/2],
    # and the place then comes out turned by pi too, so yaws are compared mod pi (the physical grasp).
    # Each module fits its label within half a rotation bin (bins are 10 degrees wide for both); the
    # place's yaw is the predicted pick's plus the transport's rotation, which is checked on its own.
    assert abs(math.remainder(pick.theta - ep.pick[0, 2], math.pi)) < math.radians(5)
    assert abs(math.remainder((place.theta - pick.theta) - (ep.place[0, 2] - ep.pick[0, 2]), math.pi)) < math.radians(5)


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: ModelConfig(attention="xc"), "attention"),
        (lambda: ModelConfig(transport="rr"), "transport"),
        (lambda: ModelConfig.preset("fast", crop_size=81), "crop_size"),
        (lambda: ModelConfig(crop_size=64), "crop_size"),
        (lambda: ModelConfig(width=0), "width"),
        (lambda: ModelConfig(downsample=3), "downsample"),
        (lambda: ModelConfig.preset("gpu"), "preset"),
        (lambda: TrainConfig(method="fuzzy"), "method"),
        (lambda: TrainConfig(pick_bins=0), "pick_bins"),
        (lambda: TrainConfig(batch_size=0), "batch_size"),
        (lambda: TrainConfig(lr=-1.0), "lr"),
        (lambda: TrainConfig(average_check_every=-1), "average_check_every"),
        (lambda: RotationSearch("iterative", 0, 3, 4), "n"),
        (lambda: RotationSearch("iterative", 6, 3, 1.0), "scale"),
        (lambda: RotationSearch("iterative", 6, 0, 4), "iterations"),
        (lambda: RotationSearch("random", 6), "method"),
    ],
)
def test_bad_configuration_names_the_field(make, field):
    with pytest.raises(p3.InvalidParameterError, match=f"invalid {field}"):
        make()


def test_training_resumes_and_checkpoints_are_checked(one_demo, tmp_path):
    cfg = TrainConfig(steps=2, batch_size=1)
    first = train(one_demo, tmp_path, CFG, cfg, progress=False)
    assert first.name == "step-000002.pt"
    _, before = load_checkpoint(first)
    second = train(one_demo, tmp_path, CFG, TrainConfig(steps=3, batch_size=1, snapshots=(1,)), progress=False)
    _, ckpt = load_checkpoint(second)
    assert ckpt["step"] == 3
    assert ckpt["train_seconds"] > before["train_seconds"] > 0  # the steps' time over both parts, not the last part's
    with pytest.raises(CheckpointError, match="other settings"):
        train(one_demo, tmp_path, ModelConfig.preset("tiny", transport="qr"), TrainConfig(steps=4, batch_size=1), progress=False)
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="bad.pt"):
        load_checkpoint(bad)


def _weights(model: Transporter) -> list[torch.Tensor]:
    return [p.detach().clone() for m in (model.attention, model.transport) for p in m.parameters()]


def test_the_weight_average_is_the_warmed_up_exponential_average_of_the_iterates(one_demo):
    """After each step t the average moves towards the new weights by 1 - min(ema, (1+t)/(10+t))."""
    from p3.training import LabelledSteps, TrainingState, train_step

    cfg = TrainConfig(steps=4, batch_size=1, lr=1e-2, ema=0.3)
    torch.manual_seed(0)
    state = TrainingState.new(Transporter.new(CFG), cfg)
    expected = _weights(state.model)
    data = LabelledSteps(p3.data.Demonstrations(one_demo), CFG)
    for t in range(1, 5):
        train_step(state, data, cfg, torch.device("cpu"))
        decay = min(0.3, (1 + t) / (10 + t))
        expected = [decay * e + (1 - decay) * w for e, w in zip(expected, _weights(state.model))]
    assert decay == 0.3  # the warm-up ended within these steps
    for got, want in zip(_weights(state.averaged), expected):
        torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-6)
    assert any(not torch.equal(a, w) for a, w in zip(_weights(state.averaged), _weights(state.model)))


def test_a_weight_average_is_what_the_checkpoint_loads_and_resumes_exactly(one_demo, tmp_path):
    cfg = TrainConfig(steps=4, batch_size=1, lr=1e-2, ema=0.9)
    whole = train(one_demo, tmp_path / "whole", CFG, cfg, progress=False, resume_every=None)
    train(one_demo, tmp_path / "split", CFG, TrainConfig(steps=2, batch_size=1, lr=1e-2, ema=0.9), progress=False)
    split = train(one_demo, tmp_path / "split", CFG, cfg, progress=False)
    averaged, ckpt = load_checkpoint(whole)
    last, _ = load_checkpoint(whole, averaged=False)
    for a, b in zip(_weights(averaged), _weights(load_checkpoint(split)[0])):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert any(not torch.equal(a, b) for a, b in zip(_weights(averaged), _weights(last)))
    for module in ("attention", "transport"):  # the last iterate is what the checkpoint's own keys hold
        for name, p in getattr(last, module).named_parameters():
            torch.testing.assert_close(p.detach(), ckpt[module][name], rtol=0, atol=0)
    with pytest.raises(CheckpointError, match="other settings"):  # the decay is part of the settings
        train(one_demo, tmp_path / "whole", CFG, TrainConfig(steps=5, batch_size=1, lr=1e-2, ema=0.5), progress=False)
    with pytest.raises(p3.InvalidParameterError, match="ema"):
        TrainConfig(ema=1.0)

@pytest.mark.slow
def test_a_broken_average_restarts_from_the_last_iterate_and_a_healthy_one_is_kept(one_demo, tmp_path):
    """`check_average` compares both weight sets on the training demonstrations: an average that fits
    them as well as the last iterate stays; a module whose average does far worse (here: the transport's
    average replaced by untrained weights) restarts from the last iterate, the other module untouched."""
    from p3.training import AVERAGE_TOLERANCE_MM, TrainingState, check_average

    cfg = ModelConfig.preset("tiny", transport="qr")
    train_cfg = TrainConfig(method="exact", steps=200, batch_size=2, lr=1e-3, augment=False, ema=0.9, average_check_every=0)
    ckpt = train(one_demo, tmp_path, cfg, train_cfg, progress=False)
    state = TrainingState.resume(ckpt, cfg, train_cfg, torch.device("cpu"))
    demos = p3.data.Demonstrations(one_demo)
    healthy = check_average(state, demos)
    assert [r["module"] for r in healthy] == ["attention", "transport"] and not any(r["restarted"] for r in healthy)
    kept = _weights(state.averaged)
    torch.manual_seed(1)
    state.averaged.transport.load_state_dict(Transporter.new(cfg).transport.state_dict())
    broken = {r["module"]: r for r in check_average(state, demos)}
    assert broken["transport"]["restarted"] and not broken["attention"]["restarted"]
    assert broken["transport"]["averaged_mm"] > broken["transport"]["last_mm"] + AVERAGE_TOLERANCE_MM
    for a, b in zip(state.averaged.transport.parameters(), state.model.transport.parameters()):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    for a, b in zip(state.averaged.attention.parameters(), kept):
        torch.testing.assert_close(a.detach(), b, rtol=0, atol=0)


def test_average_checks_run_on_a_fixed_schedule_are_recorded_and_resume_exactly(one_demo, tmp_path):
    import json

    cfg = TrainConfig(steps=4, batch_size=1, lr=1e-2, ema=0.9, average_check_every=2)
    whole = train(one_demo, tmp_path / "whole", CFG, cfg, progress=False, resume_every=None)
    checks = json.loads((tmp_path / "whole" / "average-checks.json").read_text())
    assert [(r["step"], r["module"]) for r in checks] == [(2, "attention"), (2, "transport"), (4, "attention"), (4, "transport")]
    train(one_demo, tmp_path / "split", CFG, TrainConfig(steps=3, batch_size=1, lr=1e-2, ema=0.9, average_check_every=2), progress=False)
    split = train(one_demo, tmp_path / "split", CFG, cfg, progress=False)
    for a, b in zip(_weights(load_checkpoint(whole)[0]), _weights(load_checkpoint(split)[0])):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert json.loads((tmp_path / "split" / "average-checks.json").read_text()) == checks


@pytest.mark.parametrize("anchor", ["crop", "pick"])
def test_moving_the_pick_within_its_pixel_moves_the_crop_anchored_place_rigidly(one_demo, anchor):
    """The crop is cut at the pick's pixel, so the network sees the same thing for every pick inside
    it: with `place_anchor="crop"` the place moves with the pick's offset turned by the transport's
    rotation (the object is carried rigidly); with "pick" it does not move at all."""
    torch.manual_seed(0)
    cfg = ModelConfig.preset("tiny", transport="qr", place_anchor=anchor)
    model = Transporter.new(cfg).eval()
    ep = p3.data.Demonstrations(one_demo)[0]
    obs = prepare_observations(ep.height[:1], ep.color[:1], cfg.downsample)
    ps = cfg.pixel_size
    (x0, _), (y0, _), _ = cfg.workspace.bounds
    col, row = math.floor((ep.pick[0, 0] - x0) / ps), math.floor((ep.pick[0, 1] - y0) / ps)
    search = InferenceConfig.iterative().place
    places = []
    for fx, fy in ((0.1, 0.2), (0.9, 0.6)):  # two picks inside the same pixel
        pick = p3.SE2(x0 + (col + fx) * ps, y0 + (row + fy) * ps, 0.3)
        places.append(predict_place(model, obs, pick, search)[0])
    a, b = places
    assert a.theta == pytest.approx(b.theta)
    turn = a.theta - 0.3
    ex, ey = 0.8 * ps, 0.4 * ps
    expected = (math.cos(turn) * ex - math.sin(turn) * ey, math.sin(turn) * ex + math.cos(turn) * ey) if anchor == "crop" else (0.0, 0.0)
    assert (b.x - a.x, b.y - a.y) == pytest.approx(expected, abs=1e-9)


def test_checkpoints_from_before_the_place_anchor_read_the_place_as_the_gripper(tmp_path):
    model = Transporter.new(CFG)
    state = {"format": p3.model.CHECKPOINT_FORMAT, "step": 0, "model": {k: v for k, v in CFG.to_dict().items() if k != "place_anchor"},
             "attention": model.attention.state_dict(), "transport": model.transport.state_dict()}
    torch.save(state, tmp_path / "old.pt")
    assert load_checkpoint(tmp_path / "old.pt")[0].cfg.place_anchor == "pick"
    assert CFG.place_anchor == "crop"
    with pytest.raises(p3.InvalidParameterError, match="invalid place_anchor"):
        ModelConfig(place_anchor="gripper")


@pytest.mark.parametrize("preset", ["paper", "cpu", "fast", "tiny"])
def test_network_pixels_are_the_core_workspace_pixels(preset):
    """The torch-side conversions (batched, differentiable) agree with the core's Workspace, which
    defines the grid once."""
    cfg = ModelConfig.preset(preset)
    ws = cfg.workspace
    assert ws.shape == cfg.image_shape
    rng = np.random.default_rng(0)
    (x0, x1), (y0, y1), _ = ws.bounds
    xy = np.stack([rng.uniform(x0, x1, 500), rng.uniform(y0, y1, 500)], axis=1)
    poses = torch.from_numpy(np.concatenate([xy, np.zeros((500, 1))], axis=1))
    np.testing.assert_array_equal(p3.networks.pixels_of(poses, ws.bounds, ws.pixel_size, cfg.image_shape).numpy(), ws.world_to_pixel(xy))
    rc = ws.world_to_pixel(xy)
    np.testing.assert_allclose(p3.networks.world_of(torch.from_numpy(rc), ws.bounds, ws.pixel_size).numpy(), ws.pixel_to_world(rc), atol=1e-12)


@pytest.mark.parametrize("transport", ["cr", "qr"])
def test_the_turned_view_is_equivariant_under_a_turn_of_the_scene(transport):
    """With the turned view, predicting on the scene turned by pi gives the prediction on the scene,
    turned by pi about the workspace centre (for any weights): the view and its turning back agree."""
    torch.manual_seed(0)
    cfg = ModelConfig.preset("tiny", transport=transport)
    model = Transporter.new(cfg).eval()
    obs = torch.rand(1, 4, *cfg.image_shape)
    turned_obs = torch.flip(obs, dims=(-2, -1))
    (x0, x1), (y0, y1), _ = cfg.workspace.bounds

    def turn(pose):
        return p3.SE2(x0 + x1 - pose.x, y0 + y1 - pose.y, pose.theta + math.pi)

    inference = InferenceConfig.iterative(4, 4, turned_view=True)
    pick, _ = predict_pick(model, obs, inference.pick, turned_view=True)
    turned_pick, _ = predict_pick(model, turned_obs, inference.pick, turned_view=True)
    expected = turn(pick)
    assert (turned_pick.x, turned_pick.y) == pytest.approx((expected.x, expected.y), abs=1e-9)
    assert p3.se2.angle_distance(turned_pick.theta, expected.theta, order=2) == pytest.approx(0.0, abs=1e-6)
    ws = cfg.workspace
    centre = ws.pixel_to_world([[7, 12]])[0]  # the gripper at a pixel centre, so that it turns onto one
    grip = p3.SE2(centre[0], centre[1], 0.4)
    place, _ = predict_place(model, obs, grip, inference.place, turned_view=True)
    turned_place, _ = predict_place(model, turned_obs, turn(grip), inference.place, turned_view=True)
    expected = turn(place)
    assert (turned_place.x, turned_place.y) == pytest.approx((expected.x, expected.y), abs=1e-9)
    assert p3.se2.angle_distance(turned_place.theta, expected.theta) == pytest.approx(0.0, abs=1e-5)
    # Without the turned view the two predictions are those of two different images.
    plain, _ = predict_place(model, obs, grip, inference.place)
    assert (plain.x, plain.y, plain.theta) != pytest.approx((place.x, place.y, place.theta))


@pytest.mark.parametrize("k", [0, 1, 2, 3, -1, 5])
def test_a_turned_pixel_is_where_the_turned_image_has_it(k):
    from p3.inference import _turned, _turned_pixels

    h, w = 5, 8
    img = torch.arange(h * w, dtype=torch.float32).view(1, 1, h, w)
    px = torch.tensor([[r, c] for r in range(h) for c in range(w)])
    turned = _turned(img, k)[0, 0]
    moved = _turned_pixels(px, (h, w), k)
    assert torch.equal(turned[moved[:, 0], moved[:, 1]], img[0, 0, px[:, 0], px[:, 1]])
    assert torch.equal(_turned(_turned(img, k), -k), img)


def test_one_quarter_view_turns_the_scene_counter_clockwise():
    """View 1 is the scene turned by +pi/2 in the world (what a crop rotated by +pi/2 shows)."""
    from p3.inference import _turned

    img = torch.zeros(1, 1, 9, 9)
    img[0, 0, 4, 4], img[0, 0, 4, 7], img[0, 0, 2, 4] = 1.0, 1.0, 0.5
    crop = rotated_crops(img, torch.tensor([[4, 4]]), torch.tensor([[math.pi / 2]]), 9)[0, 0]
    assert torch.allclose(crop, _turned(img, 1)[0], atol=1e-6)


@pytest.mark.parametrize(("transport", "attention", "subangle"), [("cr", "ic", False), ("qr", "ic", False), ("qr", "fc", True)])
@pytest.mark.parametrize("seed", [0, 1])
def test_the_four_views_are_equivariant_under_a_quarter_turn_of_the_scene(transport, attention, subangle, seed):
    """With the turned view and the quarter views (the four turns of the scene), predicting on the
    scene turned by +pi/2 gives the prediction on the scene, turned by +pi/2 about the workspace centre,
    for any weights. The turned scene lies on the workspace with its sides swapped, so a second model
    with the same weights works on it. (Float tolerance: the views are summed in another order, and
    the FFT runs on W x H instead of H x W.)"""
    torch.manual_seed(seed)
    cfg = ModelConfig.preset("tiny", transport=transport, attention=attention)
    (x0, x1), (y0, y1), (z0, z1) = cfg.workspace.bounds
    cx, cy, hx, hy = (x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 2, (y1 - y0) / 2
    swapped = ModelConfig.preset("tiny", transport=transport, attention=attention, bounds=((cx - hy, cx + hy), (cy - hx, cy + hx), (z0, z1)))
    assert swapped.image_shape == cfg.image_shape[::-1]
    model, turned_model = Transporter.new(cfg).eval(), Transporter.new(swapped).eval()
    turned_model.attention.load_state_dict(model.attention.state_dict())
    turned_model.transport.load_state_dict(model.transport.state_dict())
    obs = torch.rand(1, 4, *cfg.image_shape)
    turned_obs = torch.rot90(obs, -1, dims=(-2, -1))  # counter-clockwise in the world: rows run along y

    def turn(pose):
        return p3.SE2(cx - (pose.y - cy), cy + (pose.x - cx), pose.theta + math.pi / 2)

    views = {"turned_view": True, "quarter_views": True}
    inference = InferenceConfig.iterative(4, 4, subangle=subangle, **views)
    pick, _ = predict_pick(model, obs, inference.pick, **views)
    turned_pick, _ = predict_pick(turned_model, turned_obs, inference.pick, **views)
    expected = turn(pick)
    assert (turned_pick.x, turned_pick.y) == pytest.approx((expected.x, expected.y), abs=1e-6)
    assert p3.se2.angle_distance(turned_pick.theta, expected.theta, order=2) == pytest.approx(0.0, abs=1e-5)
    # The gripper off its pixel's centre (by less than half a pixel, so that it turns into the turned
    # pixel), so that the crop anchor's offset is turned too.
    pixel = cfg.workspace.pixel_size
    centre = cfg.workspace.pixel_to_world([[7, 12]])[0]
    grip = p3.SE2(centre[0] + 0.3 * pixel, centre[1] + 0.2 * pixel, 0.4)
    place, _ = predict_place(model, obs, grip, inference.place, **views)
    turned_place, _ = predict_place(turned_model, turned_obs, turn(grip), inference.place, **views)
    expected = turn(place)
    assert (turned_place.x, turned_place.y) == pytest.approx((expected.x, expected.y), abs=1e-6)
    assert p3.se2.angle_distance(turned_place.theta, expected.theta) == pytest.approx(0.0, abs=1e-5)
    # The turned view alone is not closed under a quarter turn: the two predictions differ.
    half, _ = predict_place(model, obs, grip, inference.place, turned_view=True)
    turned_half, _ = predict_place(turned_model, turned_obs, turn(grip), inference.place, turned_view=True)
    assert (turned_half.x, turned_half.y, turned_half.theta) != pytest.approx((turn(half).x, turn(half).y, turn(half).theta))
