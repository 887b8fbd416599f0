#!/bin/bash
# The choice made on validation, checked on the benchmark's 100 test episodes (seeds 100001-100199):
# the seed-0 models trained with --turn-objects (the benchmark's 10-demonstration p3-fast units of the
# L and the T trained again with it, every other setting and draw theirs) at the recipe's inference,
# against the benchmark units' own rows on the same episodes (results/benchmark-cpu/episodes.csv).
set -e
export OMP_NUM_THREADS=1
cd /work/main
O=runs/turn-objects
for task in l t; do
  model=$O/$task/step-001000.pt; [ $task = t ] && model=$O/t-s0-turned/step-001000.pt
  [ -f $O/$task-s0-turned-test.json ] || p3 eval --model $model --data runs/benchmark-cpu/data/block-insertion-$task-test \
    --recipe p3-fast --threads 1 --out $O/$task-s0-turned-test --quiet | tail -2
done
