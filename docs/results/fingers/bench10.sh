#!/bin/bash
# session 10 benches at HEAD, machine otherwise idle (after queue14)
cd /work/main
while pgrep -f "queue14.sh" >/dev/null; do sleep 10; done
echo "=== revision $(git rev-parse --short HEAD) $(date +%T)"
echo "# .venv/bin/python bench/agent_speed.py --rounds 2 --cells 1 2"
.venv/bin/python bench/agent_speed.py --rounds 2 --cells 1 2
echo "=== $(date +%T)"
echo "# .venv/bin/python bench/perception_speed.py --rounds 4 --steps 150"
.venv/bin/python bench/perception_speed.py --rounds 4 --steps 150
echo "=== $(date +%T)"
echo "# .venv/bin/python bench/sim_speed.py --rounds 2"
.venv/bin/python bench/sim_speed.py --rounds 2
echo "=== end $(date +%T)"
