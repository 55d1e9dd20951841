#!/usr/bin/env bash
# PyTorch reference timings for crates/learn/benches/step.rs; writes tools/learn/torch_timings.json.
# Creates the (gitignored) venv tools/.venv-torch on first use: the CPU-only wheel when its
# index is reachable, else PyPI's default wheel (~5 GB with its CUDA libraries; a --no-deps
# install does not import: libtorch_cuda.so links libcudart/cublas/cudnn/nccl/...).
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
venv="$root/tools/.venv-torch"
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
  if ! "$venv/bin/pip" install -q torch --index-url https://download.pytorch.org/whl/cpu; then
    "$venv/bin/pip" install -q torch
  fi
fi
"$venv/bin/python" "$root/tools/learn/torch_bench.py" "${1:-$root/tools/learn/torch_timings.json}"
