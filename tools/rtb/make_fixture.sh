#!/usr/bin/env bash
# Build the roboticstoolbox-python venv, write the ER20 reference fixture
# (crates/robot/tests/fixtures/rtb_er20.json) and the timings (tools/rtb/rtb_timings.json).
# Usage: bash tools/rtb/make_fixture.sh [--no-timing]
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO="$(cd "$HERE/../.." && pwd)"
VENV="$REPO/tools/.venv-rtb"
PY="${PYTHON:-python3}"

if [ ! -x "$VENV/bin/python" ]; then
  "$PY" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install --quiet -r "$HERE/requirements.txt"

cd "$REPO"
"$VENV/bin/python" "$HERE/rtb_reference.py"
if [ "${1:-}" != "--no-timing" ]; then
  "$VENV/bin/python" "$HERE/rtb_timing.py"
fi
