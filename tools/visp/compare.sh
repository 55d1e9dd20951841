#!/usr/bin/env bash
# Interleaved speed comparison of one IBVS task update, vservo vs ViSP 3.5 (see README.md here).
# Usage: tools/visp/compare.sh [ROUNDS]   (Debian 12 with libvisp-dev, cmake, g++; run from anywhere)
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
cd "$root"
rounds=${1:-8}
cmake -S tools/visp -B tools/visp/build -DCMAKE_BUILD_TYPE=Release >/dev/null
make -C tools/visp/build task_timing >/dev/null
bench=$(cargo bench -p vservo-servo --bench task --no-run 2>&1 | sed -n 's/.*Executable .*(\(.*\))/\1/p' | tail -1)
us() { awk '{v=$(NF-3); u=$(NF-2); if (u=="ns") v/=1000; if (u=="ms") v*=1000; printf "%.4f ", v}'; }
lines=()
for _ in $(seq 1 "$rounds"); do
  r=$("$bench" --bench 'task_update/8_features/(current|desired|mean)$|current_servo_run' \
        --warm-up-time 0.5 --measurement-time 1.5 2>&1 | grep -E "time:" | us)
  v=$(tools/visp/build/task_timing --reps 31 --inline-runs 2 | python3 -c '
import json, sys
d = json.load(sys.stdin)
s, r = d["start_pose"], d["servo_run"]["current"]
print(s["current"]["control_law"]["median_us"], s["desired"]["control_law"]["median_us"],
      s["mean"]["control_law"]["median_us"], r["create_and_control_law"]["median_us"])')
  echo "$r| $v"
  lines+=("$r $v")
done
printf '%s\n' "${lines[@]}" | python3 -c '
import statistics as st, sys
rows = [list(map(float, l.split())) for l in sys.stdin if l.strip()]
med = [st.median(c) for c in zip(*rows)]
names = ["current", "desired", "mean", "servo_run/warm", "servo_run/cold"]
visp = {"current": 5, "desired": 6, "mean": 7, "servo_run/warm": 8, "servo_run/cold": 8}
for i, n in enumerate(names):
    per_round = st.median(r[visp[n]] / r[i] for r in rows)
    print(f"{n:15s} vservo {med[i]:.3f} us  ViSP {med[visp[n]]:.3f} us  ratio of medians {med[visp[n]] / med[i]:.2f}  median per-round ratio {per_round:.2f}")
'
