"""Experiment: the kits policy with its pick restricted to pixels within R mm of something at least T mm
tall (no picks on bare table). Monkeypatches p3.inference for the experiment only."""
import sys, json, dataclasses
import torch, torch.nn.functional as F
import p3.inference as I
from p3 import recipes
from p3.evaluation import evaluate
from p3.model import load_checkpoint

R_MM, T_MM = float(sys.argv[1]), float(sys.argv[2])
data, out = sys.argv[3], sys.argv[4]
episodes = int(sys.argv[5]) if len(sys.argv) > 5 else 20
current = {}
real_pick, real_away = I.predict_pick, I._away_from

def occupied(model, obs):
    tall = (obs[0, 3] > T_MM / 1000).float()[None, None]
    r = max(1, round(R_MM / 1000 / model.workspace.pixel_size))
    return F.max_pool2d(tall, 2 * r + 1, stride=1, padding=r)[0, 0] > 0

def predict_pick(model, obs, search, **kw):
    current["mask"] = occupied(model, obs) if R_MM > 0 else None
    return real_pick(model, obs, search, **kw)

def away_from(model, avoid, mm, shape, device):
    a = real_away(model, avoid, mm, shape, device)
    m = current.get("mask")
    if m is None:
        return a
    both = m if a is None else (a & m)
    return both if bool(both.any()) and not bool(both.all()) else a

I.predict_pick, I._away_from = predict_pick, away_from
import p3.evaluation  # noqa
model, ckpt = load_checkpoint("runs/benchmark-cpu/units/assembling-kits-n10-p3-fast-s0/step-001000.pt")
inf = recipes.get("p3-fast").inference
res = evaluate(model, data, inf, episodes=episodes, progress=False, transport_errors=False)
s = res["summary"]
print(R_MM, T_MM, data, "strict", s["success_rate"], "loose", s["loose_success_rate"], "objects", s["objects_placed_rate"])
from collections import Counter
print(Counter(r["failure"] or ("placed" if r["success"] else "released") for r in res["steps"]))
json.dump(res, open(out, "w"), default=str)
