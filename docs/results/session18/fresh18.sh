#!/bin/bash
# Session 18: a fresh clone of /work/main at REV. README's two commands, then issue 9 end to end from the clone at a
# REDUCED size (small datasets, tens of VAE steps: it checks that the documented commands work, not the numbers),
# the bundled VAE in the running graph (kuka-cell sim + kuka-cell perception, recorded with kuka-cell bag-record),
# and the benches of issue 9 from the clone's own venv. usage: docs/results/session18/fresh18.sh REV LOG
set -u
REV=$1; LOG=$(realpath -m $2); D=/work/fresh18; R=/work/fresh18-runs
rm -rf $D $R; mkdir -p $R; git clone -q /work/main $D && cd $D && git checkout -q $REV
K=.venv/bin/kuka-cell
step() {  # step NAME CMD...: run, print the exit code, seconds and the output's last lines
  local name=$1; shift; local t=$(date +%s)
  "$@" > $R/$name.log 2>&1; local rc=$?
  echo "## $name: exit $rc in $(( $(date +%s) - t )) s: $*"
  grep -v "^argv\|pybullet build" $R/$name.log | grep -v "^\s*$" | tail -${TAILN:-3} | sed 's/^/    /'
}
{
  echo "=== fresh clone of $(git rev-parse --short HEAD) $(date +%H:%M:%S)"
  step test scripts/test.sh
  step demo scripts/demo.sh
  for w in kuka reacher; do
    step collect-$w $K collect $R/data-$w --world $w --episodes 16 --steps 10 --seed 0 --no-progress
    step train-$w-action $K train-vae $R/data-$w --out $R/$w-action --kind action --steps 30 --action-steps 20 --seed 0 --no-progress
    step train-$w-vanilla $K train-vae $R/data-$w --out $R/$w-vanilla --kind vanilla --steps 30 --seed 0 --no-progress
    TAILN=12 step eval-$w $K eval-vae $R/$w-vanilla/model.pt $R/$w-action/model.pt --out $R/eval-$w --episodes 4 --steps 10 --seed 12345
    echo "    files: $(cd $R/eval-$w && ls | tr '\n' ' ')"
    step export-$w $K export-vae $R/$w-action/model.pt $R/$w-action-export/model.pt --metrics $R/eval-$w/metrics.json
  done
  echo "## the bundled VAE in the running graph: kuka-cell sim -p mode:=realtime, kuka-cell perception, 10 s recorded"
  $K sim --ros-args -p mode:=realtime > $R/sim.log 2>&1 & S=$!
  $K perception > $R/perception.log 2>&1 & P=$!
  TAILN=8 step record $K bag-record -o $R/bag --duration 10 latent reward goal_latent camera_xz/image_raw
  kill -INT $P $S; wait $P $S
  echo "    perception log: $(grep -v '^\s*$' $R/perception.log | head -2 | cut -c1-220 | tr '\n' ' ')"
  TAILN=8 step perception_speed .venv/bin/python bench/perception_speed.py --rounds 6 --steps 200
  TAILN=4 step vae_speed .venv/bin/python bench/vae_speed.py
  echo "=== end $(date +%H:%M:%S)"
} > $LOG 2>&1
