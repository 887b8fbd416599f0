#!/bin/bash
# The kits' place precision against steps: p3-fast at 3000 steps (its cosine stretched over them), the
# benchmark unit's 10 demonstrations and seed; then the 20 validation episodes of each kits task.
set -e
export OMP_NUM_THREADS=1
cd /work/main
p3 train --data runs/benchmark-cpu/data/assembling-kits-train --episodes 10 --recipe p3-fast --steps 3000 --seed 0 --out runs/kits-3000/model --quiet
python benchmarks/results_kits_shapes.py --model runs/kits-3000/model/step-003000.pt --data runs/kits-val --episodes 20 --tasks assembling-kits,assembling-kits-unseen --out runs/kits-3000/validation
