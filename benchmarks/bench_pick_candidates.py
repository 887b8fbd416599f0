"""The pick among candidates, side by side in one run.

1. The joint score of 49 pick candidates under the four views (`InferenceConfig.pick_candidates`):
   through one kernel per angle, made for the call, (`Attention.rotation_kernels`, what inference runs) against rotated
   crops of every candidate at every angle (`_pick_scores`, the rotation search's path).
2. `p3.inference.infer_pick` with the `p3-fast` recipe's inference, 1 and 49 candidates.
3. `infer_pick` with 49 candidates, the kernels kept between picks (what inference does: the
   weights do not change) against made anew for every pick (the cache emptied before each).

    python benchmarks/bench_pick_candidates.py --repeats 5

Random weights, the `cpu` preset, fp32, torch's threads (`--threads`).
"""

from __future__ import annotations

import argparse
import dataclasses
import math

import torch
from _common import best_time, machine

from p3 import recipes
from p3.config import ModelConfig
from p3.inference import CANDIDATE_ANGLES, _joint_scorer, _pick_scores, _turned, _turned_pixels, infer_pick, view_turns
from p3.model import Transporter


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"{machine()}, {torch.get_num_threads()} threads, fp32\n")
    cfg = ModelConfig.preset("cpu")
    h, w = cfg.image_shape
    g = torch.Generator().manual_seed(0)

    torch.manual_seed(0)
    model = Transporter.new(cfg).eval()
    obs = torch.rand(1, 4, h, w, generator=g)
    inference = recipes.get("p3-fast").inference
    with torch.no_grad():
        views, logits = [], 0
        for turn in view_turns(True, True):
            view_logits, maps = model.attention.features(_turned(obs, turn))
            views.append((turn, maps))
            logits = logits + _turned(view_logits, -turn)
        logits = logits[0] / len(views)
        top = torch.topk(logits.reshape(-1), 49).indices
        pixels = torch.stack([top // w, top % w], dim=1)
        grid = torch.arange(CANDIDATE_ANGLES).expand(len(pixels), -1) * (math.pi / CANDIDATE_ANGLES)

        def by_crops():
            rotation = sum(_pick_scores(model, m, _turned_pixels(pixels, (h, w), t), grid, t, True) for t, m in views) / len(views)
            return logits[pixels[:, 0], pixels[:, 1]] + torch.logsumexp(rotation, 1)

        def by_kernels():
            model.attention._kernel_cache = None  # the kernels made as well: what the first pick pays
            return _joint_scorer(model, logits, views, True)(pixels)

        assert torch.allclose(by_kernels(), by_crops(), atol=1e-3)
        kernels, crops = best_time(by_kernels, args.repeats), best_time(by_crops, args.repeats)
        print("\n| joint score of 49 candidates, four views | p3 (kernels) | rotated crops | ratio |\n|---|---|---|---|")
        print(f"| {CANDIDATE_ANGLES} angles over pi, both crops of each view | {kernels * 1e3:.1f} ms | {crops * 1e3:.1f} ms | {crops / kernels:.2f}x |", flush=True)

        one = best_time(lambda: infer_pick(model, obs, inference), args.repeats)
        many = best_time(lambda: infer_pick(model, obs, dataclasses.replace(inference, pick_candidates=49)), args.repeats)
        print("\n| infer_pick, p3-fast's inference (four views) | 49 candidates | 1 (the argmax) | ratio |\n|---|---|---|---|")
        print(f"| cpu preset, random weights | {many * 1e3:.0f} ms | {one * 1e3:.0f} ms | {one / many:.2f}x |", flush=True)

        def made_anew():
            model.attention._kernel_cache = None
            return infer_pick(model, obs, dataclasses.replace(inference, pick_candidates=49))

        anew = best_time(made_anew, args.repeats)
        print("\n| infer_pick, 49 candidates, four views | kernels kept | kernels made anew | ratio |\n|---|---|---|---|")
        print(f"| cpu preset, random weights | {many * 1e3:.0f} ms | {anew * 1e3:.0f} ms | {anew / many:.2f}x |", flush=True)


if __name__ == "__main__":
    main()
