"""The pick chosen among the position's top pixels by position and rotation scores together
(`InferenceConfig.pick_candidates`): the law it follows, checked by brute force against the rotation
estimator pixel by pixel, its sub-pixel step, the four views' equivariance with it, and its settings."""

import math

import pytest
import torch

import p3
from p3.cli import _inference, build_parser
from p3.config import InferenceConfig, ModelConfig
from p3.inference import CANDIDATE_ANGLES, _vertex, infer_pick, predict_pick
from p3.model import Transporter
from p3.networks import rotated_crops

CFG = ModelConfig.preset("tiny")


@torch.no_grad()
def brute_force_scores(model, obs, pixels):
    """The joint score of each pixel, one pixel at a time: its position logit plus the log of the sum
    over CANDIDATE_ANGLES angles over [0, pi) of exp(rotation score), the scene alone."""
    logits, maps = model.attention.features(obs)
    angles = torch.tensor([[k * math.pi / CANDIDATE_ANGLES for k in range(CANDIDATE_ANGLES)]])
    return [float(logits[0, r, c] + torch.logsumexp(model.attention.rotation_logits(maps, torch.tensor([[r, c]]), angles)[0], 0)) for r, c in pixels]


def pixel_of(model, pose):
    (row, col), = model.workspace.world_to_pixel([[pose.x, pose.y]])
    return int(row), int(col)


@pytest.mark.parametrize("seed", [3, 5])  # random weights under which the joint score's best is not the position's peak
def test_the_pick_is_the_best_joint_score_among_the_top_position_pixels(seed):
    torch.manual_seed(seed)
    model = Transporter.new(CFG).eval()
    obs = torch.rand(1, 4, *CFG.image_shape)
    k = 48
    search = InferenceConfig.iterative().pick
    argmax_pick, logits = predict_pick(model, obs, search, subpixel=False)
    pick, _ = predict_pick(model, obs, search, subpixel=False, candidates=k)
    h, w = logits.shape
    top = torch.topk(logits.reshape(-1), k).indices
    pixels = [(int(i) // w, int(i) % w) for i in top]
    scores = brute_force_scores(model, obs, pixels)
    best = max(range(k), key=scores.__getitem__)
    assert best != 0
    assert pixel_of(model, pick) == pixels[best]
    assert pixel_of(model, argmax_pick) == pixels[0]  # one candidate: the position's argmax
    # Exactly K candidates: with the best one's rank as K it is just out, and the pick is the best of the rest.
    fewer, _ = predict_pick(model, obs, search, subpixel=False, candidates=best)
    assert pixel_of(model, fewer) == pixels[max(range(best), key=scores.__getitem__)]


def picks_among_eight(seed):
    """A model of random weights (`seed`), a random scene, and its picks among 8 candidates without
    and with the sub-pixel step."""
    torch.manual_seed(seed)
    model = Transporter.new(CFG).eval()
    obs = torch.rand(1, 4, *CFG.image_shape)
    search = InferenceConfig.iterative().pick
    centre, _ = predict_pick(model, obs, search, subpixel=False, candidates=8)
    refined, _ = predict_pick(model, obs, search, subpixel=True, candidates=8)
    return model, obs, centre, refined


def test_the_sub_pixel_step_is_the_parabola_of_the_joint_score():
    """The offset from the chosen pixel's centre along each axis is the vertex of the parabola through
    the joint scores of the pixel and its two neighbours (candidates or not)."""
    model, obs, centre, refined = picks_among_eight(7)  # weights whose joint score is curved along both axes at the chosen pixel
    h, w = CFG.image_shape
    row, col = pixel_of(model, centre)
    assert 0 < row < h - 1 and 0 < col < w - 1
    up, mid, down, left, right = brute_force_scores(model, obs, [(row - 1, col), (row, col), (row + 1, col), (row, col - 1), (row, col + 1)])
    size = model.workspace.pixel_size
    # Rows run along world y, columns along world x.
    assert refined.y - centre.y == pytest.approx(size * _vertex(up, mid, down), abs=1e-5 * size)
    assert refined.x - centre.x == pytest.approx(size * _vertex(left, mid, right), abs=1e-5 * size)
    assert abs(refined.y - centre.y) > 0.05 * size and abs(refined.x - centre.x) > 0.05 * size  # both axes refined


@pytest.mark.parametrize("seed", [8, 9])  # weights whose chosen pixel lies in the first row (8), the first column (9)
def test_a_pick_on_the_border_is_refined_along_the_axis_inside_the_image(seed):
    model, obs, centre, refined = picks_among_eight(seed)
    row, col = pixel_of(model, centre)
    size = model.workspace.pixel_size
    assert (row == 0) != (col == 0) and 0 < row + col
    if row == 0:
        assert refined.y == centre.y
        left, mid, right = brute_force_scores(model, obs, [(row, col - 1), (row, col), (row, col + 1)])
        assert refined.x - centre.x == pytest.approx(size * _vertex(left, mid, right), abs=1e-5 * size) and refined.x != centre.x
    else:
        assert refined.x == centre.x
        up, mid, down = brute_force_scores(model, obs, [(row - 1, col), (row, col), (row + 1, col)])
        assert refined.y - centre.y == pytest.approx(size * _vertex(up, mid, down), abs=1e-5 * size) and refined.y != centre.y


@pytest.mark.parametrize("seed", [0, 3])  # weights under which the candidates move the pick off the position peak
def test_the_four_views_with_candidates_turn_with_the_scene(seed):
    """With the four turns of the scene, the candidates' pick of the scene turned by +pi/2 is the
    scene's pick turned by +pi/2 about the workspace centre (as without candidates)."""
    torch.manual_seed(seed)
    (x0, x1), (y0, y1), (z0, z1) = CFG.workspace.bounds
    cx, cy, hx, hy = (x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 2, (y1 - y0) / 2
    swapped = ModelConfig.preset("tiny", bounds=((cx - hy, cx + hy), (cy - hx, cy + hx), (z0, z1)))
    model, turned_model = Transporter.new(CFG).eval(), Transporter.new(swapped).eval()
    turned_model.attention.load_state_dict(model.attention.state_dict())
    obs = torch.rand(1, 4, *CFG.image_shape)
    turned_obs = torch.rot90(obs, -1, dims=(-2, -1))
    inference = InferenceConfig.iterative(turned_view=True, quarter_views=True, pick_candidates=16)
    pick, _ = infer_pick(model, obs, inference)
    assert pixel_of(model, pick) != pixel_of(model, infer_pick(model, obs, InferenceConfig.iterative(turned_view=True, quarter_views=True))[0])
    turned_pick, _ = infer_pick(turned_model, turned_obs, inference)
    expected = p3.SE2(cx - (pick.y - cy), cy + (pick.x - cx), pick.theta + math.pi / 2)
    assert (turned_pick.x, turned_pick.y) == pytest.approx((expected.x, expected.y), abs=1e-6)
    assert p3.se2.angle_distance(turned_pick.theta, expected.theta, order=2) == pytest.approx(0.0, abs=1e-5)


def test_crops_of_one_image_at_several_centres_are_each_centres_crops():
    torch.manual_seed(0)
    image = torch.rand(1, 3, 20, 24)
    centres = torch.tensor([[3, 4], [10, 12], [19, 0]])
    angles = torch.rand(3, 5) * 6
    shared = rotated_crops(image, centres, angles, 7)
    one_by_one = torch.cat([rotated_crops(image, centres[i : i + 1], angles[i : i + 1], 7) for i in range(3)])
    assert torch.equal(shared, one_by_one)
    with pytest.raises(ValueError, match="2 images for 3 centres"):
        rotated_crops(image.expand(2, -1, -1, -1), centres, angles, 7)


@pytest.mark.parametrize("bad", [0, -3, True, 2.5, "4"])
def test_bad_candidate_counts_are_named(bad):
    with pytest.raises(p3.InvalidParameterError, match="pick_candidates"):
        InferenceConfig(pick_candidates=bad)


def test_the_setting_round_trips_and_old_checkpoints_read_as_one_candidate():
    inference = InferenceConfig.iterative(turned_view=True, pick_candidates=49)
    assert InferenceConfig.from_dict(inference.to_dict()) == inference
    old = inference.to_dict()
    del old["pick_candidates"]  # an inference recorded before the setting existed
    assert InferenceConfig.from_dict(old).pick_candidates == 1


def test_the_command_line_sets_candidates_over_the_recipe_and_refuses_zero():
    def resolved(*argv, base=InferenceConfig.iterative(turned_view=True, quarter_views=True, pick_candidates=49)):
        args = build_parser().parse_args(["eval", "--model", "m", "--data", "d", *argv])
        return _inference(args, base)

    assert resolved().pick_candidates == 49  # the base's (a recipe's or a checkpoint's)
    assert resolved("--inference", "discrete").pick_candidates == 49  # switching the search keeps it
    assert resolved("--pick-candidates", "1").pick_candidates == 1  # the flag over the base
    chosen = resolved("--pick-candidates", "9", base=InferenceConfig.iterative(turned_view=True, quarter_views=True))
    assert chosen.pick_candidates == 9 and chosen.quarter_views  # the rest stays the base's
    assert resolved("--inference", "discrete", "--pick-candidates", "9").pick_candidates == 9
    with pytest.raises(SystemExit, match="--pick-candidates must be at least 1"):
        resolved("--pick-candidates", "0")


@pytest.mark.parametrize("attention", ["ic", "fc"])
def test_kernel_scores_are_the_crops_scores(attention):
    """The rotation estimator read through one kernel per angle gives its scores of rotated crops,
    at the image's corners too (where crops reach into the zero padding)."""
    torch.manual_seed(0)
    cfg = ModelConfig.preset("tiny", attention=attention)
    model = Transporter.new(cfg).eval()
    h, w = cfg.image_shape
    with torch.no_grad():
        _, maps = model.attention.features(torch.rand(1, 4, h, w))
        pixels = torch.tensor([[0, 0], [h - 1, w - 1], [0, w - 1], [h // 2, w // 3]])
        angles = torch.arange(24) * (2 * math.pi / 24) + 0.1
        crops = model.attention.rotation_logits(maps, pixels, angles.expand(len(pixels), -1))
        kernels = model.attention.window_logits(maps, pixels, model.attention.rotation_kernels(angles))
    assert torch.allclose(kernels, crops, atol=1e-4 * float(crops.abs().max()))


@pytest.mark.parametrize("views", [{}, {"turned_view": True}, {"turned_view": True, "quarter_views": True}])
def test_candidate_scores_are_the_views_mean_rotation_scores(views):
    """`_joint_scorer` against `_pick_scores` (the crops' path of the rotation search) in every
    view, angle by angle: the kernels' angle indices of each view are the right ones."""
    from p3.inference import _joint_scorer, _pick_scores, _turned, _turned_pixels, view_turns

    torch.manual_seed(1)
    model = Transporter.new(CFG).eval()
    obs = torch.rand(1, 4, *CFG.image_shape)
    h, w = CFG.image_shape
    quarter = views.get("quarter_views", False)
    with torch.no_grad():
        found, logits = [], 0
        for turn in view_turns(views.get("turned_view", False), quarter):
            view_logits, maps = model.attention.features(_turned(obs, turn))
            found.append((turn, maps))
            logits = logits + _turned(view_logits, -turn)
        logits = logits[0] / len(found)
        pixels = torch.tensor([[3, 4], [30, 10], [63, 31]])
        grid = torch.arange(CANDIDATE_ANGLES).expand(len(pixels), -1) * (math.pi / CANDIDATE_ANGLES)
        rotation = sum(_pick_scores(model, maps, _turned_pixels(pixels, (h, w), turn), grid, turn, quarter) for turn, maps in found) / len(found)
        expected = logits[pixels[:, 0], pixels[:, 1]] + torch.logsumexp(rotation, dim=1)
        assert torch.allclose(_joint_scorer(model, logits, found, quarter)(pixels), expected, atol=1e-3)


@pytest.mark.parametrize("attention", ["ic", "fc"])
def test_kernel_scores_stay_fp32_under_bf16_autocast_and_inference_mode(attention):
    """`p3.Policy` infers under bf16 autocast where the processor has it, and callers may use
    torch.inference_mode: the kernels are made in fp32 regardless, so their scores of bf16 maps
    are the fp32 scores of those maps, not bf16 approximations."""
    torch.manual_seed(0)
    cfg = ModelConfig.preset("tiny", attention=attention)
    model = Transporter.new(cfg).eval()
    h, w = cfg.image_shape
    pixels = torch.tensor([[5, 5], [h // 2, w // 2]])
    angles = torch.arange(12) * (math.pi / 6)
    with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16):
        _, maps = model.attention.features(torch.rand(1, 4, h, w))
        kernels = model.attention.rotation_kernels(angles)
        scores = model.attention.window_logits(maps, pixels, kernels)
    assert kernels.dtype == torch.float32 and scores.dtype == torch.float32
    with torch.no_grad():
        exact = model.attention.rotation_logits(maps.float(), pixels, angles.expand(len(pixels), -1))
    assert torch.allclose(scores, exact, atol=1e-4 * float(exact.abs().max()))


def test_kernels_are_kept_until_the_weights_or_angles_change():
    """`rotation_kernels` keeps the last kernels for the weights and the angles: the same object while
    nothing changed, new kernels (those of the new weights) after an optimiser step, after
    `load_state_dict`, for other angles, and after a write through `.data`."""
    torch.manual_seed(0)
    model = Transporter.new(CFG).eval()
    attention = model.attention
    angles = torch.arange(12) * (math.pi / 6)
    first = attention.rotation_kernels(angles)
    assert attention.rotation_kernels(angles) is first
    attention.rotation.weight.grad = torch.randn_like(attention.rotation.weight)
    torch.optim.SGD(attention.rotation.parameters(), lr=1.0).step()
    stepped = attention.rotation_kernels(angles)
    assert not torch.allclose(stepped, first)
    assert torch.equal(stepped, attention._make_rotation_kernels(angles))
    torch.manual_seed(1)
    other = Transporter.new(CFG).eval()
    attention.load_state_dict(other.attention.state_dict())
    assert torch.equal(attention.rotation_kernels(angles), other.attention._make_rotation_kernels(angles))
    assert torch.equal(attention.rotation_kernels(angles + 0.1), other.attention._make_rotation_kernels(angles + 0.1))
    kept = attention.rotation_kernels(angles)
    with torch.no_grad():
        attention.rotation.weight.data.mul_(2)  # through .data: the version counter stays
    assert torch.allclose(attention.rotation_kernels(angles), 2 * kept)


def test_kernels_of_a_model_made_under_inference_mode_are_made_each_time():
    """Weights made under torch.inference_mode keep no version counter: their kernels are right
    and are not kept."""
    torch.manual_seed(0)
    with torch.inference_mode():
        model = Transporter.new(CFG).eval()
        angles = torch.arange(12) * (math.pi / 6)
        first = model.attention.rotation_kernels(angles)
        again = model.attention.rotation_kernels(angles)
    assert again is not first and torch.equal(again, first)
    torch.manual_seed(0)
    assert torch.allclose(first, Transporter.new(CFG).attention.rotation_kernels(angles))
