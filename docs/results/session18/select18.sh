#!/bin/bash
# Session 18: kuka-cell select-policy on session 17's 300k place run (docs/results/session17/place17.sh made it):
# every checkpoint (20k .. 300k) and the final model scored by 200 deterministic episodes on its training cell
# (place 4, seeds 7,000,000+i), then the chosen RUN/best evaluated as the bundled policy was (2000 episodes on 3, 4, 8,
# evaluate's seeds 0..1999), and the bundled policy again in the same run. usage: select18.sh LOG
set -u
LOG=$(realpath -m $1)
KC=/work/main/.venv/bin/kuka-cell
RUN=/work/main/runs/place4-rel-sens_no_gr-300k
R=/work/main/docs/results/session18
{
  echo "=== revision $(git -C /work/main rev-parse --short HEAD) $(date +%H:%M:%S)"
  echo "# kuka-cell select-policy $RUN --episodes 200 --workers 2"
  $KC select-policy $RUN --episodes 200 --workers 2
  cp $RUN/selection.json $R/place4-300k-selection.json
  cp $RUN/best/card.md $R/place4-300k-best-card.md
  for p in $RUN/best /work/main/rl_agent/models/place4-rel-sens_no_gr; do
    echo "# kuka-cell evaluate $p --heights 3 4 8 --episodes 2000 --workers 2"
    $KC evaluate $p --heights 3 4 8 --episodes 2000 --workers 2 --json $R/place4-$(basename $p)-eval.json
  done
  echo "=== end $(date +%H:%M:%S)"
} > $LOG 2>&1
