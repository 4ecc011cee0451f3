#!/bin/bash
# Session 14 benches, from a snapshot: git worktree add --detach /work/bench14 REV
# Each block is the command, then its output (noise lines removed). Run with the machine otherwise idle.
export PYTHONPATH=/work/bench14
cd /work/bench14
PY=/work/main/.venv/bin/python
echo "=== revision $(git rev-parse --short HEAD) $(date +%T)"
for cmd in "bench/agent_speed.py --rounds 3 --cells 1 2" "bench/perception_speed.py --rounds 6 --steps 200" \
           "bench/sim_speed.py --rounds 5" \
           "bench/lockstep_trace.py --mode images --steps 300" "bench/lockstep_trace.py --mode reward --steps 300"; do
  echo "# .venv/bin/python $cmd"
  $PY $cmd 2>&1 | grep -v -E "^pybullet build|^argv|\[INFO\]|\[WARN\]|^$"
  echo "=== $(date +%T)"
done
echo "=== end $(date +%T)"
