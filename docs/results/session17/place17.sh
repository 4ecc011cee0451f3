#!/bin/bash
# Session 17: place 4 (relative, sens_no_gr, fingers) trained for 300k env steps with 4 envs and a linear
# learning rate (the bundled policy had 80k steps, 2 envs, constant rate), then evaluated as eval11.sh
# evaluated the bundled one: 2000 episodes on 3, 4 and 8. Run from a snapshot of revision REV.
# usage: docs/results/session17/place17.sh REV
set -u
REV=$1
W=/work/train17
git -C /work/main worktree add --detach $W $REV >/dev/null 2>&1 || true
export PYTHONPATH=$W
KC=/work/main/.venv/bin/kuka-cell
OUT=/work/main/runs/place4-rel-sens_no_gr-300k
R=/work/main/docs/results/session17
date
set -x
$KC train-agent --task place --layout relative --tower-height 4 --obs sens_no_gr --grasp-point fingers \
  --total-steps 300000 --n-envs 4 --n-steps 512 --batch-size 256 --seed 1 --lr-schedule linear \
  --out $OUT --no-progress --eval-episodes 0
date
$KC evaluate $OUT --heights 3 4 8 --episodes 2000 --workers 2 --json $R/place4-rel-sens_no_gr-300k.json \
  --csv $R/place4-rel-sens_no_gr-300k.csv
date
