#!/bin/bash
# Session 12: test_visual_loop's demo command (tiny models of docs/results/session11/make_models.py) run N times from
# a snapshot; one line per run: exit code, every episode's final reward, and the agent's commands in the bag (the test
# wants >= 8: 2 episodes x 4). git worktree add --detach /work/repro REV; N=15 ./demo_bag_loop.sh
export PYTHONPATH=/work/repro
cd /work/repro
PY=/work/main/.venv/bin/python
M=${MODELS:-/tmp/rep/models}
for i in $(seq 1 ${N:-15}); do
  out=/tmp/rep/bagrun$i
  rm -rf $out
  timeout 240 $PY -m kuka_cell.cli demo --world reacher --vae $M/vae.pt --policy $M/policy --episodes 2 --out $out \
    --order agent,perception,sim --namespace /vb$$x$i > $out.txt 2>&1
  rc=$?
  cmds=$($PY -c "
from rosbags.rosbag2 import Reader
with Reader('$out/bag') as r: print(sum(1 for c, _, _ in r.messages() if c.topic.endswith('/joint_shift')))" 2>/dev/null)
  warm=$(grep -o "[0-9]* warm-up episode" $out.txt | head -1)
  echo "$i rc=$rc joint_shift_in_bag=$cmds ${warm:-no warm-up} $(date +%T)"
done
