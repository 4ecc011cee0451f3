#!/usr/bin/env bash
# The whole test suite: sets the environment up if needed, then lint (ruff) and pytest.
# Extra arguments go to pytest (e.g. scripts/test.sh -k sim_node -x).
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
VENV=${KUKA_CELL_VENV:-$ROOT/.venv}
"$ROOT/scripts/setup.sh"
cd "$ROOT"
echo "test: lint (ruff check)"
"$VENV/bin/ruff" check .
echo "test: pytest"
exec "$VENV/bin/python" -m pytest "$@"
