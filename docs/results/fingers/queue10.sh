#!/bin/bash
# session 10: the bundled feature policies retrained with grasp_point=fingers (same commands as the link ones + --grasp-point fingers)
cd /work/train-e76
export PYTHONPATH=/work/train-e76  # a snapshot of e76cd47: edits in /work/main do not reach these runs
source /work/main/.venv/bin/activate
set -x
date
kuka-cell train-agent --task place --layout relative --tower-height 4 --obs sens_no_gr --grasp-point fingers --total-steps 80000 --n-steps 512 --batch-size 256 --seed 1 --out /work/main/runs/place4-rel-sens_no_gr-fingers --no-progress --eval-episodes 0
date
kuka-cell train-agent --task place --layout absolute --tower-height 4 --obs none --grasp-point fingers --total-steps 40000 --n-steps 512 --batch-size 256 --seed 1 --out /work/main/runs/place4-abs-none-fingers --no-progress --eval-episodes 0
date
kuka-cell train-agent --task pick --tower-height 3 --obs none --grasp-point fingers --total-steps 80000 --n-steps 512 --batch-size 256 --seed 1 --out /work/main/runs/pick3-none-fingers --no-progress --eval-episodes 0
date
