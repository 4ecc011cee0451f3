#!/bin/bash
# Session 12: the bundled Pick policies (trained on the thesis's 4 mm gap) tested on a tower 3 cm away, the same
# tests as queue.sh (500 episodes each). Run from the repository root after queue.sh:
# nohup bash docs/results/gap/bundled.sh > runs/gap/bundled.log 2>&1 &
set -u
K=${VENV:-.venv}/bin/kuka-cell
for p in pick3-sens pick3-none; do
  echo "=== evaluate bundled $p at gap 0.03 $(date +%T)"
  $K evaluate rl_agent/models/$p --episodes 500 --heights 3 4 --layouts tower --tower-gap 0.03 --workers 2 \
    --json docs/results/gap/bundled-${p}_tower_at0.03.json
  $K evaluate rl_agent/models/$p --episodes 500 --heights 3 --layouts row --tower-gap 0.03 --workers 2 \
    --json docs/results/gap/bundled-${p}_row_at0.03.json
done
echo "=== end $(date +%T)"
