#!/usr/bin/env bash
# Regenerates crates/learn/tests/fixtures/kan_efficient.json from the efficient-kan reference.
# Creates the (gitignored) venv tools/.venv-learn with numpy on first use.
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
venv="$root/tools/.venv-learn"
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q numpy
fi
"$venv/bin/python" "$root/tools/learn/kan_reference.py" "$root/crates/learn/tests/fixtures/kan_efficient.json"
