"""The transport (place) module: a key network on the padded observation and a query network on the
crop at the pick, correlated for every candidate rotation of the picked object. Variants: `cr` rotates
the input crop and runs the query network once per rotation; `qr` runs it once and rotates its output.
The correlation of a whole batch is one grouped convolution, so its cost is linear in the batch."""

from __future__ import annotations

from contextlib import nullcontext

import torch
from torch import nn
from torch.nn import functional as F

from ..config import ModelConfig
from .backbone import InputNorm, ResNet43
from .geometry import rotate_maps, rotated_crops


class Transport(nn.Module):
    def __init__(self, cfg: ModelConfig, key: nn.Module | None = None, query: nn.Module | None = None) -> None:
        super().__init__()
        self.cfg = cfg
        self.norm = InputNorm()
        self.key = key if key is not None else ResNet43(4, cfg.key_channels, cfg.width, cfg.skips, cfg.group)
        self.query = query if query is not None else ResNet43(4, cfg.key_channels, cfg.width, cfg.skips, cfg.group)

    def encode(self, obs: torch.Tensor, pick_pixels: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """What does not depend on the rotation: the key features (B, K, H + 2p, W + 2p) and what the
        queries are rotated from (the normalised observation for `cr`, the query features of the
        unrotated crop (B, K, S, S) for `qr`)."""
        s = self.cfg.crop_size
        pad = s // 2
        x = self.norm(obs)
        # Zero observation outside the image, before normalisation, as the crops see it.
        keys = self.key(self.norm(F.pad(obs, (pad, pad, pad, pad))))
        if self.cfg.transport == "cr":
            return keys, x
        crop = rotated_crops(x, pick_pixels, torch.zeros_like(pick_pixels[:, :1], dtype=obs.dtype), s)[:, 0]
        return keys, self.query(crop)  # (B, K, S, S)

    def queries(self, base: torch.Tensor, pick_pixels: torch.Tensor, rotations: torch.Tensor) -> torch.Tensor:
        """Query features (B, R, K, S, S) of the picked object turned by `rotations` (B, R)."""
        b, r = rotations.shape
        s = self.cfg.crop_size
        if self.cfg.transport == "cr":
            crops = rotated_crops(base, pick_pixels, rotations, s)  # (B, R, 4, S, S)
            return self.query(crops.flatten(0, 1)).view(b, r, -1, s, s)
        return rotate_maps(base, rotations)

    def logits(self, obs: torch.Tensor, pick_pixels: torch.Tensor, rotations: torch.Tensor) -> torch.Tensor:
        """Place logits (B, R, H, W) for the object picked at `pick_pixels` (B, 2) turned by each of
        `rotations` (B, R) radians between pick and place."""
        keys, base = self.encode(obs, pick_pixels)
        return correlate(keys, self.queries(base, pick_pixels, rotations))


def correlate(keys: torch.Tensor, queries: torch.Tensor, fft: bool | None = None) -> torch.Tensor:
    """Valid cross-correlation of keys (B, K, H', W') with each sample's queries (B, R, K, S, S):
    (B, R, H' - S + 1, W' - S + 1). Large kernels go through the FFT (the same result, much cheaper
    than a direct convolution with a 65 x 65 kernel); small ones through one grouped convolution."""
    b, k, hp, wp = keys.shape
    r, s = queries.shape[1], queries.shape[-1]
    h, w = hp - s + 1, wp - s + 1
    if fft is None:
        fft = s >= 9
    # In fp32 whatever autocast says: bf16's 8-bit mantissa cannot hold sums over K x S x S products.
    device = keys.device.type
    with torch.autocast(device, enabled=False) if torch.amp.is_autocast_available(device) else nullcontext():
        keys, queries = keys.float(), queries.float()
        if not fft:
            out = F.conv2d(keys.reshape(1, b * k, hp, wp), queries.reshape(b * r, k, s, s), groups=b)
            return out.view(b, r, h, w)
        return _fft_correlate(keys, queries, h, w)


def _fft_correlate(keys: torch.Tensor, queries: torch.Tensor, h: int, w: int) -> torch.Tensor:
    hp, wp = keys.shape[-2:]
    s = queries.shape[-1]
    # The correlation with q is the convolution with q flipped, so the spectra multiply without a
    # conjugate (which torch materialises, as large as all R x K spectra, forward and backward).
    fk = torch.fft.rfft2(keys, s=(hp, wp))  # (B, K, H', W'/2 + 1)
    fq = torch.fft.rfft2(queries.flip(-2, -1), s=(hp, wp))  # (B, R, K, H', W'/2 + 1)
    product = fk[:, None, 0] * fq[:, :, 0]
    for k in range(1, fk.shape[1]):  # summed as it goes: no (B, R, K, ...) product in memory
        product = product + fk[:, None, k] * fq[:, :, k]
    # out[n] = sum_m key[n + m] q[m] is the circular convolution at n + S - 1, which never wraps
    # around since H' = h + S - 1 (and W' likewise).
    conv = torch.fft.irfft2(product, s=(hp, wp))
    return conv[..., s - 1 : s - 1 + h, s - 1 : s - 1 + w]
