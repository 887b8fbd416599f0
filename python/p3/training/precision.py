"""Numerical precision of training: bf16 autocast where the device supports it natively, fp32
elsewhere."""

from __future__ import annotations

from contextlib import AbstractContextManager, nullcontext

import torch

from .._core import InvalidParameterError

PRECISIONS = ("auto", "fp32", "bf16")


def bf16_supported(device: torch.device) -> bool:
    """Whether `device` runs bf16 matrix products natively: AVX-512 BF16 or AMX on a CPU; CUDA devices
    that report bf16 support."""
    if device.type == "cuda":
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    if device.type == "cpu":
        probes = [getattr(torch.cpu, name, None) for name in ("_is_avx512_bf16_supported", "_is_amx_tile_supported")]
        return any(p is not None and p() for p in probes)
    return False


def resolve_precision(precision: str, device: torch.device) -> str:
    """"auto" becomes "bf16" where `device` supports it natively and "fp32" elsewhere; asking for "bf16"
    where it is not supported raises `InvalidParameterError`."""
    if precision not in PRECISIONS:
        raise InvalidParameterError(f"invalid precision: expected one of {', '.join(map(repr, PRECISIONS))}, got {precision!r}")
    if precision == "auto":
        return "bf16" if bf16_supported(device) else "fp32"
    if precision == "bf16" and not bf16_supported(device):
        raise InvalidParameterError(
            f"invalid precision: 'bf16' needs native bf16 support (AVX-512 BF16 or AMX on a CPU, a bf16-capable GPU); {device} has none; use 'fp32' or 'auto'"
        )
    return precision


def channels_last(precision: str, device: torch.device) -> bool:
    """Whether training keeps weights and inputs in NHWC: under bf16 (what AMX wants) and in fp32 on a
    CPU, where oneDNN's NHWC convolutions make the ic-qr step 1.14-1.21x faster on an AVX2 EPYC
    (BENCHMARKS.md, "Cheaper steps"; the stride-2 blocks subsample so that no 1x1 convolution of
    stride 2 reaches oneDNN's NHWC backward, which never finished on some batched shapes)."""
    return precision == "bf16" or device.type == "cpu"


def autocast(precision: str, device: torch.device) -> AbstractContextManager:
    """The autocast context of a resolved precision: bf16 convolutions, fp32 elsewhere (the losses and the
    FFT correlation cast to fp32 themselves)."""
    if precision == "bf16":
        return torch.autocast(device_type=device.type, dtype=torch.bfloat16)
    return nullcontext()

