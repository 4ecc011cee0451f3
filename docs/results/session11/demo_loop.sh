#!/bin/bash
# session 11: kuka-cell demo run N times (the command of test_visual_loop, on its tiny models: make_models.py),
# one line per run: exit code and whether every episode got its final reward. Run from a snapshot (REV) so
# edits in /work/main do not reach it:  git worktree add --detach /work/repro REV; N=40 ./demo_loop.sh
export PYTHONPATH=/work/repro
cd /work/repro
PY=/work/main/.venv/bin/python
M=${MODELS:-/tmp/rep/models}
for i in $(seq 1 ${N:-40}); do
  out=/tmp/rep/run$i
  rm -rf $out
  timeout 240 $PY -m kuka_cell.cli demo --world reacher --vae $M/vae.pt --policy $M/policy --episodes 2 --out $out \
    --order agent,perception,sim --namespace /vl$$x$i > $out.txt 2>&1
  rc=$?
  ok=$($PY -c "import json; r=json.load(open('$out/results.json')); print(all(e['final_latent_distance'] is not None for e in r['episodes']))" 2>/dev/null)
  echo "$i rc=$rc final_ok=$ok $(date +%T)"
done
