#!/usr/bin/env bash
# session 4, after the Kuka VAEs: evaluate them; Reacher data and VAEs with the thicker, coloured arm; evaluate;
# then Table 4.2 at the small budget. Run from the repository root:
#   nohup docs/results/vae_queue_final.sh > runs/vae/queue_final.log 2>&1 &
set -u
K=.venv/bin/kuka-cell
D=runs/vae
run() { echo "=== $(date +%T) $*"; "$@"; echo "=== $(date +%T) rc=$?"; }
while pgrep -f "vae_queue_kuka.sh" >/dev/null; do sleep 5; done
run $K eval-vae $D/kuka-vanilla/model.pt $D/kuka-action/model.pt --out $D/eval-kuka --episodes 40 --steps 20 --seed 12345
run $K collect $D/data-reacher --world reacher --episodes 1000 --steps 20 --seed 0 --no-progress
run $K train-vae $D/data-reacher --out $D/reacher-action --kind action --steps 4000 --action-steps 1000 --seed 0 --no-progress
run $K train-vae $D/data-reacher --out $D/reacher-vanilla --kind vanilla --steps 4000 --seed 0 --no-progress
run $K eval-vae $D/reacher-vanilla/model.pt $D/reacher-action/model.pt --out $D/eval-reacher --episodes 40 --steps 20 --seed 12345
run $K reproduce table-4.2 --budget small --seed 1 --vaes $D --no-progress
