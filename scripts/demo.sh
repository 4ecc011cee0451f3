#!/usr/bin/env bash
# The closed-loop demo: sets the environment up if needed, starts sim_node and agent_node
# (the bundled PPO policy) in their own processes; they close the loop over ROS topics.
# Extra arguments go to 'kuka-cell demo' (see scripts/demo.sh --help).
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
VENV=${KUKA_CELL_VENV:-$ROOT/.venv}
"$ROOT/scripts/setup.sh" >&2
exec "$VENV/bin/kuka-cell" demo "$@"
