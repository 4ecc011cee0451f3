#!/bin/bash
# Session 16 benches, from a snapshot: git worktree add --detach /work/bench16 REV
# Each block is the command, then its output (noise lines removed). Run with the machine otherwise idle:
#   nohup docs/results/session16/bench16.sh > docs/results/session16/bench16.log 2>&1 &
export PYTHONPATH=/work/bench16
cd /work/bench16
PY=/work/main/.venv/bin/python
echo "=== revision $(git rev-parse --short HEAD) $(date +%T)"
for cmd in "bench/render_views.py --png /tmp/views16.png" "bench/sim_speed.py --rounds 5" \
           "bench/perception_speed.py --rounds 6 --steps 200" \
           "bench/lockstep_trace.py --mode images --steps 300" "bench/lockstep_trace.py --mode reward --steps 300" \
           "bench/agent_speed.py --rounds 3 --cells 1 2"; do
  echo "# .venv/bin/python $cmd"
  $PY $cmd 2>&1 | grep -v -E "^pybullet build|^argv|\[INFO\]|\[WARN\]|^$"
  echo "=== $(date +%T)"
done
echo "=== end $(date +%T)"
