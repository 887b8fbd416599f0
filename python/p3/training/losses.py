"""The two modules' losses: cross-entropy of the pick position and rotation (`attention_loss`) and of
the place over (rotation, row, col) (`transport_loss`), for the discrete method (rotation bins) and
the exact one (the label's exact rotation against random negatives); symmetric labels where the
object's order is known.

Every tensor a loss builds follows the device of the batch, so one code path trains on the CPU, on CUDA
and on any other device torch has."""

from __future__ import annotations

import math

import torch
from torch.nn import functional as F

from .._core import InvalidParameterError
from ..config import TrainConfig
from ..model import Transporter
from .labels import GRASP_SET_SPACING, Batch, _floor_pixels, _pixel_targets, _place_label, crop_centre_offset, position_targets, set_targets

TAU = 2 * math.pi


def _position_loss(logits: torch.Tensor, batch: Batch, which: str, sigma: float) -> torch.Tensor:
    """Cross-entropy of position logits (B, H, W) against the label: one-hot at its pixel (sigma = 0,
    as in Transporter Networks) or soft around its continuous position."""
    b, h, w = logits.shape
    flat = logits.reshape(b, h * w).float()
    if sigma == 0:
        px = batch.pick_px if which == "pick" else batch.place_px
        return F.cross_entropy(flat, _pixel_targets(px, w))
    return F.cross_entropy(flat, position_targets(batch.continuous(which), h, w, sigma))



def _negatives(label: torch.Tensor, count: int, period: float, cfg: TrainConfig, generator: torch.Generator) -> torch.Tensor:
    """(B, count) random rotations in [0, period): `cfg.near_negatives` of them 1 degree to
    `cfg.near_negative_deg` to either side of `label` (B,), the rest anywhere."""
    b, dev = label.shape[0], label.device
    # The generator lives on the CPU; its draws go to the label's device before anything else.
    anywhere = torch.rand(b, count - cfg.near_negatives, generator=generator).to(dev) * period
    if not cfg.near_negatives:
        return anywhere
    lo, hi = math.radians(1.0), math.radians(cfg.near_negative_deg)
    offset = lo + torch.rand(b, cfg.near_negatives, generator=generator).to(dev) * (hi - lo)
    side = torch.rand(b, cfg.near_negatives, generator=generator).to(dev).lt(0.5).to(label.dtype) * 2 - 1
    near = torch.remainder(label[:, None] + side * offset, period)
    near = torch.where(near >= period, near - period, near)  # fp32 rounds a tiny negative's remainder up to the period
    return torch.cat([anywhere, near], dim=1)


def attention_loss(model: Transporter, batch: Batch, cfg: TrainConfig, generator: torch.Generator) -> torch.Tensor:
    """Cross-entropy of the pick position over pixels plus that of the pick rotation: over `pick_bins`
    bins spanning pi (discrete), or over the exactly rotated crop and `pick_negatives` random ones (exact)."""
    logits, maps = model.attention.features(batch.obs)  # (B, H, W)
    b, h, w = logits.shape
    dev = logits.device
    if cfg.pick_labels == "grasp-set":
        if batch.pick_set_rc is None:
            raise InvalidParameterError("pick_labels='grasp-set' needs the picked objects' shapes and poses, which recordings without a scene do not have; train with 'demonstrated'")
        # One-hot labels have no sub-pixel form: a set's points are Gaussians of half a pixel at least.
        target = set_targets(batch.pick_set_rc, batch.pick_set_valid, h, w, cfg.position_sigma or GRASP_SET_SPACING)
        empty = ~batch.pick_set_valid.any(1)  # an object without segments (the ring) or out of the image: its demonstrated pick
        if empty.any():
            target[empty] = position_targets(batch.continuous("pick")[empty], h, w, cfg.position_sigma or GRASP_SET_SPACING)
        position = F.cross_entropy(logits.reshape(b, h * w).float(), target)
    else:
        position = _position_loss(logits, batch, "pick", cfg.position_sigma)
    theta = torch.remainder(batch.pick_theta, math.pi)  # the 2-jaw gripper: angles mod pi
    if cfg.method == "discrete":
        n = cfg.pick_bins
        angles = (torch.arange(n, dtype=torch.float32, device=dev) * math.pi / n).expand(b, n)
        target = torch.round(theta / (math.pi / n)).long() % n
    else:
        # The generator lives on the CPU; its draws follow the batch to its device.
        negatives = _negatives(theta, cfg.pick_negatives, math.pi, cfg, generator)
        angles = torch.cat([theta[:, None], negatives], dim=1)
        target = torch.zeros(b, dtype=torch.long, device=dev)
    scores = model.attention.rotation_logits(maps, batch.pick_px, angles).float()
    return position + F.cross_entropy(scores, target)


def transport_loss(model: Transporter, batch: Batch, cfg: TrainConfig, generator: torch.Generator) -> torch.Tensor:
    """Cross-entropy over (rotation, row, col) of the place: the rotations are `place_bins` bins spanning
    2*pi (discrete), or the exact rotation from pick to place and `place_negatives` random ones (exact).
    With `cfg.symmetric_labels` (and a batch that carries its equivalent places) see
    `_symmetric_transport_loss`; a batch none of whose objects has symmetry (a kit's asymmetric
    shapes among symmetric ones) trains as without them, soft position labels and negatives alike
    (in a larger batch that mixes them, the asymmetric rows take the symmetric loss with no
    equivalents: one-hot positions, negatives 5 degrees from the label)."""
    if cfg.symmetric_labels and batch.equivalent_px is not None and batch.equivalent_px.shape[1] > 0 and bool(batch.equivalent_valid.any()):
        return _symmetric_transport_loss(model, batch, cfg, generator)
    b, _, h, w = batch.obs.shape
    dev = batch.obs.device
    delta = torch.remainder(batch.place_theta - batch.pick_theta, TAU)
    if cfg.method == "discrete":
        n = cfg.place_bins
        rotations = (torch.arange(n, dtype=torch.float32, device=dev) * TAU / n).expand(b, n)
        bins = torch.round(delta / (TAU / n)).long() % n
    else:
        negatives = _negatives(delta, cfg.place_negatives, TAU, cfg, generator)
        rotations = torch.cat([delta[:, None], negatives], dim=1)
        bins = torch.zeros(b, dtype=torch.long, device=dev)
    logits = model.transport.logits(batch.obs, batch.pick_px, rotations).float()  # (B, R, H, W)
    r = rotations.shape[1]
    place_rc, place_px = _place_label(model, batch, delta)
    if cfg.position_sigma == 0:
        target = bins * h * w + _pixel_targets(place_px, w)
        return F.cross_entropy(logits.reshape(b, r * h * w), target)
    # The label's rotation, softly at the place: -sum q log p over that rotation's pixels.
    log_p = torch.log_softmax(logits.reshape(b, r * h * w), dim=1).view(b, r, h * w)
    at_rotation = log_p[torch.arange(b, device=dev), bins]  # (B, H * W)
    q = position_targets(place_rc, h, w, cfg.position_sigma)
    return -(q * at_rotation).sum(dim=1).mean()


def _symmetric_transport_loss(model: Transporter, batch: Batch, cfg: TrainConfig, generator: torch.Generator) -> torch.Tensor:
    """The transport's cross-entropy when every place equivalent under the object's symmetry is a
    correct answer: the probability of all of them together is maximised (-log of their sum). Discrete:
    the bin of each equivalent rotation at its own place pixel. Exact: the J equivalent rotations join the
    demonstrated one as positives, and the negatives (`place_negatives` - J of them, so the cost is
    unchanged) are drawn at least 5 degrees from every positive, except `cfg.near_negatives` of them,
    1 degree to `cfg.near_negative_deg` from one."""
    b, _, h, w = batch.obs.shape
    dev = batch.obs.device
    delta = torch.remainder(batch.place_theta - batch.pick_theta, TAU)
    eq_rot = torch.remainder(delta[:, None] + batch.equivalent_rotations, TAU)  # (B, J)
    j = eq_rot.shape[1]
    positives_px = torch.cat([batch.place_px[:, None], batch.equivalent_px], dim=1)  # (B, 1 + J, 2)
    if model.cfg.place_anchor == "crop":
        # Each positive moved to where the crop's centre goes under its own turn (equivalent places are
        # known to the pixel only, so the shift is added to their pixels' centres).
        turns = torch.cat([delta[:, None], eq_rot], dim=1)  # (B, 1 + J)
        rc = torch.cat([batch.continuous("place")[:, None], batch.equivalent_px.to(torch.float32) + 0.5], dim=1) + crop_centre_offset(batch, turns)
        positives_px = _floor_pixels(rc, h, w)
    valid = torch.cat([torch.ones(b, 1, dtype=torch.bool, device=dev), batch.equivalent_valid], dim=1)
    if cfg.method == "discrete":
        n = cfg.place_bins
        rotations = (torch.arange(n, dtype=torch.float32, device=dev) * TAU / n).expand(b, n)
        bins = torch.round(torch.cat([delta[:, None], eq_rot], dim=1) / (TAU / n)).long() % n  # (B, 1 + J)
    else:
        margin = math.radians(5.0)
        # Positives repeat with the period 2*pi / k (the first equivalent rotation; 2*pi for an object
        # without symmetry); a negative is an offset in [margin, period - margin] from the demonstrated
        # rotation plus a random whole number of periods.
        period = torch.where(batch.equivalent_rotations[:, 0] > 0, batch.equivalent_rotations[:, 0], torch.full((b,), TAU, device=dev))
        count = max(cfg.place_negatives - j, 1)
        near = min(cfg.near_negatives, count)
        u = torch.rand(b, count - near, generator=generator).to(dev)
        offset = margin + u * (period[:, None] - 2 * margin)
        if near:
            # Near negatives go inside the margin, 1 degree to `near_negative_deg` to either side of a
            # positive (never past half the period, where the next positive's side begins): the turns
            # the margin leaves untaught are where the transport's lost attempts are (RESULTS.md).
            lo = math.radians(1.0)
            hi = torch.clamp(period / 2 - lo, max=math.radians(cfg.near_negative_deg))[:, None]
            gap = lo + torch.rand(b, near, generator=generator).to(dev) * (hi - lo)
            side = torch.rand(b, near, generator=generator).to(dev).lt(0.5).to(gap.dtype) * 2 - 1
            offset = torch.cat([offset, side * gap], dim=1)
        copies = torch.floor(torch.rand(b, count, generator=generator).to(dev) * torch.round(TAU / period)[:, None])
        negatives = torch.remainder(delta[:, None] + offset + copies * period[:, None], TAU)
        rotations = torch.cat([delta[:, None], eq_rot, negatives], dim=1)
        bins = torch.arange(1 + j, device=dev).expand(b, 1 + j)
    logits = model.transport.logits(batch.obs, batch.pick_px, rotations).float()  # (B, R, H, W)
    r = rotations.shape[1]
    if cfg.method != "discrete":
        # An object of lower order than the data's highest has invalid equivalents whose turns repeat
        # its valid ones (2*pi*j/k for j >= k): out of the softmax, or they would cap its positives.
        scored = torch.cat([valid, torch.ones(b, r - 1 - j, dtype=torch.bool, device=dev)], dim=1)
        logits = logits.masked_fill(~scored[:, :, None, None], -math.inf)
    log_p = torch.log_softmax(logits.reshape(b, r * h * w), dim=1)
    targets = bins * h * w + _pixel_targets(positives_px.reshape(-1, 2), w).view(b, 1 + j)
    picked = log_p.gather(1, targets).masked_fill(~valid, -math.inf)
    return -torch.logsumexp(picked, dim=1).mean()

