#!/bin/bash
# Session 15: the Kuka VAEs and the bundled Kuka latent policy again, on today's default cells (grasp_point
# fingers; the bundled ones were trained on link cells) and today's render (arm meshes at kuka_sim.lowpoly.RATIO
# = 0.05), with the commands and budgets of the bundled ones (docs/results/chapter4.md, README), from a snapshot
# of revision REV. Run from the repository root:
#   nohup docs/results/session15/queue15.sh REV > runs/s15/queue15.log 2>&1 &
set -u
REV=$1
W=/work/s15-$REV
[ -d $W ] || git worktree add --detach $W $REV
export PYTHONPATH=$W
K=/work/main/.venv/bin/kuka-cell
D=/work/main/runs/s15
mkdir -p $D
run() { echo "=== $(date +%T) $*"; "$@"; echo "=== $(date +%T) rc=$?"; }
cd $W
run $K collect $D/data-kuka --world kuka --episodes 1000 --steps 20 --seed 0 --no-progress
run $K train-vae $D/data-kuka --out $D/kuka-action --kind action --steps 3000 --action-steps 1000 --seed 0 --no-progress
run $K export-vae $D/kuka-action/model.pt $D/kuka-action-export/model.pt
run $K train-agent --task reach --obs latent --reward state-similarity --vae $D/kuka-action-export/model.pt --goal fixed --max-steps 20 --total-steps 48000 --seed 1 --n-steps 512 --batch-size 256 --eval-episodes 0 --out $D/kuka-reach-latent --no-progress
run $K evaluate $D/kuka-reach-latent --episodes 20 --workers 1 --json $D/kuka-reach-latent-eval.json
run $K train-vae $D/data-kuka --out $D/kuka-vanilla --kind vanilla --steps 3000 --seed 0 --no-progress
run $K eval-vae $D/kuka-vanilla/model.pt $D/kuka-action/model.pt --out $D/eval-kuka --episodes 40 --steps 20 --seed 12345
echo "=== $(date +%T) queue done"
