#!/usr/bin/env bash
# session 8: after the pick3-sens-fingers training ends, evaluate it (Table 3.4's tests), then the benches
# that need a quiet machine (reset, perception with both encoder engines, the simulator and the agent)
cd /work/main
K=.venv/bin/kuka-cell
R=docs/results
while pgrep -f "train-agent .*runs/pick3-sens-fingers" >/dev/null; do sleep 5; done
echo "=== $(date +%T) evaluate pick 3 on 3 (1000 episodes)"
$K evaluate runs/pick3-sens-fingers --episodes 1000 --heights 3 --episodes-out $R/pick3-sens-fingers_3on3_episodes.jsonl --json $R/pick3-sens-fingers_3on3.json --csv $R/pick3-sens-fingers_3on3.csv
echo "=== $(date +%T) evaluate pick 3 on 4, 2 and row (200 episodes each)"
$K evaluate runs/pick3-sens-fingers --episodes 200 --heights 4 2 --layouts tower --json $R/pick3-sens-fingers_tower.json --csv $R/pick3-sens-fingers_tower.csv --strips $R/strips
$K evaluate runs/pick3-sens-fingers --episodes 200 --heights 3 --layouts row --json $R/pick3-sens-fingers_row.json --csv $R/pick3-sens-fingers_row.csv
echo "=== $(date +%T) bench/reset_speed.py"
.venv/bin/python bench/reset_speed.py --rounds 5
echo "=== $(date +%T) bench/perception_speed.py --engines auto torch"
.venv/bin/python bench/perception_speed.py --engines auto torch --rounds 3 --steps 200
echo "=== $(date +%T) end"
