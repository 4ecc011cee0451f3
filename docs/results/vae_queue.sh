#!/usr/bin/env bash
# session 4: the two Reacher VAEs (action-regularised and vanilla) on 1000 collected episodes.
# data: kuka-cell collect runs/vae/data-reacher --world reacher --episodes 1000 --steps 20 --seed 0
# Run from the repository root: nohup docs/results/vae_queue.sh > runs/vae/queue.log 2>&1 &
set -u
K=.venv/bin/kuka-cell
D=runs/vae
run() { echo "=== $(date +%T) $*"; "$@"; echo "=== $(date +%T) rc=$?"; }
run $K train-vae $D/data-reacher --out $D/reacher-action --kind action --steps 4000 --action-steps 1000 --seed 0 --no-progress
run $K train-vae $D/data-reacher --out $D/reacher-vanilla --kind vanilla --steps 4000 --seed 0 --no-progress
