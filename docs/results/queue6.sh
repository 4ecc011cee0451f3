#!/usr/bin/env bash
# session 3: the last policy, with a smaller budget (time)
cd /work/main
K=.venv/bin/kuka-cell
while kill -0 "$(cat /tmp/curpid)" 2>/dev/null; do sleep 3; done
echo "=== $(date +%T) place4-abs-none"
$K train-agent --task place --layout absolute --tower-height 4 --obs none --total-steps 40000 --n-steps 512 --batch-size 256 --seed 1 --out runs/place4-abs-none --no-progress --eval-episodes 0
echo "=== $(date +%T) rc=$?"
