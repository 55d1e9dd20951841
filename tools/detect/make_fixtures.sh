#!/usr/bin/env bash
# Build the reference venv (PyPI torch + transformers 5 + torchvision, ~5 GB once) and write
# the DETR parity fixtures into crates/detect/tests/fixtures/: all of them, or only the cases
# named (tools/detect/make_fixtures.sh basic_stride16).
set -euo pipefail
cd "$(dirname "$0")/../.."
VENV=tools/.venv-detect
if [ ! -x "$VENV/bin/python" ]; then
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install -q torch torchvision transformers safetensors pillow
fi
"$VENV/bin/python" tools/detect/make_fixtures.py crates/detect/tests/fixtures "$@"
du -sh crates/detect/tests/fixtures
