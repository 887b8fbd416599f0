#!/bin/bash
# The L from 10 demonstrations with another training seed (1), with and without --turn-objects, on
# the same 40 validation episodes: does the seed-0 difference hold on another seed?
set -e
export OMP_NUM_THREADS=1
cd /work/main
for seed in 1; do
  for arm in plain turned; do
    flag=""; [ $arm = turned ] && flag="--turn-objects"
    p3 train --data runs/benchmark-cpu/data/block-insertion-l-train --episodes 10 --recipe p3-fast $flag --seed $seed --threads 1 \
      --out runs/turn-objects/l-s$seed-$arm --quiet
    p3 eval --model runs/turn-objects/l-s$seed-$arm/step-001000.pt --data runs/pick-candidates-data/block-insertion-l-validation60001 \
      --recipe p3-fast --threads 1 --out runs/turn-objects/l-s$seed-$arm-eval --quiet | tail -3
  done
done
