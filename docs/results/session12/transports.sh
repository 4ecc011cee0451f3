#!/bin/bash
# Session 12: does another Fast DDS builtin transport shorten the lockstep step? bench/sim_speed.py with
# FASTDDS_BUILTIN_TRANSPORTS for every process (DEFAULT: shared memory + UDPv4; UDPv4 only), alternating, on an
# otherwise idle machine. Output: transports.log. (rmw_cyclonedds_cpp, the other standard Jazzy RMW, is not on
# this machine's package index: `pip download ros-jazzy-rmw-cyclonedds-cpp` finds no distribution.)
cd "$(dirname "$0")/../../.."
for r in 1 2; do
 for t in DEFAULT UDPv4; do
  echo "=== $t round $r $(date +%T)"
  FASTDDS_BUILTIN_TRANSPORTS=$t .venv/bin/python bench/sim_speed.py --rounds 2 --busy-wait-us 0 2>&1 | grep -E "lockstep|same,|cameras|overhead"
 done
done
