#!/usr/bin/env bash
# Build the numpy venv (tools/.venv-plan), write the 3-5-3 parity fixture
# (crates/plan/tests/fixtures/plan353_numpy.json) and time one candidate evaluation in numpy.
# Usage: bash tools/plan/make_fixture.sh [--no-timing]
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO="$(cd "$HERE/../.." && pwd)"
VENV="$REPO/tools/.venv-plan"
PY="${PYTHON:-python3}"

if [ ! -x "$VENV/bin/python" ]; then
  "$PY" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install --quiet -r "$HERE/requirements.txt"

cd "$REPO"
"$VENV/bin/python" "$HERE/plan353.py" --fixture crates/plan/tests/fixtures/plan353_numpy.json
if [ "${1:-}" != "--no-timing" ]; then
  "$VENV/bin/python" "$HERE/plan353.py" --timing
fi
