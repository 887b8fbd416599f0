"""The synthetic diagnosis of RESULTS.md ("Why the transport learned no place rotation"): the transport
trained alone on `p3.synthetic` scenes (an L block and an L slot at fixed pixels, random yaws), one
variable changed at a time, mean place rotation error on the training scenes and on 50 new ones
(chance: 90 degrees).

    python benchmarks/diagnose_transport_rotation.py            # about 15 minutes on 2 cores
"""

from __future__ import annotations

import time

from torch import nn

from p3.config import ModelConfig
from p3.synthetic import CROP, train_transport


def local_net(channels: int) -> nn.Module:
    """Three 3 x 3 convolutions: features of a 7 x 7 neighbourhood, nothing global."""
    return nn.Sequential(nn.Conv2d(4, 16, 3, padding=1), nn.ReLU(), nn.Conv2d(16, 16, 3, padding=1), nn.ReLU(), nn.Conv2d(16, channels, 3, padding=1))


def main() -> None:
    base = dict(transport="qr", downsample=4, crop_size=CROP, width=0.125, skips=False)
    variants = [
        ("plain hourglass (Transporter Networks' ResNet43-8s)", base, {}),
        ("crop rotated (cr)", dict(base, transport="cr"), {}),
        ("1000 training scenes", base, dict(scenes=1000)),
        ("lr 1e-4, 600 steps", base, dict(lr=1e-4, steps=600)),
        ("16 key/query channels", dict(base, key_channels=16), {}),
        ("logits x 0.01", base, dict(logit_scale=0.01)),
        ("SE(2) augmentation, 600 steps", base, dict(augmented=True, steps=600)),
        ("local 3-layer networks (no hourglass)", dict(base, key_channels=3), dict(local=True)),
        ("skip connections", dict(base, skips=True), {}),
        ("skip connections, SE(2) augmentation, 600 steps", dict(base, skips=True), dict(augmented=True, steps=600)),
    ]
    print("| variant (qr, discrete, width 1/8, 50 scenes, 300 steps unless said) | training scenes deg | new scenes deg | seconds |")
    print("|---|---|---|---|")
    for name, model_kw, train_kw in variants:
        t0 = time.perf_counter()
        cfg = ModelConfig(**model_kw)
        if train_kw.pop("local", False):
            train_kw["feature_net"] = lambda: local_net(cfg.key_channels)
        _, train_deg, test_deg = train_transport(cfg, **train_kw)
        print(f"| {name} | {train_deg:.1f} | {test_deg:.1f} | {time.perf_counter() - t0:.0f} |", flush=True)


if __name__ == "__main__":
    main()
