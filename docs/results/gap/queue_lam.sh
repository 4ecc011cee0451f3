#!/bin/bash
# Session 12: can lambda > 0 (eq. 3.8's disturbance penalty) teach sens to keep the tower standing where it can
# stand (3 cm gap)? One policy, lambda = 1/25 (a Table 3.5 value), otherwise as queue.sh (200k env steps, reduced).
# Run from the repository root: nohup bash docs/results/gap/queue_lam.sh > runs/gap/queue_lam.log 2>&1 &
set -u
K=${VENV:-.venv}/bin/kuka-cell
echo "=== train sens lam 0.04 $(date +%T)"
$K train-agent --task pick --tower-height 3 --obs sens --grasp-point fingers --tower-gap 0.03 --lam 0.04 \
  --total-steps 200000 --n-envs 4 --n-steps 512 --batch-size 256 --seed 1 --lr-schedule linear \
  --out runs/gap/pick3-sens-gap3-lam0.04 --no-progress --eval-episodes 0
echo "=== evaluate $(date +%T)"
$K evaluate runs/gap/pick3-sens-gap3-lam0.04 --episodes 500 --heights 3 4 --layouts tower --workers 2 \
  --json docs/results/gap/pick3-sens-gap3-lam0.04_tower_at0.03.json
$K evaluate runs/gap/pick3-sens-gap3-lam0.04 --episodes 500 --heights 3 --layouts row --workers 2 \
  --json docs/results/gap/pick3-sens-gap3-lam0.04_row_at0.03.json
echo "=== end $(date +%T)"
