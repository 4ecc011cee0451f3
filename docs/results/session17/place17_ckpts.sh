#!/bin/bash
# Session 17: the 300k place run's checkpoints, deterministic, 500 episodes on 4 (the training height) and 8,
# to see whether its deterministic success rose and fell during training (the final model: place17.log).
set -u
KC=/work/main/.venv/bin/kuka-cell
RUN=/work/main/runs/place4-rel-sens_no_gr-300k
R=/work/main/docs/results/session17
set -x
for k in 80000 160000 240000; do
  $KC evaluate $RUN/checkpoints/ckpt_${k}_steps.zip --heights 4 8 --episodes 500 --workers 2 --json $R/place4-rel-300k-ckpt${k}.json
done
date
