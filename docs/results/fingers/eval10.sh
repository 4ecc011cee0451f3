#!/bin/bash
# session 10: evaluations of the grasp_point=fingers policies (Tables 3.2 and 3.4), run from the snapshot a294623
cd /work/main
export PYTHONPATH=/work/eval-a29  # the code of a294623: edits in /work/main do not reach these evaluations
source .venv/bin/activate
R=docs/results/fingers
set -x
run() {  # policy name, then evaluate's test options
  local n=$1; shift
  kuka-cell evaluate runs/$n "$@" --workers 1 --json $R/$n.json --csv $R/$n.csv --episodes-out $R/${n}_episodes.jsonl --strips $R/strips
}
wait_for() { while [ ! -f runs/$1/card.json ]; do sleep 20; done; }
wait_for place4-rel-sens_no_gr-fingers
run place4-rel-sens_no_gr-fingers --episodes 200 --heights 3 4 8
wait_for place4-abs-none-fingers
run place4-abs-none-fingers --episodes 200 --heights 3 4 8
wait_for pick3-none-fingers
run pick3-none-fingers --episodes 200 --heights 3 4 --layouts tower
kuka-cell evaluate runs/pick3-none-fingers --episodes 200 --layouts row --workers 1 --json $R/pick3-none-fingers_row.json --csv $R/pick3-none-fingers_row.csv
date
