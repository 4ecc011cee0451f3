#!/bin/bash
# Session 15 benches, from a snapshot: git worktree add --detach /work/bench15 REV
# Each block is the command, then its output (noise lines removed). Run with the machine otherwise idle:
#   nohup docs/results/session15/bench15.sh > docs/results/session15/bench15.log 2>&1 &
export PYTHONPATH=/work/bench15
cd /work/bench15
PY=/work/main/.venv/bin/python
echo "=== revision $(git rev-parse --short HEAD) $(date +%T)"
for cmd in "bench/sim_speed.py --rounds 5" "bench/render_views.py --png /tmp/views15.png" \
           "bench/perception_speed.py --rounds 6 --steps 200" \
           "bench/lockstep_trace.py --mode images --steps 300" "bench/lockstep_trace.py --mode reward --steps 300" \
           "bench/agent_speed.py --rounds 3 --cells 1 2"; do
  echo "# .venv/bin/python $cmd"
  $PY $cmd 2>&1 | grep -v -E "^pybullet build|^argv|\[INFO\]|\[WARN\]|^$"
  echo "=== $(date +%T)"
done
echo "=== end $(date +%T)"
