#!/bin/bash
# A/B of --repeat-radius 10 on the insertion tasks' validation episodes (odd seeds from 60001, 40 each)
export OMP_NUM_THREADS=1
cd /work/main
for task in l cube double-l; do
  for r in 0 10; do
    p3 eval --model runs/benchmark-cpu/units/block-insertion-$task-n10-p3-fast-s0/step-001000.pt \
      --data runs/pick-candidates-data/block-insertion-$task-validation60001 --recipe p3-fast --repeat-radius $r \
      --out runs/repeat-ab/$task-r$r --quiet 2>&1 | tail -3
  done
done
