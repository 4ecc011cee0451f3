#!/bin/bash
# session 10: queue13's resume trained nothing (the --total-steps 200000 bug fixed in this revision): resume
# place4-abs-none-fingers from 100k to 200k with the code of 6136c21, then evaluate
cd /work/main
export PYTHONPATH=/work/train-6136c21
source .venv/bin/activate
R=docs/results/fingers
set -x
date
kuka-cell train-agent --resume runs/place4-abs-none-fingers --total-steps 200000 --no-progress
date
kuka-cell evaluate runs/place4-abs-none-fingers --episodes 200 --heights 3 4 8 --workers 2 --json $R/place4-abs-none-fingers.json --csv $R/place4-abs-none-fingers.csv --episodes-out $R/place4-abs-none-fingers_episodes.jsonl --strips $R/strips
date
