#!/bin/bash
# Demonstrations with recoveries (--perturb 0.3) on the kits: the benchmark unit's 10 training seeds,
# p3-fast, seed 0; then both kits on the 20 validation episodes (test-split seeds from 60001).
set -e
export OMP_NUM_THREADS=1
cd /work/main
p3 demos --task assembling-kits --n 10 --split train --perturb 0.3 --out runs/kits-perturb/data --workers 1 --quiet
p3 train --data runs/kits-perturb/data --recipe p3-fast --seed 0 --out runs/kits-perturb/model --quiet
python benchmarks/results_kits_shapes.py --model runs/kits-perturb/model/step-001000.pt --data runs/kits-val --episodes 20 --out runs/kits-perturb/validation
