#!/bin/bash
# session 10: the bundled Kuka latent policy retrained on the fingers cell (its card's command + --grasp-point fingers),
# after the feature policies (queue10.sh); code of a294623
cd /work/main
export PYTHONPATH=/work/eval-a29
source .venv/bin/activate
set -x
while [ ! -f runs/pick3-none-fingers/card.json ]; do sleep 20; done
date
kuka-cell train-agent --task reach --obs latent --reward state-similarity --vae perception_vae/models/kuka-action/model.pt --goal fixed --max-steps 20 --total-steps 48000 --seed 1 --n-steps 512 --batch-size 256 --eval-episodes 0 --grasp-point fingers --out runs/kuka-reach-latent-fingers --no-progress
date
kuka-cell evaluate runs/kuka-reach-latent-fingers --episodes 20 --workers 1 --json docs/results/fingers/kuka-reach-latent-fingers-eval.json
date
