#!/bin/bash
# Session 14: this session's two changes on the lockstep image path (sim_node publishes camera_info, clock and
# joint_states after the images; perception stacks the cameras through kuka_cell.images.stack_channels) against
# the session's starting revision, alternating, on an otherwise idle machine. Snapshots:
#   git worktree add --detach /work/ab_old c4ca62e; git worktree add --detach /work/ab_new REV
PY=/work/main/.venv/bin/python
for r in 1 2 3; do
  for side in old new; do
    cd /work/ab_$side
    echo "=== round $r $side $(git rev-parse --short HEAD) $(date +%T)"
    PYTHONPATH=/work/ab_$side $PY bench/sim_speed.py --rounds 1 --steps 300 2>&1 | grep -E "^in-process core, two|^sim_node lockstep"
    PYTHONPATH=/work/ab_$side $PY bench/perception_speed.py --rounds 2 --steps 200 2>&1 | grep -E "ratio|images|reward" | grep -v -E "\[INFO\]|\[WARN\]"
  done
done
echo "=== end $(date +%T)"
