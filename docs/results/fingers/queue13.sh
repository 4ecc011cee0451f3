#!/bin/bash
# session 10: place4-abs-none-fingers at 100k: 0.37 deterministic on 4 (training episodes 0.82): resume to 200k, then evaluate; code of a294623
cd /work/main
export PYTHONPATH=/work/eval-a29
source .venv/bin/activate
R=docs/results/fingers
set -x
date
kuka-cell train-agent --resume runs/place4-abs-none-fingers --total-steps 200000 --no-progress
date
kuka-cell evaluate runs/place4-abs-none-fingers --episodes 200 --heights 3 4 8 --workers 2 --json $R/place4-abs-none-fingers.json --csv $R/place4-abs-none-fingers.csv --episodes-out $R/place4-abs-none-fingers_episodes.jsonl --strips $R/strips
date
