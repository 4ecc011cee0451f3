#!/usr/bin/env bash
# session 4, after reproduce table-4.2 --budget small: the demo's Kuka policy with a larger (still reduced) budget,
# and the goal-conditioned Reacher policy (beyond the thesis). Run from the repository root:
#   nohup docs/results/visual_queue.sh > runs/visual_queue.log 2>&1 &
set -u
K=.venv/bin/kuka-cell
run() { echo "=== $(date +%T) $*"; "$@"; echo "=== $(date +%T) rc=$?"; }
run $K train-agent --task reach --obs latent --reward state-similarity --vae perception_vae/models/kuka-action/model.pt \
  --goal fixed --max-steps 20 --total-steps 48000 --seed 1 --n-steps 512 --batch-size 256 --eval-episodes 0 \
  --out runs/kuka-reach-latent --no-progress
run $K train-agent --world reacher --task reach --obs latent --reward state-similarity \
  --vae perception_vae/models/reacher-action/model.pt --goal random --goal-conditioned true --max-steps 20 \
  --total-steps 60000 --seed 1 --n-steps 512 --batch-size 256 --eval-episodes 0 --out runs/reacher-reach-goalcond --no-progress
run $K evaluate runs/kuka-reach-latent --episodes 20 --json runs/kuka-reach-latent/eval.json
run $K evaluate runs/reacher-reach-goalcond --episodes 20 --json runs/reacher-reach-goalcond/eval.json
