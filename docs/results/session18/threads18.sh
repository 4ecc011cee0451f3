#!/bin/bash
# Session 18: perception_node's encoder on 1 or 2 onnxruntime threads (-p torch_threads), alternating 1 2 1 2,
# on a snapshot of REV, the machine otherwise idle. usage: docs/results/session18/threads18.sh REV LOG
set -u
REV=$1; LOG=$(realpath -m $2); W=/work/t18
git -C /work/main worktree add --detach $W $REV >/dev/null 2>&1 || exit 1
cd $W
{
  echo "=== revision $(git rev-parse --short HEAD) $(date +%H:%M:%S)"
  for t in 1 2 1 2; do
    echo "# .venv/bin/python bench/perception_speed.py --rounds 3 --steps 200 --torch-threads $t"
    PYTHONPATH=$W /work/main/.venv/bin/python bench/perception_speed.py --rounds 3 --steps 200 --torch-threads $t 2>&1 \
      | grep -v "^argv\|pybullet build\|WARN\|INFO"
  done
  echo "=== end $(date +%H:%M:%S)"
} > $LOG 2>&1
cd /work/main && git worktree remove --force $W
