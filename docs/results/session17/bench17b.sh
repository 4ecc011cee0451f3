#!/bin/bash
# Session 17, after the place training: where a 1-cell PPO step's graph time goes (the agent_speed cell: pick 3 on 3),
# and the perception ratio again. Snapshot of REV (git worktree), the machine otherwise idle.
# usage: docs/results/session17/bench17b.sh REV LOG
set -u
REV=$1; LOG=$2
W=/work/bench17b
git -C /work/main worktree add --detach $W $REV >/dev/null 2>&1 || exit 1
cd $W
PY=/work/main/.venv/bin/python
export PYTHONPATH=$W
{
  echo "=== revision $(git rev-parse --short HEAD) $(date +%H:%M:%S)"
  for pin in same none; do
    echo "# .venv/bin/python bench/lockstep_trace.py --mode features --task pick --steps 400 --pin $pin"
    $PY bench/lockstep_trace.py --mode features --task pick --steps 400 --pin $pin 2>&1 | grep -v "^argv\|pybullet build"
  done
  echo "# .venv/bin/python bench/perception_speed.py --rounds 6 --steps 200"
  $PY bench/perception_speed.py --rounds 6 --steps 200 2>&1 | grep -v "^argv\|pybullet build"
  echo "=== end $(date +%H:%M:%S)"
} > $LOG 2>&1
cd /work/main && git worktree remove --force $W
