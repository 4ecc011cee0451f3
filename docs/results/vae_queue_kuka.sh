#!/usr/bin/env bash
# session 4: Kuka data (half Pick, half Reach episodes) and the two Kuka VAEs, after the Reacher queue.
# Run from the repository root: nohup docs/results/vae_queue_kuka.sh > runs/vae/queue_kuka.log 2>&1 &
set -u
K=.venv/bin/kuka-cell
D=runs/vae
run() { echo "=== $(date +%T) $*"; "$@"; echo "=== $(date +%T) rc=$?"; }
run $K collect $D/data-kuka --world kuka --episodes 1000 --steps 20 --seed 0 --no-progress
while pgrep -f "vae_queue.sh" >/dev/null; do sleep 5; done
run $K train-vae $D/data-kuka --out $D/kuka-action --kind action --steps 4000 --action-steps 1000 --seed 0 --no-progress
run $K train-vae $D/data-kuka --out $D/kuka-vanilla --kind vanilla --steps 4000 --seed 0 --no-progress
