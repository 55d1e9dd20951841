#!/usr/bin/env bash
# Build the ViSP reference program and regenerate the IBVS 4-points fixtures.
# Needs Debian 12 (ViSP 3.5.0 from apt). Run from anywhere; needs root (or
# sudo) only for the apt step, which is skipped when ViSP is already there.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
fixtures="$root/crates/run/tests/fixtures"

if ! dpkg -s libvisp-dev >/dev/null 2>&1 || ! command -v cmake >/dev/null || ! command -v g++ >/dev/null; then
  sudo_cmd=""
  [ "$(id -u)" -ne 0 ] && sudo_cmd="sudo"
  $sudo_cmd apt-get update
  $sudo_cmd apt-get install -y libvisp-dev cmake g++
fi

cmake -S "$here" -B "$here/build" -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "$here/build" -j"$(nproc)" >/dev/null
bin="$here/build/ibvs_4pts"

mkdir -p "$fixtures"
# ViSP prints "Excess velocity ..." on stdout when it saturates: drop stdout,
# the one-line summary of each run goes to stderr.
run() { "$bin" "$@" >/dev/null; }
# lambda = 0.5 contracts e by ~(1 - 0.5*0.04) a step: ~650 steps to 1e-6.
n=700
run --iters $n --interaction current --lambda 0.5 --out "$fixtures/visp_ibvs_4pts_current.csv"
run --iters $n --interaction desired --lambda 0.5 --out "$fixtures/visp_ibvs_4pts_desired.csv"
run --iters $n --interaction mean    --lambda 0.5 --out "$fixtures/visp_ibvs_4pts_mean.csv"
run --iters $n --interaction current --lambda 0.5 --continuous 4 --out "$fixtures/visp_ibvs_4pts_continuous.csv"
# These reach 1e-6 well within 200 steps.
run --iters 200 --interaction current --adaptive 4 0.4 30 --out "$fixtures/visp_ibvs_4pts_adaptive.csv"
# Extra: a gain (lambda = 4) high enough that vpSimulatorCamera saturates wz
# during the first steps.
run --iters 200 --interaction current --lambda 4 --out "$fixtures/visp_ibvs_4pts_saturated.csv"
