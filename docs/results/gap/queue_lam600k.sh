#!/bin/bash
# Session 13: queue_lam.sh's policy (sens, lambda = 1/25, 3 cm gap) at 600k env steps instead of 200k: does a longer run
# pick the block *and* keep the tower standing? Still a reduced budget (the thesis trained longer).
# Run from a snapshot of the repository: PYTHONPATH=/work/lam VENV=/work/main/.venv nohup bash docs/results/gap/queue_lam600k.sh > runs/gap/queue_lam600k.log 2>&1 &
set -u
K=${VENV:-.venv}/bin/kuka-cell
OUT=${OUT:-runs/gap}
echo "=== train sens lam 0.04, 600k $(date +%T)"
$K train-agent --task pick --tower-height 3 --obs sens --grasp-point fingers --tower-gap 0.03 --lam 0.04 \
  --total-steps 600000 --n-envs 4 --n-steps 512 --batch-size 256 --seed 1 --lr-schedule linear \
  --out $OUT/pick3-sens-gap3-lam0.04-600k --no-progress --eval-episodes 0
echo "=== evaluate $(date +%T)"
$K evaluate $OUT/pick3-sens-gap3-lam0.04-600k --episodes 500 --heights 3 4 --layouts tower --workers 2 \
  --json $OUT/pick3-sens-gap3-lam0.04-600k_tower_at0.03.json
$K evaluate $OUT/pick3-sens-gap3-lam0.04-600k --episodes 500 --heights 3 --layouts row --workers 2 \
  --json $OUT/pick3-sens-gap3-lam0.04-600k_row_at0.03.json
echo "=== end $(date +%T)"
