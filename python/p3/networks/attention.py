"""The attention (pick) module: position logits over pixels from a ResNet43-8s, and the rotation
estimator R_pick, one convolution whose kernel covers the whole crop, scoring rotated crops at the pick
pixel. Variants: `ic` crops the observation, `fc` crops the position network's output features, so that
rotation gradients reach the position network."""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

from ..config import ModelConfig
from .backbone import InputNorm, ResNet43
from .geometry import rotated_crops


class Attention(nn.Module):
    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.norm = InputNorm()
        out = cfg.fc_channels if cfg.attention == "fc" else 1
        self.position = ResNet43(4, out, cfg.width, cfg.skips, cfg.group)
        crop_channels = cfg.fc_channels if cfg.attention == "fc" else 4
        self.rotation = nn.Conv2d(crop_channels, 1, cfg.crop_size)

    def features(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, 4, H, W) observation -> position logits (B, H, W) and the maps crops are taken from."""
        x = self.norm(obs)
        out = self.position(x)  # (B, out, H, W)
        maps = out if self.cfg.attention == "fc" else x
        return out[:, 0], maps

    def rotation_logits(self, maps: torch.Tensor, pixels: torch.Tensor, angles: torch.Tensor) -> torch.Tensor:
        """Scores (B, R) of the crops at `pixels` (B, 2) rotated by -angles (B, R): the score of angle
        phi says how well the object looks grasped at gripper yaw phi."""
        crops = rotated_crops(maps, pixels, -angles, self.cfg.crop_size)  # (B, R, C, S, S)
        b, r = angles.shape
        return self.rotation(crops.flatten(0, 1)).view(b, r)

    def rotation_kernels(self, angles: torch.Tensor) -> torch.Tensor:
        """One kernel (R, C, W, W) per angle of `angles` (R,) over the window `rotated_crops` samples a
        crop from (W = the crop's side times sqrt 2): the crop sampling's adjoint applied to the rotation
        estimator's weights. The estimator is linear in the crop and the crop in its window, so the
        window's product with an angle's kernel, plus the bias, is `rotation_logits` at that angle.
        Always fp32, outside autocast and inference mode (bf16 angles alone would be 0.9 degrees off).
        Kept for the weights and the angles: inference asks for the same kernels at every pick, and
        they cost most of a pick among candidates. An optimiser step, `load_state_dict`, a write
        through `.data` (which keeps the version counter) or a new weight tensor makes them anew."""
        key = _kernel_key(self.rotation.weight, angles)
        cached = getattr(self, "_kernel_cache", None)
        if key is not None and cached is not None and cached[0] == key:
            return cached[1]
        kernels = self._make_rotation_kernels(angles)
        if key is not None:
            self._kernel_cache = (key, kernels)
        return kernels

    def _make_rotation_kernels(self, angles: torch.Tensor) -> torch.Tensor:
        s = self.cfg.crop_size
        big = int(math.ceil(s * math.sqrt(2.0))) | 1
        r = angles.shape[0]
        with torch.inference_mode(False), torch.enable_grad(), torch.autocast(self.rotation.weight.device.type, enabled=False):
            weight = self.rotation.weight[0].detach().float().clone()  # a normal tensor even from weights made under inference mode
            blank = torch.zeros(r, weight.shape[0], big, big, device=weight.device, requires_grad=True)
            centre = torch.full((r, 2), big // 2, device=weight.device)
            crops = rotated_crops(blank, centre, -angles.float().clone()[:, None], s)[:, 0]  # (R, C, S, S)
            (kernels,) = torch.autograd.grad((crops * weight).sum(), blank)
        return kernels

    def window_logits(self, maps: torch.Tensor, pixels: torch.Tensor, kernels: torch.Tensor) -> torch.Tensor:
        """The rotation scores (B, R) of one map (1, C, H, W) at `pixels` (B, 2) for the angles of
        `kernels` (`rotation_kernels`): one product of each pixel's window with every kernel, in fp32."""
        big = kernels.shape[-1]
        pad = big // 2
        with torch.autocast(maps.device.type, enabled=False):
            padded = F.pad(maps[0].float().contiguous(), (pad, pad, pad, pad))
            idx = torch.arange(big, device=maps.device)
            rows = pixels[:, 0].long()[:, None] + idx
            cols = pixels[:, 1].long()[:, None] + idx
            windows = padded[:, rows[:, :, None], cols[:, None, :]].permute(1, 0, 2, 3)  # (B, C, W, W)
            return windows.flatten(1) @ kernels.float().flatten(1).T + self.rotation.bias.float()


def _kernel_key(weight: torch.Tensor, angles: torch.Tensor) -> tuple | None:
    """What `rotation_kernels` depend on: the weight tensor (its identity, storage and in-place version
    counter, and two sums of its values, since writes through `.data` and fused optimisers leave the
    counter as it was) and the angles' values. None where the weight keeps no version counter (one
    made under `torch.inference_mode`): such kernels are not kept."""
    try:
        version = weight._version
    except RuntimeError:
        return None
    w = weight.detach().double()
    sums = tuple(torch.stack([w.sum(), w.square().sum()]).tolist())
    return (id(weight), weight.data_ptr(), version, sums, weight.dtype, str(angles.device), angles.detach().float().cpu().numpy().tobytes())
