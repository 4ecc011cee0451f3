#!/bin/bash
# Session 14: a curriculum for lambda on the 3 cm gap. queue_lam600k.sh's lambda = 1/25 from the first step levelled
# off at ~0.5 success (a way past the tower from two sides only). Here lambda is 0 for 150k env steps (lambda = 0
# reached 0.988 at 200k), rises linearly to 1/25 over the next 150k, and stays there for the last 100k.
# Reduced budget: 400k env steps (the thesis trained longer).
# Run from a snapshot of the repository: PYTHONPATH=/work/cur VENV=/work/main/.venv nohup bash docs/results/gap/queue_lam_curriculum.sh > runs/gap/queue_lam_curriculum.log 2>&1 &
set -u
K=${VENV:-.venv}/bin/kuka-cell
OUT=${OUT:-runs/gap}
R=$OUT/pick3-sens-gap3-lam0.04-curriculum-400k
echo "=== train sens lam 0 -> 0.04 (delay 150k, warm-up 150k), 400k $(date +%T)"
$K train-agent --task pick --tower-height 3 --obs sens --grasp-point fingers --tower-gap 0.03 --lam 0.04 \
  --lam-delay 150000 --lam-warmup 150000 \
  --total-steps 400000 --n-envs 4 --n-steps 512 --batch-size 256 --seed 1 --lr-schedule linear \
  --out $R --no-progress --eval-episodes 0
echo "=== evaluate $(date +%T)"
$K evaluate $R --episodes 500 --heights 3 4 --layouts tower --workers 2 --json ${R}_tower_at0.03.json \
  --episodes-out ${R}_tower_at0.03_episodes.jsonl
$K evaluate $R --episodes 500 --heights 3 --layouts row --workers 2 --json ${R}_row_at0.03.json
echo "=== end $(date +%T)"
