#!/bin/bash
# Collection (perception_vae.data.collect, what kuka-cell collect runs) before (9b562cf: the table and the
# Reacher's floor rasterised every frame) and after the backdrop (HEAD), alternating, from snapshots; then the
# datasets' bytes compared. The Python call, not the command: at 9b562cf the command refused --world reacher
# (fixed at 9987d5e). collect_ab_first.log is the first run (the command, 40 episodes), which found a pixel
# that differed (fixed at fa0eba6) and the Reacher refusal. Machine otherwise idle:
#   nohup docs/results/session16/collect_ab.sh > docs/results/session16/collect_ab.log 2>&1 &
set -u
PY=/work/main/.venv/bin/python
OUT=/tmp/collect_ab
EPISODES=${EPISODES:-100}
rm -rf $OUT; mkdir -p $OUT
git -C /work/main worktree add --detach -q /work/ab_before 9b562cf
git -C /work/main worktree add --detach -q /work/ab_after HEAD
echo "=== before 9b562cf, after $(git -C /work/ab_after rev-parse --short HEAD) $(date +%T); $EPISODES episodes of 20 steps, seed 0"
for round in 1 2; do
  for side in before after; do
    [ $round = 2 ] && side=$([ $side = before ] && echo after || echo before)  # round 2 in the other order
    for world in kuka reacher; do
      dir=$OUT/$side-$world-$round
      s=$(date +%s.%N)
      (cd /work/ab_$side && PYTHONPATH=/work/ab_$side $PY -c "from perception_vae.data import collect
collect('$dir', '$world', episodes=$EPISODES, steps=20, seed=0, progress=False)" > /dev/null 2>&1) \
        || echo "FAILED $side $world"
      e=$(date +%s.%N)
      printf "round %s %-6s %-7s %6.1f s\n" $round $side $world $(echo "$e - $s" | bc)
    done
  done
done
for world in kuka reacher; do
  $PY - $OUT/before-$world-1 $OUT/after-$world-1 $world <<'PYEOF'
import json, sys
from pathlib import Path
import numpy as np
a, b, world = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3]
frames = differ = 0
for shard in json.loads((a / "index.json").read_text())["shards"]:
    x, y = np.load(a / shard["file"]), np.load(b / shard["file"])
    for key in x.files:
        if key in ("obs", "next_obs"):
            frames += len(x[key])
            differ += int((x[key] != y[key]).reshape(len(x[key]), -1).any(axis=1).sum())
        elif not np.array_equal(x[key], y[key]):
            print(f"{world}: {shard['file']} {key} differs")
same = all((a / s["file"]).read_bytes() == (b / s["file"]).read_bytes()
           for s in json.loads((a / "index.json").read_text())["shards"])
print(f"{world}: {differ} of {frames} images differ between before and after; shard files "
      + ("byte-identical" if same else "NOT byte-identical"))
PYEOF
done
git -C /work/main worktree remove --force /work/ab_before
git -C /work/main worktree remove --force /work/ab_after
echo "=== end $(date +%T)"
