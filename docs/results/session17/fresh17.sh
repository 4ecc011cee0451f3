#!/bin/bash
# session 17: a fresh clone of /work/main at REV: README's commands, then the perception bench from the clone's own venv
set -u
REV=$1; D=/work/fresh17; LOG=/work/main/runs/fresh17.log
rm -rf $D; git clone -q /work/main $D && cd $D && git checkout -q $REV
{
  echo "=== fresh clone of $(git rev-parse --short HEAD) $(date +%H:%M:%S)"
  t=$(date +%s); scripts/test.sh > /work/main/runs/fresh17_test.log 2>&1; rc=$?
  echo "scripts/test.sh exit $rc in $(( $(date +%s) - t )) s: $(grep -E 'passed|failed' /work/main/runs/fresh17_test.log | tail -1)"
  t=$(date +%s); scripts/demo.sh > /work/main/runs/fresh17_demo.log 2>&1; rc=$?
  echo "scripts/demo.sh exit $rc in $(( $(date +%s) - t )) s: $(grep -E 'demo:' /work/main/runs/fresh17_demo.log | tail -2 | tr '\n' ' ')"
  echo "# .venv/bin/python bench/perception_speed.py --rounds 6 --steps 200 (the clone's venv)"
  .venv/bin/python bench/perception_speed.py --rounds 6 --steps 200 2>&1 | grep -E "^round .* paired|^sim_node alone|^through|^paired|^encode"
  echo "=== end $(date +%H:%M:%S)"
} > $LOG 2>&1
