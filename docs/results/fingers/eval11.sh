#!/bin/bash
# session 11: the bundled Chapter 3 policies, evaluated over 2000 episodes per test as the thesis does,
# run from the snapshot c9854ed (/work/bench11: edits in /work/main do not reach these evaluations).
cd /work/main
export PYTHONPATH=/work/bench11
source .venv/bin/activate
R=docs/results/fingers/2000
mkdir -p $R
set -x
ev() {  # bundled policy, output tag, then evaluate's test options
  local n=$1 tag=$2; shift 2
  kuka-cell evaluate rl_agent/models/$n "$@" --episodes 2000 --workers 2 --json $R/$n$tag.json --csv $R/$n$tag.csv
}
date
ev pick3-sens "" --heights 3 4 --layouts tower
ev pick3-sens _row --heights 3 --layouts row
ev pick3-none "" --heights 3 4 --layouts tower
ev pick3-none _row --heights 3 --layouts row
ev place4-rel-sens_no_gr "" --heights 3 4 8
ev place4-abs-none "" --heights 3 4 8
date
