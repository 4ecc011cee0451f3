#!/bin/bash
# session 10: place4-abs-none-fingers stopped at 0.00 deterministic success after 40k steps (the link policy's budget):
# resume it to 100k, then evaluate; code of a294623
cd /work/main
export PYTHONPATH=/work/eval-a29
source .venv/bin/activate
R=docs/results/fingers
set -x
while [ ! -f runs/kuka-reach-latent-fingers/card.json ]; do sleep 20; done
date
kuka-cell train-agent --resume runs/place4-abs-none-fingers --total-steps 100000 --no-progress
date
kuka-cell evaluate runs/place4-abs-none-fingers --episodes 200 --heights 3 4 8 --workers 1 --json $R/place4-abs-none-fingers.json --csv $R/place4-abs-none-fingers.csv --episodes-out $R/place4-abs-none-fingers_episodes.jsonl --strips $R/strips
date
