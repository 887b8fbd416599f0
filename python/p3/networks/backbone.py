"""The ResNet43-8s hourglass FCN of Transporter Networks: bottleneck residual blocks, three stride-2
stages down to 1/8 resolution, three bilinear x2 upsamplings back, no batch norm; with a width
multiplier and optional skip connections. Input and output: (B, C, H, W); sides the three stride-2
stages do not divide are padded inside (to multiples of 8; the C4 network's odd sides to 8k + 1).

Skip connections add each encoder stage's output to the decoder's input at the same resolution (the
channel counts already match, so no parameters are added). Without them every output pixel is decoded
from the 1/8-resolution bottleneck, and the transport's key and query features, which must match an
object's orientation to its slot's, memorise the training arrangements instead of matching local shape
(RESULTS.md, "Why the transport learned no place rotation")."""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from .equivariant import ORDER, C4Conv, fields, group_pool


def _conv(group: int, cin: int, cout: int, k: int, padding: int = 0, lifting: bool = False) -> nn.Module:
    """A plain convolution (group 1, channel counts) or a C4 one (group 4, field counts)."""
    if group == 1:
        return nn.Conv2d(cin, cout, k, padding=padding)
    return C4Conv(cin, cout, k, padding=padding, lifting=lifting)


def halve(x: torch.Tensor) -> torch.Tensor:
    """The C4 network's stride 2, axis by axis, so that a quarter turn about the image centre commutes
    with it: an odd side keeps every other pixel from the first (0, 2, ..., n - 1: symmetric about the
    centre pixel), an even side averages pixel pairs (0-1, 2-3, ...: symmetric about the centre line,
    where keeping every other pixel would keep 0 but not its mirror n - 1)."""
    for dim in (-2, -1):
        if x.shape[dim] % 2:
            x = x[..., ::2, :] if dim == -2 else x[..., ::2]
        else:
            x = x.unflatten(dim, (-1, 2)).mean(dim=dim)
    return x


def double(x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """The C4 network's bilinear x2 upsampling to `size` (the skip's sides), axis by axis where the
    sides' parities differ: corner-aligned on an odd side (n to 2n - 1, the kept pixels of `halve`
    back in place), centre-aligned on an even one (n to 2n, each pair's mean back at the pair's
    centre). Either alignment is symmetric about the image centre, so the turn commutes with it."""
    h, w = size
    if h % 2 == w % 2:
        return F.interpolate(x, size=size, mode="bilinear", align_corners=bool(h % 2))
    x = F.interpolate(x, size=(h, x.shape[-1]), mode="bilinear", align_corners=bool(h % 2))  # rows only
    return F.interpolate(x, size=(h, w), mode="bilinear", align_corners=bool(w % 2))  # then columns


class Bottleneck(nn.Module):
    """1x1 -> 3x3 -> 1x1 convolutions with a residual shortcut (a 1x1 projection when the shape
    changes). ReLU after each convolution and the sum, except after the last block of the network.
    With `group` 4 the counts are C4 fields and every convolution a group convolution."""

    def __init__(self, cin: int, filters: tuple[int, int, int], stride: int = 1, final_relu: bool = True, group: int = 1) -> None:
        super().__init__()
        f1, f2, f3 = filters
        # The stride is taken by subsampling the input before the two 1x1 convolutions that see it.
        # The plain network keeps every other pixel, from the first: the same numbers as 1x1
        # convolutions of stride 2, whose fp32 backward is 1.3-2.7x slower in NCHW and never finishes
        # in oneDNN's NHWC for some batched shapes (BENCHMARKS.md, "Cheaper steps"). The C4 network
        # averages the pixel pairs of an even side instead (`halve`), which a quarter turn commutes with.
        self.stride, self.group = stride, group
        if group != 1 and stride not in (1, 2):
            raise ValueError(f"a C4 block subsamples by 1 or 2, got stride {stride!r}")
        self.conv1 = _conv(group, cin, f1, 1)
        self.conv2 = _conv(group, f1, f2, 3, padding=1)
        self.conv3 = _conv(group, f2, f3, 1)
        self.shortcut = _conv(group, cin, f3, 1) if (stride != 1 or cin != f3) else nn.Identity()
        self.final_relu = final_relu

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.stride != 1:
            nhwc = x.is_contiguous(memory_format=torch.channels_last) and not x.is_contiguous()
            x = x[..., :: self.stride, :: self.stride] if self.group == 1 else halve(x)
            if nhwc:  # a dense NHWC copy: a strided view would turn the C4 convolutions' outputs NCHW
                x = x.contiguous(memory_format=torch.channels_last)
        # In place where autograd allows it (a convolution's backward needs its input, not its output;
        # ReLU's needs only its output): fewer full-size temporaries, the same numbers.
        y = F.relu(self.conv1(x), inplace=True)
        y = F.relu(self.conv2(y), inplace=True)
        y = self.conv3(y).add_(self.shortcut(x))
        return F.relu(y, inplace=True) if self.final_relu else y


def _stage(cin: int, f: int, stride: int, out: int | None = None, final_relu: bool = True, group: int = 1) -> tuple[nn.Sequential, int]:
    last = f if out is None else out
    blocks = nn.Sequential(
        Bottleneck(cin, (f, f, last), stride, final_relu, group),  # conv block: projection shortcut
        Bottleneck(last, (f, f, last), 1, final_relu, group),  # identity block
    )
    return blocks, last


class ResNet43(nn.Module):
    """ResNet43-8s: (B, cin, H, W) -> (B, cout, H, W); `skips` adds the encoder-to-decoder skips.

    `group` 4 makes it C4-equivariant (`p3.networks.equivariant`): a lifting convolution, group
    convolutions with a quarter of each stage's channel count as fields (the same tensor widths, so
    about the same cost), and group pooling at the output, so that turning the input by a quarter
    turn about its centre turns the output maps and changes nothing else, exactly, on every side:
    an odd side is padded to 8k + 1 pixels and its stride-2 stages keep every other pixel from the
    first, an even side (the workspace images, 320 x 160, and the transport's padded keys) is padded
    to 8k and its stages average pixel pairs (`halve`, `double`). Keeping every other pixel of an
    even side, as the plain network does, maps the kept pixels onto the dropped ones under the turn
    (the logits then differ by about a quarter of their size), which is why the two differ there."""

    def __init__(self, cin: int, cout: int, width: float = 1.0, skips: bool = False, group: int = 1) -> None:
        super().__init__()
        if group not in (1, ORDER):
            raise ValueError(f"group must be 1 (plain) or {ORDER} (C4), got {group!r}")
        self.skips, self.group = skips, group

        def c(n: int) -> int:
            channels = max(4, int(round(n * width)))
            return channels if group == 1 else fields(channels)

        self.conv1 = _conv(group, cin, c(64), 3, padding=1, lifting=True)
        ch = c(64)
        down = []
        for f, stride in ((64, 1), (128, 2), (256, 2), (512, 2), (256, 1)):
            stage, ch = _stage(ch, c(f), stride, group=group)
            down.append(stage)
        self.down = nn.Sequential(*down)
        ups = []
        for f in (128, 64):
            stage, ch = _stage(ch, c(f), 1, group=group)
            ups.append(stage)
        self.ups = nn.ModuleList(ups)
        # No ReLU in the output stage: on the few output channels (one for the pick logits) it would
        # zero most of the map and starve the gradients.
        self.head, _ = _stage(ch, c(16), 1, out=cout, final_relu=False, group=group)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):  # Glorot-uniform, as Transporter Networks initialise (C4Conv does its own)
                nn.init.xavier_uniform_(m.weight)
                nn.init.zeros_(m.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, w = x.shape[-2:]
        # Zero-padded around to sides the three stride-2 stages divide (multiples of 8; for C4, 8k + 1
        # on an odd side, 8k on an even one, see the class) and cropped back.
        if self.group == 1:
            ph, pw = (-h) % 8, (-w) % 8
        else:  # an even pad on each side, so that the centre stays the centre
            ph, pw = ((h % 2 - h) % 8, (w % 2 - w) % 8)
        if ph or pw:
            x = F.pad(x, (pw // 2, pw - pw // 2, ph // 2, ph - ph // 2))
        y = F.relu(self.conv1(x), inplace=True)
        encoded = []  # stage outputs at 1, 1/2, 1/4, 1/8, 1/8 of the input size
        for stage in self.down:
            y = stage(y)
            encoded.append(y)
        decoders = [*self.ups, self.head]
        for decoder, skip in zip(decoders, (encoded[2], encoded[1], encoded[0])):
            if self.group == 1:
                y = F.interpolate(y, scale_factor=2.0, mode="bilinear", align_corners=False)
            else:
                y = double(y, tuple(skip.shape[-2:]))
            y = decoder(y + skip if self.skips else y)
        if self.group != 1:
            y = group_pool(y)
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
