#!/usr/bin/env bash
# Build the light numpy + scipy venv (tools/.venv-lsap) and write the assignment and matcher
# fixtures (crates/detect/tests/fixtures/{lsap_scipy,matcher_detr}.json) and the VOC metric
# cross-check (voc_eval_numpy.json). No torch needed.
# Usage: bash tools/detect/make_lsap_fixture.sh
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO="$(cd "$HERE/../.." && pwd)"
VENV="$REPO/tools/.venv-lsap"
PY="${PYTHON:-python3}"

if [ ! -x "$VENV/bin/python" ]; then
  "$PY" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install --quiet -r "$HERE/requirements-lsap.txt"

OUT="$REPO/crates/detect/tests/fixtures"
mkdir -p "$OUT"
"$VENV/bin/python" "$HERE/lsap_fixture.py" "$OUT"
if [ -f "$HERE/voc_eval_reference.py" ]; then
  "$VENV/bin/python" "$HERE/voc_eval_reference.py" "$OUT/voc_eval_numpy.json"
fi
ls -l "$OUT"
