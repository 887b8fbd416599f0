"""Stand-in networks for the tests: layers whose output is known exactly."""

from __future__ import annotations

import torch


class Channel(torch.nn.Module):
    """A network that outputs one channel of its input: (B, C, H, W) -> (B, 1, H, W)."""

    def __init__(self, channel: int) -> None:
        super().__init__()
        self.channel = channel

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x[:, self.channel : self.channel + 1]
