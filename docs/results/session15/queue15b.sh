#!/bin/bash
# Session 15, after queue15.sh: Table 4.2's Kuka rows at the small budget with the VAEs queue15.sh trained (fingers
# cells, today's render), from the same snapshot. Run from the repository root:
#   nohup docs/results/session15/queue15b.sh REV > runs/s15/queue15b.log 2>&1 &
set -u
REV=$1
W=/work/s15-$REV
export PYTHONPATH=$W
K=/work/main/.venv/bin/kuka-cell
D=/work/main/runs/s15
while ! grep -q "queue done" $D/queue15.log; do sleep 10; done
cd $W
echo "=== $(date +%T) reproduce"
$K reproduce table-4.2 --budget small --seed 1 --vaes $D --worlds kuka --out $D/table-4.2-kuka --no-progress
echo "=== $(date +%T) rc=$? queue done"
