"""The ResNet43-8s hourglass FCN of Transporter Networks: bottleneck residual blocks, three stride-2
stages down to 1/8 resolution, three bilinear x2 upsamplings back, no batch norm; with a width
multiplier and optional skip connections. Input and output: (B, C, H, W); sizes that are not multiples
of 8 are padded inside.

Skip connections add each encoder stage's output to the decoder's input at the same resolution (the
channel counts already match, so no parameters are added). Without them every output pixel is decoded
from the 1/8-resolution bottleneck, and the transport's key and query features, which must match an
object's orientation to its slot's, memorise the training arrangements instead of matching local shape
(RESULTS.md, "Why the transport learned no place rotation")."""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F


class Bottleneck(nn.Module):
    """1x1 -> 3x3 -> 1x1 convolutions with a residual shortcut (a 1x1 projection when the shape
    changes). ReLU after each convolution and the sum, except after the last block of the network."""

    def __init__(self, cin: int, filters: tuple[int, int, int], stride: int = 1, final_relu: bool = True) -> None:
        super().__init__()
        f1, f2, f3 = filters
        self.conv1 = nn.Conv2d(cin, f1, 1, stride=stride)
        self.conv2 = nn.Conv2d(f1, f2, 3, padding=1)
        self.conv3 = nn.Conv2d(f2, f3, 1)
        self.shortcut = nn.Conv2d(cin, f3, 1, stride=stride) if (stride != 1 or cin != f3) else nn.Identity()
        self.final_relu = final_relu

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.relu(self.conv1(x))
        y = F.relu(self.conv2(y))
        y = self.conv3(y) + self.shortcut(x)
        return F.relu(y) if self.final_relu else y


def _stage(cin: int, f: int, stride: int, out: int | None = None, final_relu: bool = True) -> tuple[nn.Sequential, int]:
    last = f if out is None else out
    blocks = nn.Sequential(
        Bottleneck(cin, (f, f, last), stride, final_relu),  # conv block: projection shortcut
        Bottleneck(last, (f, f, last), 1, final_relu),  # identity block
    )
    return blocks, last


class ResNet43(nn.Module):
    """ResNet43-8s: (B, cin, H, W) -> (B, cout, H, W); `skips` adds the encoder-to-decoder skips."""

    def __init__(self, cin: int, cout: int, width: float = 1.0, skips: bool = False) -> None:
        super().__init__()
        self.skips = skips

        def c(n: int) -> int:
            return max(4, int(round(n * width)))

        self.conv1 = nn.Conv2d(cin, c(64), 3, padding=1)
        ch = c(64)
        down = []
        for f, stride in ((64, 1), (128, 2), (256, 2), (512, 2), (256, 1)):
            stage, ch = _stage(ch, c(f), stride)
            down.append(stage)
        self.down = nn.Sequential(*down)
        ups = []
        for f in (128, 64):
            stage, ch = _stage(ch, c(f), 1)
            ups.append(stage)
        self.ups = nn.ModuleList(ups)
        # No ReLU in the output stage: on the few output channels (one for the pick logits) it would
        # zero most of the map and starve the gradients.
        self.head, _ = _stage(ch, c(16), 1, out=cout, final_relu=False)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):  # Glorot-uniform, as Transporter Networks initialise
                nn.init.xavier_uniform_(m.weight)
                nn.init.zeros_(m.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, w = x.shape[-2:]
        # Sizes that are not multiples of 8 (odd crops) are zero-padded around and cropped back.
        ph, pw = (-h) % 8, (-w) % 8
        if ph or pw:
            x = F.pad(x, (pw // 2, pw - pw // 2, ph // 2, ph - ph // 2))
        y = F.relu(self.conv1(x))
        encoded = []  # stage outputs at 1, 1/2, 1/4, 1/8, 1/8 of the input size
        for stage in self.down:
            y = stage(y)
            encoded.append(y)
        decoders = [*self.ups, self.head]
        for decoder, skip in zip(decoders, (encoded[2], encoded[1], encoded[0])):
            y = F.interpolate(y, scale_factor=2.0, mode="bilinear", align_corners=False)
            y = decoder(y + skip if self.skips else y)
        return y[..., ph // 2 : ph // 2 + h, pw // 2 : pw // 2 + w]


class InputNorm(nn.Module):
    """Normalises the (B, 4, H, W) observation (RGB in [0, 1], height in metres) inside the model, with
    the statistics Transporter Networks use."""

    def __init__(self) -> None:
        super().__init__()
        self.register_buffer("mean", torch.tensor([0.18877631] * 3 + [0.00509261]).view(1, 4, 1, 1))
        self.register_buffer("std", torch.tensor([0.07276466] * 3 + [0.00903967]).view(1, 4, 1, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std
