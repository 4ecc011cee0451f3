#!/usr/bin/env bash
# The whole test suite: sets the environment up if needed, then lint (ruff: style, function sizes, imports),
# the layers (import-linter, .importlinter) and pytest.
# Extra arguments go to pytest (e.g. scripts/test.sh -k sim_node -x).
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
VENV=${KUKA_CELL_VENV:-$ROOT/.venv}
"$ROOT/scripts/setup.sh"
cd "$ROOT"
echo "test: lint (ruff check)"
"$VENV/bin/ruff" check .
echo "test: layers (import-linter)"
"$VENV/bin/lint-imports" --no-cache
echo "test: pytest"
exec "$VENV/bin/python" -m pytest "$@"
