#!/bin/bash
# Session 12, 21:04-21:08: does Fast DDS's asynchronous publication (a sender thread, which could use the idle
# second core) shorten the lockstep step? bench/sim_speed.py with RMW_FASTRTPS_PUBLICATION_MODE for every process,
# alternating with the default (SYNCHRONOUS), at 1de7dd5 plus the uncommitted tower_gap edit (same cells at the
# default gap). Output: async_publication.log. Answer: no, about half the rate (0.45-0.52 against 0.72-0.94).
cd /work/main
for r in 1 2; do
 for mode in SYNCHRONOUS ASYNCHRONOUS; do
  echo "=== $mode round $r $(date +%T)"
  RMW_FASTRTPS_PUBLICATION_MODE=$mode .venv/bin/python bench/sim_speed.py --rounds 2 --busy-wait-us 0 2>&1 | grep -E "lockstep|same,|cameras|overhead"
 done
done
