#!/bin/bash
# The kits' pick rotation on held-out shapes: the feature-crop rotation estimator (fc) instead of the
# input crop (ic), everything else the benchmark unit's (p3-fast, 10 demonstrations, seed 0); then the
# 20 validation episodes of each kits task, against results/kits-shapes/validation-repeat-radius-10.
set -e
export OMP_NUM_THREADS=1
cd /work/main
p3 train --data runs/benchmark-cpu/data/assembling-kits-train --episodes 10 --recipe p3-fast --attention fc --seed 0 --threads 1 --out runs/kits-fc/model --quiet
python benchmarks/results_kits_shapes.py --model runs/kits-fc/model/step-001000.pt --data runs/kits-val --episodes 20 --tasks assembling-kits-unseen,assembling-kits --out runs/kits-fc/validation
