#!/usr/bin/env bash
# session 4: Kuka data (half Pick, half Reach episodes) and the two Kuka VAEs, after the Reacher queue.
# Run from the repository root: nohup docs/results/vae_queue_kuka.sh > runs/vae/queue_kuka.log 2>&1 &
set -u
K=.venv/bin/kuka-cell
D=runs/vae
run() { echo "=== $(date +%T) $*"; "$@"; echo "=== $(date +%T) rc=$?"; }
# data: kuka-cell collect runs/vae/data-kuka --world kuka --episodes 1000 --steps 20 --seed 0 --no-progress
while kill -0 "$(cat /tmp/collect_kuka_pid)" 2>/dev/null; do sleep 3; done
while pgrep -f "vae_queue.sh" >/dev/null; do sleep 5; done
run $K train-vae $D/data-kuka --out $D/kuka-action --kind action --steps 3000 --action-steps 1000 --seed 0 --no-progress
run $K train-vae $D/data-kuka --out $D/kuka-vanilla --kind vanilla --steps 3000 --seed 0 --no-progress
