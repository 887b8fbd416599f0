#!/bin/bash
# --turn-objects on more tasks and seeds (nineteenth session), validation episodes only (test-split
# odd seeds from 60001, 40 a task; the benchmark's test episodes untouched). Without/with pairs:
#   seed 0: the benchmark's 10-demonstration p3-fast unit (without) against it trained again with
#           --turn-objects (every other setting and random draw the unit's): double L, long cuboid,
#           T (now on 40 episodes), cube (a symmetric control);
#   seed 1 (T) and seed 2 (L): both arms trained here.
# Every evaluation at the recipe's inference (p3 eval --recipe p3-fast).
set -e
export OMP_NUM_THREADS=1
cd /work/main
V=runs/pick-candidates-data
O=runs/turn-objects
for task in long-cuboid t; do
  p3 demos --task block-insertion-$task --n 40 --split test --seed-start 60001 --out $V/block-insertion-$task-validation60001 --workers 1 --quiet
done
evaluate() {  # model, task, out
  [ -f $3.json ] || p3 eval --model $1 --data $V/block-insertion-$2-validation60001 --recipe p3-fast --threads 1 --out $3 --quiet | tail -2
}
train() {  # task, seed, flag, out
  [ -f $4/step-001000.pt ] || p3 train --data runs/benchmark-cpu/data/block-insertion-$1-train --episodes 10 --recipe p3-fast $3 \
    --seed $2 --threads 1 --out $4 --quiet
}
for task in double-l long-cuboid t cube; do
  evaluate runs/benchmark-cpu/units/block-insertion-$task-n10-p3-fast-s0/step-001000.pt $task $O/$task-s0-plain-eval
  train $task 0 --turn-objects $O/$task-s0-turned
  evaluate $O/$task-s0-turned/step-001000.pt $task $O/$task-s0-turned-eval
done
for pair in t:1 l:2; do
  task=${pair%:*}; seed=${pair#*:}
  for arm in plain turned; do
    flag=""; [ $arm = turned ] && flag="--turn-objects"
    train $task $seed "$flag" $O/$task-s$seed-$arm
    evaluate $O/$task-s$seed-$arm/step-001000.pt $task $O/$task-s$seed-$arm-eval
  done
done
