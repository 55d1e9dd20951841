#!/usr/bin/env bash
# DETR-R50 CPU speed, Rust (`vservo detect bench`) beside PyTorch + transformers
# (tools/detect/torch_speed.py), on the same random-weight folders and the same images, at 1 and
# 2 threads, 800x1333 and 480x640 pre-processing. Run on an otherwise idle machine.
# Needs ./target/release/vservo (cargo build --release) and the venv tools/.venv-torch
# (made here from requirements-torch.txt if missing, ~5 GB once).
# Writes JSON Lines to $OUT (default tools/detect/torch_speed.json): one {"impl", "size", "threads", "result"}
# per run (result: the JSON line that side printed).
# Env: IMAGES (3), ROUNDS (3), THREADS ("1 2"), SIZES ("480 800"), and VSERVO_BINS to time several
# builds in the same run, interleaved with PyTorch, as "label=path ..." (default "vservo=./target/release/vservo"),
# and MODULE_PATH=1 to time the first build also with `--module-path` (burn's convolutions and
# batch-norm instead of the folded inference trunk) as impl "<label>-module".
set -euo pipefail
cd "$(dirname "$0")/../.."
VENV=tools/.venv-torch
PY="$VENV/bin/python"
VSERVO=./target/release/vservo
IMAGES=${IMAGES:-3}
ROUNDS=${ROUNDS:-3}
THREADS=${THREADS:-1 2}
SIZES=${SIZES:-480 800}
OUT=${OUT:-tools/detect/torch_speed.json}
DATA=out/voc-speed

if [ ! -x "$PY" ]; then
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install -q -r tools/detect/requirements-torch.txt
fi
VSERVO_BINS=${VSERVO_BINS:-vservo=$VSERVO}
for lb in $VSERVO_BINS; do
  [ -x "${lb#*=}" ] || { echo "no ${lb#*=}: cargo build --release -p vservo first" >&2; exit 1; }
done

for s in $SIZES; do
  case $s in
    800) sz=800x1333 ;;
    480) sz=480x640 ;;
    *) echo "unknown size $s (800 or 480)" >&2; exit 1 ;;
  esac
  [ -f "out/detr-r50-$s/model.safetensors" ] || "$PY" tools/detect/torch_speed.py --make "out/detr-r50-$s" --size "$sz"
done
# 20 images: the sim's 70/15/15 split then puts 3 in test (10 would leave only 2)
[ -f "$DATA/ImageSets/Main/test.txt" ] || "$VSERVO" sim dataset --images 20 --seed 0 --out "$DATA"
ntest=$(grep -c . "$DATA/ImageSets/Main/test.txt")
[ "$ntest" -ge "$IMAGES" ] || echo "warning: $DATA test split has $ntest images < IMAGES=$IMAGES; both sides time $ntest" >&2

: > "$OUT"
emit() { # impl size threads json
  printf '{"impl":"%s","size":"%s","threads":%s,"result":%s}\n' "$1" "$2" "$3" "$4" | tee -a "$OUT"
}
for s in $SIZES; do
  for t in $THREADS; do
    for lb in $VSERVO_BINS; do
      r=$(RAYON_NUM_THREADS=$t "${lb#*=}" detect bench --weights "out/detr-r50-$s" --data "$DATA" \
            --images "$IMAGES" --rounds "$ROUNDS" --json | tr -d '\n')
      emit "${lb%%=*}" "$s" "$t" "$r"
    done
    if [ "${MODULE_PATH:-0}" = 1 ]; then
      lb=${VSERVO_BINS%% *}
      r=$(RAYON_NUM_THREADS=$t "${lb#*=}" detect bench --weights "out/detr-r50-$s" --data "$DATA" \
            --images "$IMAGES" --rounds "$ROUNDS" --json --module-path | tr -d '\n')
      emit "${lb%%=*}-module" "$s" "$t" "$r"
    fi
    r=$(OMP_NUM_THREADS=$t MKL_NUM_THREADS=$t "$PY" tools/detect/torch_speed.py --time "out/detr-r50-$s" \
          --data "$DATA" --n "$IMAGES" --rounds "$ROUNDS" --threads "$t" | tail -n 1)
    emit torch "$s" "$t" "$r"
  done
done
echo "wrote $OUT" >&2
