#!/bin/bash
# Session 18: in-process encode times before (BASE, no split) and after (NEW) the split first layer, alternating
# A B A B on snapshots (git worktrees), then NEW's reward-mode trace with the perception hop split in two.
# The machine otherwise idle. usage: docs/results/session18/bench18c.sh BASE NEW LOG
set -u
BASE=$1; NEW=$2; LOG=$(realpath -m $3)
PY=/work/main/.venv/bin/python
B=$(git -C /work/main rev-parse --short $BASE); N=$(git -C /work/main rev-parse --short $NEW)
for r in $B $N; do git -C /work/main worktree add --detach /work/b18c-$r $r >/dev/null 2>&1 || exit 1; done
cp /work/main/bench/encode_speed.py /tmp/encode_speed18.py  # the same bench for both (BASE has none)
run() {  # run REV CMD...
  local rev=$1; shift
  echo "# [$rev] .venv/bin/python $*"
  (cd /work/b18c-$rev && PYTHONPATH=/work/b18c-$rev $PY "$@" 2>&1 | grep -v "^argv\|pybullet build\|WARN\|INFO")
}
{
  echo "=== base $B, new $N, $(date +%H:%M:%S); encode_speed.py is the new revision's, run on both"
  for k in 1 2; do
    for r in $B $N; do run $r /tmp/encode_speed18.py --checkpoint /work/b18c-$r/perception_vae/models/kuka-action/model.pt; done
  done
  for k in 1 2; do run $N bench/lockstep_trace.py --mode reward --steps 300; done
  echo "=== end $(date +%H:%M:%S)"
} > $LOG 2>&1
for r in $B $N; do git -C /work/main worktree remove --force /work/b18c-$r; done
