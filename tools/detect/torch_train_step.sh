#!/usr/bin/env bash
# One DETR training step, vservo (`vservo detect bench --train`) beside PyTorch + transformers
# (tools/detect/torch_train_step.py), on the same model folder and the same fixed batch, at 1 and
# 2 threads (vservo also with replicas = 2 at 2 threads). Run on an otherwise idle machine.
# Needs a vservo binary ($VSERVO, default ./target/release/vservo) and tools/.venv-torch
# (tools/detect/requirements-torch.txt). Env: WEIGHTS (small-detr), DATA (data/voc-cv), SPLIT
# (train), BATCH (4), SHORT (240), ROUNDS (5). Writes JSON Lines to $OUT
# (default tools/detect/torch_train_step.json).
set -euo pipefail
cd "$(dirname "$0")/../.."
PY=tools/.venv-torch/bin/python
VSERVO=${VSERVO:-./target/release/vservo}
WEIGHTS=${WEIGHTS:-models/small-detr}
DATA=${DATA:-data/voc-cv}
SPLIT=${SPLIT:-train}
BATCH=${BATCH:-4}
SHORT=${SHORT:-240}
ROUNDS=${ROUNDS:-5}
OUT=${OUT:-tools/detect/torch_train_step.json}
cfg=$(mktemp --suffix .toml)
trap 'rm -f "$cfg" "$cfg.r2"' EXIT
printf 'scales = [%s]\nmax_size = 427\n' "$SHORT" > "$cfg"
printf 'scales = [%s]\nmax_size = 427\nreplicas = 2\n' "$SHORT" > "$cfg.r2"
: > "$OUT"
for t in 1 2; do
  line=$(RAYON_NUM_THREADS=$t "$VSERVO" detect bench --train --weights "$WEIGHTS" --data "$DATA" \
    --split "$SPLIT" --batch "$BATCH" --rounds "$ROUNDS" --config "$cfg" --json)
  echo "{\"impl\": \"vservo\", \"replicas\": 1, \"result\": $line}" | tee -a "$OUT"
  if [ "$t" = 2 ]; then
    line=$(RAYON_NUM_THREADS=$t "$VSERVO" detect bench --train --weights "$WEIGHTS" --data "$DATA" \
      --split "$SPLIT" --batch "$BATCH" --rounds "$ROUNDS" --config "$cfg.r2" --json)
    echo "{\"impl\": \"vservo\", \"replicas\": 2, \"result\": $line}" | tee -a "$OUT"
  fi
  line=$("$PY" tools/detect/torch_train_step.py --weights "$WEIGHTS" --data "$DATA" --split "$SPLIT" \
    --batch "$BATCH" --short "$SHORT" --rounds "$ROUNDS" --threads "$t" 2>/dev/null)
  echo "{\"impl\": \"pytorch\", \"result\": $line}" | tee -a "$OUT"
done
