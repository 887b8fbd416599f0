"""Training labels: SE(2) augmentation moves the object and its label together, turning an object in
place turns its pick label and keeps its place label, and the places equivalent under an object's
symmetry are the core's valid places."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

import p3
from p3.config import ModelConfig, TrainConfig
from p3.model import Transporter
from p3.networks import rotated_crops
from p3.training import Batch, LabelledSteps, augment, equivalent_places, transport_loss, turn_objects
from p3.training.losses import _symmetric_transport_loss

CFG = ModelConfig(downsample=2, crop_size=33)  # 6.25 mm: an L block is 11 px across


@pytest.fixture(scope="module")
def l_demos(tmp_path_factory):
    return p3.data.Demonstrations(p3.data.generate("block-insertion-l", 3, "train", tmp_path_factory.mktemp("l"), render="ortho", progress=False))


def straightened(obs: torch.Tensor, px: torch.Tensor, theta: torch.Tensor, size: int = 21) -> torch.Tensor:
    """Height crops (B, S, S) at `px` turned back by `theta`: the object as seen from its gripper."""
    return rotated_crops(obs[:, 3:4], px, -theta[:, None], size)[:, 0, 0]


def mismatch(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Per-sample mean absolute height difference (B,), in metres."""
    return (a - b).abs().flatten(1).mean(dim=1)


def test_augmentation_moves_the_object_with_its_label(l_demos):
    data = LabelledSteps(l_demos, CFG)
    g = torch.Generator().manual_seed(0)
    index = torch.arange(len(data)).repeat(4)  # each demonstration under four random motions
    original = data.batch(index)
    moved = augment(original, g)
    assert not torch.equal(moved.pick_theta, original.pick_theta)
    phi = moved.pick_theta - original.pick_theta
    torch.testing.assert_close(moved.place_theta - original.place_theta, phi)
    reference = straightened(original.obs, original.pick_px, original.pick_theta)
    same = mismatch(straightened(moved.obs, moved.pick_px, moved.pick_theta), reference)
    flipped = mismatch(straightened(moved.obs, moved.pick_px, original.pick_theta - phi), reference)
    # Nearest-pixel sampling moves edges by up to a pixel; a wrong turn moves whole arms of the L.
    moved_any = phi.abs() > 0.3
    assert moved_any.sum() >= 4
    assert float(same.max()) < 0.004, same
    assert bool((flipped[moved_any] > 2 * same[moved_any] + 0.002).all()), (same, flipped)
    # The place label moved the same way: the slot around it turned with the scene.
    ref_place = straightened(original.obs, original.place_px, original.place_theta)
    assert float(mismatch(straightened(moved.obs, moved.place_px, moved.place_theta), ref_place).max()) < 0.004


def test_turning_an_object_in_place_turns_its_pick_label_and_keeps_its_place(l_demos):
    data = LabelledSteps(l_demos, CFG)
    g = torch.Generator().manual_seed(0)
    index = torch.arange(len(data)).repeat(4)
    original = data.batch(index)
    turned = turn_objects(original, g)
    alpha = turned.pick_theta - original.pick_theta
    assert int((alpha.abs() > 0.3).sum()) >= 4
    torch.testing.assert_close(turned.place_theta, original.place_theta)
    assert torch.equal(turned.pick_px, original.pick_px) and torch.equal(turned.place_px, original.place_px)
    # Seen from the gripper the object is the same; turned the wrong way it is not.
    reference = straightened(original.obs, original.pick_px, original.pick_theta)
    same = mismatch(straightened(turned.obs, turned.pick_px, turned.pick_theta), reference)
    wrong = mismatch(straightened(turned.obs, turned.pick_px, original.pick_theta - alpha), reference)
    moved = alpha.abs() > 0.3
    assert float(same.max()) < 0.004, same
    assert bool((wrong[moved] > 2 * same[moved] + 0.002).all()), (same, wrong)
    # The slot did not move, and nothing outside the object's disc changed.
    ref_place = straightened(original.obs, original.place_px, original.place_theta)
    assert float(mismatch(straightened(turned.obs, turned.place_px, turned.place_theta), ref_place).max()) == 0.0
    rows, cols = torch.meshgrid(torch.arange(CFG.image_shape[0]) + 0.5, torch.arange(CFG.image_shape[1]) + 0.5, indexing="ij")
    pick = original.continuous("pick")
    outside = (rows - pick[:, 0, None, None]) ** 2 + (cols - pick[:, 1, None, None]) ** 2 > original.object_radius[:, None, None] ** 2
    assert torch.equal(turned.obs.permute(1, 0, 2, 3)[:, outside], original.obs.permute(1, 0, 2, 3)[:, outside])


def test_the_object_disc_holds_the_whole_picked_object(l_demos):
    """Every raised pixel near the pick lies inside the disc that `turn_objects` turns."""
    data = LabelledSteps(l_demos, CFG)
    b = data.batch(torch.arange(len(data)))
    rows, cols = torch.meshgrid(torch.arange(CFG.image_shape[0]) + 0.5, torch.arange(CFG.image_shape[1]) + 0.5, indexing="ij")
    pick = b.continuous("pick")
    for k in range(len(data)):
        d = torch.sqrt((rows - pick[k, 0]) ** 2 + (cols - pick[k, 1]) ** 2)
        raised = b.obs[k, 3] > 0.005
        near = raised & (d < 2 * b.object_radius[k])
        assert int(near.sum()) > 20  # the L itself
        assert float(d[near].max()) < b.object_radius[k], (float(d[near].max()), float(b.object_radius[k]))


def test_equivalent_places_are_the_cores_valid_places(tmp_path):
    demos = p3.data.Demonstrations(p3.data.generate("block-insertion-cross", 4, "train", tmp_path, render="ortho", progress=False))
    env = p3.make_env("block-insertion-cross", render="ortho")
    for ep in demos:
        env.reset(ep.seed)
        i = int(ep.object_index[0])
        pick = p3.SE2(*ep.pick[0])
        valid = np.array([p.as_array() for p in env.scene.place_poses(i, pick)])
        centre = np.array([ep.scene["objects"][i][1][:2]])
        pos, rot, ok = equivalent_places(centre, ep.pick[:1], ep.place[:1], ep.symmetry[:1])
        assert ep.symmetry[0] == 4 and ok.all() and pos.shape == (1, 3, 2)
        for (x, y), a in zip(pos[0], rot[0]):
            distance = np.hypot(valid[:, 0] - x, valid[:, 1] - y)
            turn = np.abs(np.remainder(valid[:, 2] - (ep.place[0, 2] + a) + np.pi, 2 * np.pi) - np.pi)
            assert np.min(distance + turn) < 1e-9


def test_objects_without_symmetry_have_no_equivalent_places():
    pos, rot, ok = equivalent_places(np.zeros((2, 2)), np.zeros((2, 3)), np.ones((2, 3)), np.array([1, 0]))
    assert pos.shape == (2, 0, 2) and ok.shape == (2, 0)


class SureTransport(torch.nn.Module):
    """A transport that puts all its mass on one turn (radians, mod 2 pi) at one pixel."""

    def __init__(self, shape: tuple[int, int], turn: float, pixel: tuple[int, int]) -> None:
        super().__init__()
        self.shape, self.turn, self.pixel = shape, turn, pixel

    def logits(self, obs, pick_px, rotations):
        out = torch.full((obs.shape[0], rotations.shape[1], *self.shape), -50.0)
        off = torch.remainder(rotations - self.turn + math.pi, 2 * math.pi) - math.pi
        for bi, ri in (off.abs() < 1e-4).nonzero().tolist():
            out[bi, ri, self.pixel[0], self.pixel[1]] = 50.0
        return out


def one_place(shape, place_px, place_theta, equivalent_px, equivalent_rotations, equivalent_valid) -> Batch:
    """One sample picked at angle 0, with its equivalent places (J of them)."""
    return Batch(
        obs=torch.zeros(1, 4, *shape),
        pick_px=torch.tensor([[30, 16]]),
        place_px=torch.tensor([place_px]),
        pick_theta=torch.zeros(1),
        place_theta=torch.tensor([place_theta]),
        equivalent_px=torch.tensor([equivalent_px]),
        equivalent_rotations=torch.tensor([equivalent_rotations]),
        equivalent_valid=torch.tensor([equivalent_valid]),
    )


@pytest.mark.parametrize("method", ["discrete", "exact"])
def test_symmetric_labels_reward_every_equivalent_place(method):
    """A transport whose logits put all mass on one equivalent place (not the demonstrated one) has a
    low loss with symmetric labels and a high one without."""
    cfg = ModelConfig.preset("tiny")
    other = (20, 5)
    delta = math.radians(40.0)  # on a bin of 36, so that +90 degrees is one too
    model = Transporter.new(cfg)
    model.transport = SureTransport(cfg.image_shape, delta + math.pi / 2, other)  # the demonstrated turn + 90 degrees, at its pixel
    batch = one_place(cfg.image_shape, (10, 12), delta, [other, (0, 0), (0, 1)], [math.pi / 2, math.pi, 3 * math.pi / 2], [True, True, True])
    g = torch.Generator().manual_seed(0)
    symmetric = transport_loss(model, batch, TrainConfig(method=method, symmetric_labels=True, place_bins=36), g)
    plain = transport_loss(model, batch, TrainConfig(method=method, place_bins=36), g)
    # Plain labels: at best no better than a uniform guess over (rotation, pixel), log(R H W) > 10.
    assert float(symmetric) < 1.0 and float(plain) > 10.0


@pytest.mark.parametrize("method", ["discrete", "exact"])
def test_with_symmetric_labels_an_object_without_symmetry_trains_as_without_them(method):
    """Data with symmetric objects gives every step equivalent places; where none is valid (the
    object has no symmetry) the loss is the plain one, soft position labels and negatives alike."""
    cfg = ModelConfig.preset("tiny", place_anchor="crop")
    h, w = cfg.image_shape
    torch.manual_seed(0)
    model = Transporter.new(cfg)
    batch = Batch(
        obs=torch.rand(1, 4, h, w),
        pick_px=torch.tensor([[30, 16]]),
        place_px=torch.tensor([[10, 12]]),
        pick_theta=torch.tensor([0.3]),
        place_theta=torch.tensor([1.2]),
        equivalent_px=torch.zeros(1, 3, 2, dtype=torch.long),
        equivalent_rotations=torch.tensor([[2 * math.pi, 4 * math.pi, 6 * math.pi]]),
        equivalent_valid=torch.zeros(1, 3, dtype=torch.bool),
    )
    tc = dict(method=method, place_negatives=11, position_sigma=0.5)
    symmetric = transport_loss(model, batch, TrainConfig(symmetric_labels=True, **tc), torch.Generator().manual_seed(2))
    plain = transport_loss(model, batch, TrainConfig(**tc), torch.Generator().manual_seed(2))
    assert torch.equal(symmetric, plain)
    batch.equivalent_valid[0, 0] = True  # one valid equivalent place: the symmetric loss
    cfg = TrainConfig(symmetric_labels=True, **tc)
    chosen = transport_loss(model, batch, cfg, torch.Generator().manual_seed(2))
    assert torch.equal(chosen, _symmetric_transport_loss(model, batch, cfg, torch.Generator().manual_seed(2))) and not torch.equal(chosen, plain)


def test_an_object_of_lower_order_than_the_data_reaches_zero_loss_with_exact_training():
    """In data of order-4 objects an order-2 one has equivalents j = 1..3 of which j = 2 and 3 are
    invalid and repeat its own turns (2 pi, 3 pi): they must leave the softmax, or a transport that
    is sure of the right place could not score better than log 2."""
    cfg = ModelConfig.preset("tiny")
    target, delta = (10, 12), 0.7
    model = Transporter.new(cfg)
    model.transport = SureTransport(cfg.image_shape, delta, target)  # the demonstrated turn at the demonstrated pixel
    batch = one_place(cfg.image_shape, target, delta, [(20, 5), target, (20, 5)], [math.pi, 2 * math.pi, 3 * math.pi], [True, False, False])
    loss = transport_loss(model, batch, TrainConfig(method="exact", symmetric_labels=True, place_negatives=11), torch.Generator().manual_seed(0))
    assert float(loss) < 1e-6


def test_the_crop_anchored_place_label_is_where_the_object_motion_takes_the_crop_centre(l_demos):
    """With `place_anchor="crop"` the transport's label is where the rigid motion pick -> place of
    the gripper takes the centre of the pick's pixel (where the query crop is cut): the place composed
    with the inverse pick, applied to that point. Checked in world coordinates through the core's SE(2)
    after random augmentation (which puts picks anywhere within their pixels)."""
    from p3.se2 import compose, inverse, transform_points
    from p3.training import crop_centre_offset

    data = LabelledSteps(l_demos, CFG)
    batch = augment(data.batch(torch.arange(len(data)).repeat(8)), torch.Generator().manual_seed(3))
    ps = CFG.pixel_size
    (x0, _), (y0, _), _ = CFG.workspace.bounds

    def world(rc: torch.Tensor) -> np.ndarray:  # continuous (row, col) -> (x, y)
        return np.stack([x0 + rc[:, 1].double().numpy() * ps, y0 + rc[:, 0].double().numpy() * ps], axis=1)

    pick = np.concatenate([world(batch.continuous("pick")), batch.pick_theta.double().numpy()[:, None]], axis=1)
    place = np.concatenate([world(batch.continuous("place")), batch.place_theta.double().numpy()[:, None]], axis=1)
    centre = world(batch.pick_px.to(torch.float32) + 0.5)
    offset = (batch.pick_px.to(torch.float32) + 0.5 - batch.continuous("pick")).abs()
    assert offset.max() > 0.4 and offset.min() < 0.1  # the picks really lie all over their pixels
    label = world(batch.continuous("place") + crop_centre_offset(batch, batch.place_theta - batch.pick_theta))
    motion = compose(place, inverse(pick))
    expected = np.stack([transform_points(m, c[None])[0] for m, c in zip(motion, centre)])
    np.testing.assert_allclose(label, expected, atol=1e-4 * ps)  # float32 pixels


def _to_set(batch: Batch) -> torch.Tensor:
    """Each sample's distance in pixels from its pick label to the nearest point of its grasp set."""
    d = torch.linalg.norm(batch.pick_set_rc - batch.continuous("pick")[:, None], dim=-1)
    return torch.where(batch.pick_set_valid, d, torch.inf).min(dim=1).values


def test_the_grasp_set_holds_the_demonstrated_pick_and_moves_with_it(l_demos):
    """The pick labels of `pick_labels="grasp-set"`: the picked object's grasp segments, sampled; the
    oracle's pick is one of their points, and augmentation and turning the object keep it so."""
    from p3.training.labels import GRASP_SET_SPACING

    data = LabelledSteps(l_demos, CFG)
    original = data.batch(torch.arange(len(data)).repeat(4))
    g = torch.Generator().manual_seed(0)
    for batch in (original, augment(original, g), turn_objects(original, g)):
        assert bool((_to_set(batch) <= GRASP_SET_SPACING / 2 + 1e-3).all()), _to_set(batch)
        # Every grasp centre lies on the object: the height there is the block's (40 mm), wherever
        # the scene or the object was turned.
        px = torch.floor(batch.pick_set_rc).long()
        rows = px[..., 0].clamp(0, batch.obs.shape[2] - 1)
        cols = px[..., 1].clamp(0, batch.obs.shape[3] - 1)
        heights = batch.obs[torch.arange(len(px))[:, None], 3, rows, cols]
        assert bool((heights[batch.pick_set_valid] > 0.035).all())
    # The L's four segments, one of which the oracle picked: most of the set is elsewhere.
    assert int(original.pick_set_valid[0].sum()) >= 4 * 2
    spread = torch.linalg.norm(original.pick_set_rc[0][original.pick_set_valid[0]] - original.continuous("pick")[0], dim=-1)
    assert float(spread.max()) > 3.0


def test_a_grasp_set_label_is_the_mean_of_its_points_labels():
    from p3.training.labels import position_targets, set_targets

    rc = torch.tensor([[[3.2, 4.7], [10.5, 2.5], [99.0, 99.0]]])
    valid = torch.tensor([[True, True, False]])  # the third point is padding
    target = set_targets(rc, valid, 16, 12, 0.5)
    torch.testing.assert_close(target.sum(1), torch.ones(1))
    torch.testing.assert_close(target, (position_targets(rc[0, :1], 16, 12, 0.5) + position_targets(rc[0, 1:2], 16, 12, 0.5)) / 2)


def test_an_unknown_kind_of_pick_label_is_named():
    with pytest.raises(p3.InvalidParameterError, match="pick_labels"):
        TrainConfig(pick_labels="everywhere")


def test_grasp_set_labels_change_the_attentions_position_loss_alone(l_demos):
    from torch.nn import functional as F

    from p3.training.labels import position_targets, set_targets
    from p3.training.losses import attention_loss

    torch.manual_seed(0)
    model = Transporter.new(CFG)
    batch = LabelledSteps(l_demos, CFG).batch(torch.arange(3))
    losses = {}
    for labels in ("demonstrated", "grasp-set"):
        cfg = TrainConfig(method="exact", position_sigma=0.5, pick_labels=labels)
        with torch.no_grad():
            losses[labels] = float(attention_loss(model, batch, cfg, torch.Generator().manual_seed(0)))
    with torch.no_grad():
        logits = model.attention.features(batch.obs)[0].reshape(3, -1).float()
    h, w = CFG.image_shape
    by_set = F.cross_entropy(logits, set_targets(batch.pick_set_rc, batch.pick_set_valid, h, w, 0.5))
    by_pick = F.cross_entropy(logits, position_targets(batch.continuous("pick"), h, w, 0.5))
    assert losses["grasp-set"] - losses["demonstrated"] == pytest.approx(float(by_set - by_pick), abs=1e-4)
    assert abs(float(by_set - by_pick)) > 1e-3  # the two labels differ
