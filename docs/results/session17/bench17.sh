#!/bin/bash
# Session 17's benches, run on a snapshot of the revision given (git worktree), the machine otherwise idle.
# usage: docs/results/session17/bench17.sh REV LOG
set -u
REV=$1; LOG=$2
W=/work/bench17
git -C /work/main worktree add --detach $W $REV >/dev/null 2>&1 || exit 1
cd $W
PY=/work/main/.venv/bin/python
export PYTHONPATH=$W
{
  echo "=== revision $(git rev-parse --short HEAD) $(date +%H:%M:%S)"
  echo "# .venv/bin/python bench/agent_speed.py --rounds 3 --cells 1 2"
  $PY bench/agent_speed.py --rounds 3 --cells 1 2 2>&1 | grep -v "^argv\|pybullet build"
  echo "=== end $(date +%H:%M:%S)"
} > $LOG 2>&1
cd /work/main && git worktree remove --force $W
