#!/usr/bin/env bash
# burn (crates/learn/benches/step.rs, criterion) against PyTorch (torch_bench.py) on this
# machine, at 1 and 2 threads, median against median. Writes tools/learn/compare_torch.json and
# prints a Markdown table (the README's). Run it on an otherwise idle machine.
#   bash tools/learn/compare_torch.sh            (ROUNDS=3 by default)
# This machine's speed drifts by up to 2× over minutes, so the training steps are measured in
# ROUNDS rounds, interleaved model by model (burn at 1 thread, PyTorch at 1 thread, burn at 2
# threads with one and two replicas, PyTorch at 2 threads, then the next model), so that both
# sides of a ratio are timed within a minute of each other; each side's figure is the median of
# its per-round medians, and every round is kept in the JSON. Inference is measured once. (The
# "host path" rows are vservo_learn::host, what TrainedModel::predict runs.)
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
cd "$root"
rounds="${ROUNDS:-3}"
crit="$root/target/criterion"
out="$root/tools/learn/compare_torch.json"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
# build once, then run that binary (an edit to the tree during the run cannot change what is
# measured)
exe="$(cargo bench --workspace --bench step --no-run --message-format=json 2>/dev/null |
  python3 -c 'import json,sys
for l in sys.stdin:
    m = json.loads(l)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["target"]["name"] == "step":
        print(m["executable"])')"
[ -x "$exe" ] || { echo "could not build the step bench" >&2; exit 1; }
collect() { # criterion dir, tag, output json
  python3 - "$1" "$2" "$3" <<'PY'
import glob, json, os, sys
crit, tag, path = sys.argv[1], sys.argv[2], sys.argv[3]
res = json.load(open(path)) if os.path.exists(path) else {}
for est in glob.glob(os.path.join(crit, "**", "new", "estimates.json"), recursive=True):
    bench = json.load(open(os.path.join(os.path.dirname(est), "benchmark.json")))
    e = json.load(open(est))
    res.setdefault(bench["full_id"], {})[tag] = e["median"]["point_estimate"]
json.dump(res, open(path, "w"), indent=1)
PY
}
models="bilstm-kan bilstm-mlp lstm-mlp tcn-mlp transformer-mlp"
for r in $(seq "$rounds"); do
  for m in $models; do
    for t in 1 2; do
      # flex's matmuls and the LSTM's two directions use the rayon pool: RAYON_NUM_THREADS is
      # burn's thread count; the 2-replica step (two single-threaded pools) runs at 2 only
      rm -rf "$work/crit"
      filter="^(train_step|encoder_step)_b256_w10_h64/$m\$"
      [ "$t" = 2 ] && filter="^(train_step|encoder_step)_b256_w10_h64/$m(/2-replicas)?\$"
      RAYON_NUM_THREADS=$t CRITERION_HOME="$work/crit" "$exe" --bench --noplot "$filter"
      collect "$work/crit" "r${r}_threads_$t" "$work/burn_train.json"
      TORCH_MODELS=$m TORCH_THREADS=$t TORCH_NO_INFER=1 \
        bash "$root/tools/learn/torch_bench.sh" "$work/torch_r${r}_${m}_t$t.json"
    done
  done
done
# PyTorch's inference (and its version), once
bash "$root/tools/learn/torch_bench.sh" "$work/torch_infer.json"
for t in 1 2; do
  rm -rf "$work/crit"
  RAYON_NUM_THREADS=$t CRITERION_HOME="$work/crit" "$exe" --bench --noplot "infer|bilstm_encoder"
  collect "$work/crit" "threads_$t" "$work/burn_infer.json"
done
python3 - "$work" "$rounds" "$out" <<'EOF2'
import json, statistics, sys
work, rounds, out = sys.argv[1], int(sys.argv[2]), sys.argv[3]
train = json.load(open(f"{work}/burn_train.json"))
infer = json.load(open(f"{work}/burn_infer.json"))
torch_infer = json.load(open(f"{work}/torch_infer.json"))
torch_version = torch_infer["torch"]
def torch_step(r, name, t):
    d = json.load(open(f"{work}/torch_r{r}_{name}_t{t}.json"))
    return d["models"][name][f"threads_{t}"]["train_step_ms_median"] * 1e6
med = statistics.median
def fmt(ns, unit):
    return f"{ns / 1e6:.2f} ms" if unit == "ms" else f"{ns / 1e3:.0f} µs"
rows, spread = [], {}
for name in ("bilstm-kan", "bilstm-mlp", "lstm-mlp", "tcn-mlp", "transformer-mlp"):
    group = "train_step" if name.startswith("bilstm") else "encoder_step"
    for t in (1, 2):
        b = [train[f"{group}_b256_w10_h64/{name}"][f"r{r}_threads_{t}"] for r in range(1, rounds + 1)]
        p = [torch_step(r, name, t) for r in range(1, rounds + 1)]
        spread[f"{name}/threads_{t}"] = {"burn_ns": b, "torch_ns": p}
        ratio = med(b) / med(p)
        rows.append((f"{name} training step", t, fmt(med(b), "ms"), fmt(med(p), "ms"),
                     f"{ratio:.2f}× slower" if ratio > 1.0 else f"{1 / ratio:.2f}× faster"))
        if t == 2:
            # TrainConfig::replicas = 2: the batch split over two single-threaded pools
            b = [train[f"{group}_b256_w10_h64/{name}/2-replicas"][f"r{r}_threads_2"] for r in range(1, rounds + 1)]
            spread[f"{name}/2-replicas"] = {"burn_ns": b, "torch_ns": p}
            ratio = med(b) / med(p)
            rows.append((f"{name} training step, 2 replicas", t, fmt(med(b), "ms"), fmt(med(p), "ms"),
                         f"{ratio:.2f}× slower" if ratio > 1.0 else f"{1 / ratio:.2f}× faster"))
    infers = [("inference, one window", f"infer_b1_w10_h64/{name}")] if group == "train_step" else []
    infers.append(("inference, one window, host path", f"infer_b1_w10_all/{name}/host"))
    for what, bid in infers:
        for t in (1, 2):
            b = infer[bid][f"threads_{t}"]
            p = torch_infer["models"][name][f"threads_{t}"]["infer_us_median"] * 1e3
            ratio = b / p
            rows.append((f"{name} {what}", t, fmt(b, "us"), fmt(p, "us"),
                         f"{ratio:.2f}× slower" if ratio > 1.0 else f"{1 / ratio:.2f}× faster"))
json.dump({"rounds": rounds, "burn_train_median_ns": train, "burn_infer_median_ns": infer,
           "torch_infer": torch_infer, "train_spread": spread, "rows": rows}, open(out, "w"), indent=1)
print(f"| model (batch 256 for training, W = 10, hidden 64) | threads | vservo | PyTorch {torch_version} | vservo vs PyTorch |")
print("|---|---:|---:|---:|---|")
for r in rows:
    print(f"| {r[0]} | {r[1]} | {r[2]} | {r[3]} | {r[4]} |")
for k, v in spread.items():
    print(f"{k}: burn rounds " + ", ".join(fmt(x, "ms") for x in v["burn_ns"]) +
          "; torch rounds " + ", ".join(fmt(x, "ms") for x in v["torch_ns"]))
for bid in sorted(k for k in infer if k.startswith("bilstm_encoder") or k.startswith("infer_b1_w10_all")):
    v = infer[bid]
    print(f"{bid}: " + ", ".join(f"{k} {fmt(x, 'us')}" for k, x in sorted(v.items())))
print(f"wrote {out}")
EOF2
