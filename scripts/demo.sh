#!/usr/bin/env bash
# The closed-loop demo: sets the environment up if needed, starts sim_node in its own
# process and drives it through the ROS graph until the goals are reached.
# Extra arguments go to 'kuka-cell demo' (see scripts/demo.sh --help).
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
VENV=${KUKA_CELL_VENV:-$ROOT/.venv}
"$ROOT/scripts/setup.sh" >&2
exec "$VENV/bin/kuka-cell" demo "$@"
