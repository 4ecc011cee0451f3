#!/usr/bin/env bash
# session 3, after pick3-sens: the remaining policies of Tables 3.4 and 3.2 (reduced budgets; commands logged)
cd /work/main
K=.venv/bin/kuka-cell
while kill -0 "$(cat /tmp/curpid)" 2>/dev/null; do sleep 5; done
run() { echo "=== $(date +%T) $*"; "$K" train-agent "$@" --no-progress --eval-episodes 0; rc=$?; echo "=== $(date +%T) rc=$rc"; }
run --task pick --tower-height 3 --obs none --total-steps 80000 --n-steps 512 --batch-size 256 --seed 1 --out runs/pick3-none
run --task place --layout relative --tower-height 4 --obs sens_no_gr --total-steps 80000 --n-steps 512 --batch-size 256 --seed 1 --out runs/place4-rel-sens_no_gr
run --task place --layout absolute --tower-height 4 --obs none --total-steps 60000 --n-steps 512 --batch-size 256 --seed 1 --out runs/place4-abs-none
