#!/bin/bash
# Session 18: the split first layer (NEW) against the revision before it (BASE), alternating A B A B on snapshots
# (git worktrees) of both, the machine otherwise idle: perception_speed, and the reward-mode trace of each.
# usage: docs/results/session18/bench18.sh BASE NEW LOG
set -u
BASE=$1; NEW=$2; LOG=$3
PY=/work/main/.venv/bin/python
for r in $BASE $NEW; do git -C /work/main worktree add --detach /work/b18-$r $r >/dev/null 2>&1 || exit 1; done
run() {  # run REV CMD...
  local rev=$1; shift
  echo "# [$rev] .venv/bin/python $*"
  (cd /work/b18-$rev && PYTHONPATH=/work/b18-$rev $PY "$@" 2>&1 | grep -v "^argv\|pybullet build\|WARN\|INFO")
}
{
  echo "=== base $(git -C /work/main rev-parse --short $BASE), new $(git -C /work/main rev-parse --short $NEW), $(date +%H:%M:%S)"
  for k in ${ROUNDS:-1 2}; do
    for r in $BASE $NEW; do run $r bench/perception_speed.py --rounds 4 --steps 200; done
  done
  for r in $BASE $NEW; do run $r bench/lockstep_trace.py --mode reward --steps 300; done
  echo "=== end $(date +%H:%M:%S)"
} > $LOG 2>&1
for r in $BASE $NEW; do git -C /work/main worktree remove --force /work/b18-$r; done
