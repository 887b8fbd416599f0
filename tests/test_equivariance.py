"""The C4 backbone (`--backbone c4`): a quarter turn of the scene turns the networks' outputs, to
float tolerance, and the modules built on it turn their logits with it. Rows follow world y and
columns world x, so a counter-clockwise quarter turn in the world is `torch.rot90(x, -1)` on (rows,
cols), and pixel (r, c) of an N-row image goes to (c, N - 1 - r)."""

import math

import pytest
import torch

from p3.config import ModelConfig
from p3.model import Transporter
from p3.networks import Attention, ResNet43, Transport
from p3.networks.equivariant import C4Conv, group_pool


def turn(x: torch.Tensor, quarters: int = 1) -> torch.Tensor:
    """Counter-clockwise quarter turns in the world of (..., rows, cols) maps."""
    return torch.rot90(x, -quarters, dims=(-2, -1))


def turn_pixel(px: torch.Tensor, rows: int) -> torch.Tensor:
    """Where pixel (row, col) of a `rows`-row image goes under one counter-clockwise quarter turn."""
    return torch.stack([px[:, 1], rows - 1 - px[:, 0]], dim=1)


@pytest.fixture(autouse=True)
def _double():
    torch.manual_seed(0)
    before = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)  # so that "exact" means 1e-10, not fp32's rounding
    with torch.no_grad():
        yield
    torch.set_default_dtype(before)


def test_lifting_and_group_convolutions_turn_and_shift_their_fields():
    x = torch.randn(2, 3, 11, 13)
    lift, conv = C4Conv(3, 2, 3, padding=1, lifting=True), C4Conv(2, 5, 3, padding=1)
    y = lift(x)
    z = conv(y)
    # A quarter turn turns every channel and moves rotation g's channel to g + 1.
    shift = lambda t: torch.roll(t.view(t.shape[0], -1, 4, *t.shape[-2:]), 1, dims=2).reshape(t.shape)  # noqa: E731
    for f, out in ((lift, y), (lambda t: conv(lift(t)), z)):
        assert torch.allclose(f(turn(x)), turn(shift(out)), atol=1e-12)
    assert torch.allclose(group_pool(conv(lift(turn(x)))), turn(group_pool(z)), atol=1e-12)
    # The kernel follows the free weights at every call (what training updates), nothing cached.
    before = conv.kernel().clone()
    conv.weight.add_(1.0)
    assert torch.equal(conv.kernel(), before + 1.0)


@pytest.mark.parametrize("shape", [(33, 41), (65, 65), (17, 9), (40, 24), (64, 64), (30, 18), (33, 24), (26, 9)])
def test_the_c4_backbone_is_equivariant_on_every_side_and_the_plain_one_is_not(shape):
    # Odd sides (the query crops), even ones (the workspace images, 320 x 160, and the padded keys),
    # sides that are not multiples of 8, and odd beside even.
    x = torch.randn(1, 4, *shape)
    c4 = ResNet43(4, 3, width=0.25, skips=True, group=4)
    plain = ResNet43(4, 3, width=0.25, skips=True)
    for quarters in (1, 2, 3):
        y = c4(x)
        assert torch.allclose(c4(turn(x, quarters)), turn(y, quarters), atol=1e-10 * float(y.abs().max()))
        p = plain(x)
        assert not torch.allclose(plain(turn(x, quarters)), turn(p, quarters), atol=1e-2 * float(p.abs().max()))


def test_c4_has_a_quarter_of_the_weights_at_the_same_widths():
    plain, c4 = ResNet43(4, 1, 0.25, True), ResNet43(4, 1, 0.25, True, group=4)
    n_plain, n_c4 = (sum(p.numel() for p in net.parameters()) for net in (plain, c4))
    assert 0.2 < n_c4 / n_plain < 0.3
    with pytest.raises(ValueError, match="group"):
        ResNet43(4, 1, group=8)


@pytest.mark.parametrize("attention", ["ic", "fc"])
@pytest.mark.parametrize("n", [37, 36])
def test_pick_logits_turn_with_the_scene(attention, n):
    cfg = ModelConfig.preset("tiny", attention=attention, backbone="c4")
    module = Attention(cfg)
    obs = torch.rand(1, 4, n, n)
    px = torch.tensor([[12, 20]])
    angles = torch.tensor([[0.0, 0.3, 1.1, 2.0]])
    logits, maps = module.features(obs)
    turned_logits, turned_maps = module.features(turn(obs))
    assert torch.allclose(turned_logits, turn(logits), atol=1e-10)
    # The object's yaw grows by pi / 2: its grasp scores move along with it.
    scores = module.rotation_logits(maps, px, angles)
    turned_scores = module.rotation_logits(turned_maps, turn_pixel(px, n), angles + math.pi / 2)
    assert torch.allclose(turned_scores, scores, atol=1e-8)


@pytest.mark.parametrize("transport", ["qr", "cr"])
@pytest.mark.parametrize("n", [37, 36])  # the key network's padded sides have n's parity, the crops are odd
def test_place_logits_turn_with_the_scene(transport, n):
    cfg = ModelConfig.preset("tiny", transport=transport, backbone="c4")
    module = Transport(cfg)
    obs = torch.rand(1, 4, n, n)
    px = torch.tensor([[15, 21]])
    rotations = torch.tensor([[0.0, 0.7, math.pi / 2, 4.0]])  # between pick and place: a turn of the scene leaves them
    logits = module.logits(obs, px, rotations)
    turned = module.logits(turn(obs), turn_pixel(px, n), rotations)
    assert torch.allclose(turned, turn(logits), atol=1e-8 * float(logits.abs().max()))


@pytest.mark.parametrize("n", [37, 36])
def test_the_plain_modules_are_not_equivariant(n):
    # The same checks fail without the C4 backbone, so they test something.
    module = Transport(ModelConfig.preset("tiny", transport="qr"))
    obs, px, rotations = torch.rand(1, 4, n, n), torch.tensor([[15, 21]]), torch.tensor([[0.0, 0.7]])
    logits = module.logits(obs, px, rotations)
    assert not torch.allclose(module.logits(turn(obs), turn_pixel(px, n), rotations), turn(logits), atol=1e-2 * float(logits.abs().max()))


def test_equivariance_holds_after_training_steps_and_through_a_checkpoint(tmp_path):
    # The kernels are expanded from the free weights at every call: an update keeps the law, and a
    # saved c4 model comes back as one.
    from p3.config import TrainConfig
    from p3.data import generate
    from p3.model import load_checkpoint
    from p3.training import train

    with torch.enable_grad():
        torch.set_default_dtype(torch.float32)  # training runs in fp32
        data = generate("block-insertion-cube", 1, "train", tmp_path / "cube", render="ortho", progress=False)
        cfg = ModelConfig.preset("tiny", transport="qr", backbone="c4")
        ckpt = train(data, tmp_path / "run", cfg, TrainConfig(method="exact", steps=3, batch_size=1, lr=1e-2), progress=False, precision="fp32")
    model, saved = load_checkpoint(ckpt, averaged=False)
    assert model.cfg.backbone == "c4" and saved["step"] == 3
    net = model.attention.position.double()
    x = torch.rand(1, 4, 34, 24, dtype=torch.float64)
    y = net(x)
    assert torch.allclose(net(turn(x)), turn(y), atol=1e-10 * float(y.abs().max()))

    # A C4 checkpoint of the network before it was exact on even sides (no version) is refused, not
    # loaded into today's network, where its weights would give other logits; a plain one loads.
    from p3.model import CheckpointError

    old = {k: v for k, v in saved.items() if k != "c4_network"}
    torch.save(old, tmp_path / "old-c4.pt")
    with pytest.raises(CheckpointError, match="exact on even image sides.*train it again"):
        load_checkpoint(tmp_path / "old-c4.pt")
    plain = Transporter.new(ModelConfig.preset("tiny", transport="qr"))
    old.update(model=plain.cfg.to_dict(), attention=plain.attention.state_dict(), transport=plain.transport.state_dict())
    old.pop("attention_ema", None), old.pop("transport_ema", None)
    torch.save(old, tmp_path / "old-plain.pt")
    assert load_checkpoint(tmp_path / "old-plain.pt")[0].cfg.backbone == "resnet43"


@pytest.mark.parametrize("group", [1, 4])
@pytest.mark.parametrize("shape", [(33, 33), (32, 24)])  # odd sides subsample, even ones average pairs
def test_nhwc_inputs_stay_nhwc_through_every_block_with_either_backbone(group, shape):
    """NHWC (what bf16 and fp32 CPU training use) survives the stride-2 blocks' subsampling: a C4
    convolution reads a subsampled NHWC view as NHWC, so no block falls back to NCHW."""
    from p3.networks.backbone import Bottleneck, ResNet43

    torch.manual_seed(0)
    net = ResNet43(4, 3, 8, True, group)
    for m in net.modules():
        if isinstance(m, torch.nn.Conv2d):
            m.to(memory_format=torch.channels_last)
    nhwc = []
    for m in net.modules():
        if isinstance(m, Bottleneck):
            m.register_forward_hook(lambda m, i, o: nhwc.append(o.is_contiguous(memory_format=torch.channels_last) and not o.is_contiguous()))
    net(torch.randn(1, 4, *shape).contiguous(memory_format=torch.channels_last))
    assert len(nhwc) == 16 and all(nhwc), nhwc
