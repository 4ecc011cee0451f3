#!/bin/bash
# /work/bench11 is a snapshot: git worktree add --detach /work/bench11 c9854ed
# Session 11 benches: each block is the command, then its output (noise lines removed).
export PYTHONPATH=/work/bench11
cd /work/bench11
PY=/work/main/.venv/bin/python
echo "=== revision $(git rev-parse --short HEAD) $(date +%T)"
for cmd in "bench/sim_speed.py --rounds 5" "bench/agent_speed.py --rounds 4 --cells 1 2" "bench/perception_speed.py --rounds 6 --steps 200" \
           "bench/lockstep_trace.py --mode features --steps 300" "bench/lockstep_trace.py --mode images --steps 300" "bench/lockstep_trace.py --mode reward --steps 300"; do
  echo "# .venv/bin/python $cmd"
  $PY $cmd 2>&1 | grep -v -E "^pybullet build|^argv|\[INFO\]|\[WARN\]|^$"
  echo "=== $(date +%T)"
done
echo "=== end $(date +%T)"
