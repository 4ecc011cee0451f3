#!/bin/bash
# session 11: where a lockstep features step goes, with the processes placed by the OS, both on one CPU, and on
# separate CPUs (bench/lockstep_trace.py --pin), two rounds each, alternating; output in trace_pins.log
# SNAPSHOT (default /work/bench11) is a snapshot: git worktree add --detach /work/bench11 c9854ed
export PYTHONPATH=${SNAPSHOT:-/work/bench11}
cd $PYTHONPATH
for r in 1 2; do
  for pin in none separate same; do
    echo "# round $r: .venv/bin/python bench/lockstep_trace.py --mode features --steps 300 --pin $pin"
    /work/main/.venv/bin/python bench/lockstep_trace.py --mode features --steps 300 --pin $pin 2>&1 \
      | grep -v -E "^pybullet build|^argv|\[INFO\]|\[WARN\]|^$"
  done
done
