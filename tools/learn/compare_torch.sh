#!/usr/bin/env bash
# burn (crates/learn/benches/step.rs, criterion) against PyTorch (torch_bench.py) in one run, on
# this machine, at 1 and 2 threads, median against median. Writes tools/learn/compare_torch.json
# and prints a Markdown table (the README's). Run it on an otherwise idle machine.
#   bash tools/learn/compare_torch.sh
# (the "host path" rows are vservo_learn::host, what TrainedModel::predict runs)
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
cd "$root"
crit="$root/target/criterion"
out="$root/tools/learn/compare_torch.json"
burn_json="$(mktemp)"
torch_json="$(mktemp)"
trap 'rm -f "$burn_json" "$torch_json"' EXIT
echo "{}" >"$burn_json"
# build once, then run that binary at each thread count (an edit to the tree during the run
# cannot change what is measured)
exe="$(cargo bench --workspace --bench step --no-run --message-format=json 2>/dev/null |
  python3 -c 'import json,sys
for l in sys.stdin:
    m = json.loads(l)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["target"]["name"] == "step":
        print(m["executable"])')"
[ -x "$exe" ] || { echo "could not build the step bench" >&2; exit 1; }
for t in 1 2; do
  # flex's matmuls use the rayon pool: RAYON_NUM_THREADS is burn's thread count
  RAYON_NUM_THREADS=$t CRITERION_HOME="$crit" "$exe" --bench --noplot
  python3 - "$crit" "$t" "$burn_json" <<'EOF'
import glob, json, os, sys
crit, threads, path = sys.argv[1], sys.argv[2], sys.argv[3]
res = json.load(open(path))
for est in glob.glob(os.path.join(crit, "**", "new", "estimates.json"), recursive=True):
    bench = json.load(open(os.path.join(os.path.dirname(est), "benchmark.json")))
    e = json.load(open(est))
    res.setdefault(bench["full_id"], {})[f"threads_{threads}"] = e["median"]["point_estimate"]
json.dump(res, open(path, "w"), indent=1)
EOF
done
bash "$root/tools/learn/torch_bench.sh" "$torch_json"
python3 - "$burn_json" "$torch_json" "$out" <<'EOF'
import json, sys
burn, torch, out = (json.load(open(sys.argv[1])), json.load(open(sys.argv[2])), sys.argv[3])
rows = []
def fmt(ns, unit):
    return f"{ns / 1e6:.2f} ms" if unit == "ms" else f"{ns / 1e3:.0f} µs"
for name in ("bilstm-kan", "bilstm-mlp"):
    for what, bid, tkey, unit, scale in (
        ("training step", f"train_step_b256_w10_h64/{name}", "train_step_ms_median", "ms", 1e6),
        ("inference, one window", f"infer_b1_w10_h64/{name}", "infer_us_median", "us", 1e3),
        ("inference, one window, host path", f"infer_b1_w10_all/{name}/host", "infer_us_median", "us", 1e3),
    ):
        for t in (1, 2):
            b = burn.get(bid, {}).get(f"threads_{t}")
            p = torch["models"][name][f"threads_{t}"][tkey] * scale
            if b is None:
                continue
            r = b / p
            ratio = f"{r:.2f}× slower" if r > 1.0 else f"{1 / r:.2f}× faster"
            rows.append((f"{name} {what}", t, fmt(b, unit), fmt(p, unit), ratio))
json.dump({"burn_median_ns": burn, "torch": torch, "rows": rows}, open(out, "w"), indent=1)
print(f"| BiLSTM (batch 256 for training, W = 10, hidden 64) | threads | burn `flex` | PyTorch {torch['torch']} | burn vs PyTorch |")
print("|---|---:|---:|---:|---|")
for r in rows:
    print(f"| {r[0]} | {r[1]} | {r[2]} | {r[3]} | {r[4]} |")
for bid in sorted(k for k in burn if k.startswith("bilstm_encoder") or k.startswith("infer_b1_w10_all")):
    v = burn[bid]
    print(f"{bid}: " + ", ".join(f"{k} {fmt(x, 'us')}" for k, x in sorted(v.items())))
print(f"wrote {out}")
EOF
