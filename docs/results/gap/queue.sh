#!/bin/bash
# Session 12: Pick with the tower 3 cm from the goal block instead of the thesis's 4 mm (CellConfig.tower_gap),
# sens and none, lambda = 0, the bundled pick3-sens settings at a reduced budget of 200k env steps each, one after
# the other on the 2 cores; then each evaluated on 3, 4 and row at its own gap and at the thesis's.
# Run from the repository root: nohup bash docs/results/gap/queue.sh > runs/gap/queue.log 2>&1 &
# (session 12 ran it from a snapshot, so that edits to the tree could not reach the runs: in a worktree of 335ea45,
# cd /work/gapwt && OUT=/work/main VENV=/work/main/.venv nohup bash docs/results/gap/queue.sh > /work/main/runs/gap/queue.log 2>&1 &)
set -u
OUT=${OUT:-.}
K=${VENV:-.venv}/bin/kuka-cell
for obs in sens none; do
  echo "=== train $obs $(date +%T)"
  $K train-agent --task pick --tower-height 3 --obs $obs --grasp-point fingers --tower-gap 0.03 \
    --total-steps 200000 --n-envs 4 --n-steps 512 --batch-size 256 --seed 1 --lr-schedule linear \
    --out $OUT/runs/gap/pick3-$obs-gap3 --no-progress --eval-episodes 0
done
for obs in sens none; do
  for gap in 0.03 0.004; do
    echo "=== evaluate $obs at gap $gap $(date +%T)"
    $K evaluate $OUT/runs/gap/pick3-$obs-gap3 --episodes 500 --heights 3 4 --layouts tower --tower-gap $gap --workers 2 \
      --json $OUT/docs/results/gap/pick3-$obs-gap3_tower_at$gap.json
    $K evaluate $OUT/runs/gap/pick3-$obs-gap3 --episodes 500 --heights 3 --layouts row --tower-gap $gap --workers 2 \
      --json $OUT/docs/results/gap/pick3-$obs-gap3_row_at$gap.json
  done
done
echo "=== end $(date +%T)"
# The scripted baseline on the same tests (run beside the training at nice 19, session 12):
# for gap in 0.03 0.004; do nice -n 19 $K evaluate scripted --episodes 500 --heights 3 4 --layouts tower --tower-gap $gap --workers 1 --json $OUT/docs/results/gap/scripted_tower_at$gap.json; nice -n 19 $K evaluate scripted --episodes 500 --heights 3 --layouts row --tower-gap $gap --workers 1 --json $OUT/docs/results/gap/scripted_row_at$gap.json; done
# Per-episode records for trace_vs_displacement.py (session 12, after bundled.sh):
# for obs in sens none; do $K evaluate $OUT/runs/gap/pick3-$obs-gap3 --episodes 500 --heights 3 --workers 2 --episodes-out $OUT/docs/results/gap/pick3-$obs-gap3_3on3_episodes.jsonl; done
# .venv/bin/python docs/results/gap/trace_vs_displacement.py docs/results/gap/pick3-*-gap3_3on3_episodes.jsonl > docs/results/gap/trace_vs_displacement.txt
