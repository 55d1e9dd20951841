#!/usr/bin/env bash
# Two vservo builds side by side on the servo detector, interleaved round by round (this
# machine's speed drifts over minutes): single-image inference of models/small-detr at 1 and
# 2 threads (`vservo detect bench`), and one DETR training epoch on 64 images with two replicas
# (tools/detect/small-detr.toml with epochs = 1, max_images = 64), wall-clock seconds.
# Usage: tools/detect/compare_builds.sh A_BIN B_BIN [ROUNDS=3]   (needs data/voc)
# Prints JSON Lines: {"round", "bin", "what", "threads" | "s", "r"}.
set -euo pipefail
cd "$(dirname "$0")/../.."
A=$1 B=$2 ROUNDS=${3:-3}
CFG=$(mktemp --suffix .toml)
OUTDIR=$(mktemp -d)
trap 'rm -rf "$CFG" "$OUTDIR"' EXIT
sed 's/^epochs = .*/epochs = 1/; s/^replicas = .*/replicas = 2\nmax_images = 64/' \
  tools/detect/small-detr.toml > "$CFG"
for r in $(seq 1 "$ROUNDS"); do
  for b in A B; do
    bin=$A; [ $b = B ] && bin=$B
    for t in 1 2; do
      j=$(RAYON_NUM_THREADS=$t "$bin" detect bench --weights small-detr --data data/voc \
            --images 10 --rounds 5 --json | tr -d '\n')
      echo "{\"round\":$r,\"bin\":\"$b\",\"what\":\"small-detr-infer\",\"threads\":$t,\"r\":$j}"
    done
    rm -rf "$OUTDIR/train"
    s=$(date +%s.%N)
    "$bin" detect train --data data/voc --out "$OUTDIR/train" --config "$CFG" > /dev/null 2>&1
    echo "{\"round\":$r,\"bin\":\"$b\",\"what\":\"train-epoch64-2rep\",\"s\":$(echo "$(date +%s.%N) - $s" | bc)}"
  done
done
