#!/bin/bash
# Session 18: a fresh clone of /work/main at REV, README's test command (setup included) and the demo.
# usage: docs/results/session18/fresh18c.sh REV LOG
set -u
REV=$1; LOG=$(realpath -m $2); D=/work/fresh18c
rm -rf $D; git clone -q /work/main $D && cd $D && git checkout -q $REV
{
  echo "=== fresh clone of $(git rev-parse --short HEAD) $(date +%H:%M:%S)"
  t=$(date +%s); scripts/test.sh > /tmp/fresh18c_test.log 2>&1; rc=$?
  echo "scripts/test.sh exit $rc in $(( $(date +%s) - t )) s: $(grep -E 'passed|failed' /tmp/fresh18c_test.log | tail -1)"
  t=$(date +%s); scripts/demo.sh > /tmp/fresh18c_demo.log 2>&1; rc=$?
  echo "scripts/demo.sh exit $rc in $(( $(date +%s) - t )) s: $(grep -E '^demo:' /tmp/fresh18c_demo.log | tail -2 | head -1)"
  echo "=== end $(date +%H:%M:%S)"
} > $LOG 2>&1
