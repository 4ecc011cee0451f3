#!/usr/bin/env bash
# after queue3: Pick/none again, on the settled yaw convention (the first run used the old one)
cd /work/main
K=.venv/bin/kuka-cell
while pgrep -f runs/queue3.sh >/dev/null; do sleep 5; done
run() { echo "=== $(date +%T) $*"; "$K" train-agent "$@" --no-progress --eval-episodes 0; rc=$?; echo "=== $(date +%T) rc=$rc"; }
run --task pick --tower-height 3 --obs none --total-steps 100000 --n-steps 512 --batch-size 256 --seed 1 --out runs/pick3-none
