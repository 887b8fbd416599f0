"""Group convolutions over C4 (rotations by multiples of 90 degrees) on the pixel grid: a rotated
scene gives rotated features by construction, exactly, since a quarter turn maps pixels onto pixels.

A C4 feature map holds `fields` regular fields: 4 channels per field, one per rotation g (channel
4 * field + g). A quarter turn of the scene turns every channel and moves channel g to g + 1 (mod 4).
The layers keep that law: the lifting convolution reads scalar channels (the observation) and applies
its kernels turned by each g; the group convolution also shifts its kernels' input fields cyclically;
group pooling (the mean over g) gives scalar channels that turn with the scene and nothing else.

The kernels are assembled from the free weights at every call, so training updates the free
weights only and the expanded kernel runs through the ordinary (oneDNN, cuDNN) convolution: at the
same number of tensor channels a C4 network costs what a plain one costs and has a quarter of its
weights. A whole network is exact on any image sides when its stride-2 stages and upsamplings are
symmetric about the image centre (`p3.networks.backbone.halve` and `double`)."""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

ORDER = 4  # the rotations of C4

__all__ = ["ORDER", "C4Conv", "expand", "group_pool"]


class C4Conv(nn.Module):
    """Convolution from `cin` fields (or `cin` scalar channels when `lifting`) to `cout` regular C4
    fields: (B, cin * 4 or cin, H, W) -> (B, cout * 4, H', W'). One bias per output field."""

    def __init__(self, cin: int, cout: int, kernel_size: int, stride: int = 1, padding: int = 0, lifting: bool = False) -> None:
        super().__init__()
        self.lifting, self.stride, self.padding = lifting, stride, padding
        shape = (cout, cin, kernel_size, kernel_size) if lifting else (cout, cin, ORDER, kernel_size, kernel_size)
        self.weight = nn.Parameter(torch.empty(shape))
        self.bias = nn.Parameter(torch.zeros(cout))
        nn.init.xavier_uniform_(self.weight)  # fans of the expanded kernel: the group axis counts as receptive field

    def kernel(self) -> torch.Tensor:
        """The expanded kernel (cout * 4, cin * 4 or cin, k, k), see `expand`. (Rolls and turns: a
        precomputed gather measured 1.8x slower with its scatter-add backward.)"""
        return expand(self.weight, self.lifting)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        bias = self.bias.repeat_interleave(ORDER)
        kernel = self.kernel()
        if x.is_contiguous(memory_format=torch.channels_last) and not x.is_contiguous():
            kernel = kernel.contiguous(memory_format=torch.channels_last)  # NHWC throughout, as bf16 on AMX wants
        return F.conv2d(x, kernel, bias, self.stride, self.padding)

    def extra_repr(self) -> str:
        cout, cin, k = self.weight.shape[0], self.weight.shape[1], self.weight.shape[-1]
        return f"{cin} {'scalar channels' if self.lifting else 'fields'} -> {cout} fields, kernel {k}, stride {self.stride}, lifting={self.lifting}"


def expand(weight: torch.Tensor, lifting: bool) -> torch.Tensor:
    """The kernel (cout * 4, cin * 4 or cin, k, k) of free weights (cout, cin[, 4], k, k): output
    rotation g applies the free kernel turned by g quarter turns, its input fields' rotations shifted
    by g."""
    turned = []
    for g in range(ORDER):
        w = weight if lifting else torch.roll(weight, shifts=g, dims=2)
        turned.append(torch.rot90(w, -g, dims=(-2, -1)))  # g counter-clockwise quarter turns in the world (rows: y, cols: x)
    w = torch.stack(turned, dim=1)  # (cout, 4, cin[, 4], k, k)
    return w.reshape(w.shape[0] * ORDER, -1, *w.shape[-2:])


def group_pool(x: torch.Tensor) -> torch.Tensor:
    """(B, fields * 4, H, W) -> (B, fields, H, W): the mean over the rotations, a scalar per field."""
    b, c, h, w = x.shape
    return x.reshape(b, c // ORDER, ORDER, h, w).mean(dim=2)


def fields(channels: int) -> int:
    """Regular fields for about `channels` tensor channels (at least one)."""
    return max(1, int(math.floor(channels / ORDER)))
