#!/bin/bash
# Turning the picked object in place (--turn-objects: new object-to-slot arrangements for the place's
# rotation), an A/B on validation episodes: the benchmark's 10-demonstration p3-fast unit of the L and
# of the T trained again with it, everything else and every random draw the unit's (seed 0, 1000
# steps), then their validation episodes (test-split seeds from 60001: 40 of the L, 20 of the T) at
# the recipe's inference, against the benchmark models on the same episodes (runs/repeat-ab/l-r10.json
# from results/kits-shapes/insertion-validation-repeat-radius/run.sh; runs/t-val-eval/recipe-10.json).
set -e
export OMP_NUM_THREADS=1
cd /work/main
train() {
  p3 train --data runs/benchmark-cpu/data/block-insertion-$1-train --episodes 10 --recipe p3-fast --turn-objects --seed 0 --threads 1 \
    --out runs/turn-objects/$1 --quiet
}
train l
p3 eval --model runs/turn-objects/l/step-001000.pt --data runs/pick-candidates-data/block-insertion-l-validation60001 \
  --recipe p3-fast --threads 1 --out runs/turn-objects/l-eval --quiet | tail -3
train t
p3 eval --model runs/turn-objects/t/step-001000.pt --data runs/t-val --recipe p3-fast --threads 1 --out runs/turn-objects/t-eval --quiet | tail -3
