"""The attention (pick) module: position logits over pixels from a ResNet43-8s, and the rotation
estimator R_pick, one convolution whose kernel covers the whole crop, scoring rotated crops at the pick
pixel. Variants: `ic` crops the observation, `fc` crops the position network's output features, so that
rotation gradients reach the position network."""

from __future__ import annotations

import torch
from torch import nn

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
