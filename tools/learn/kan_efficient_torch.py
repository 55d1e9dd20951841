#!/usr/bin/env python3
"""KAN parity fixture from efficient-kan itself (Blealtan/efficient-kan, `KANLinear` in
src/efficient_kan/kan.py, run unmodified in PyTorch), for crates/learn/tests/kan_parity.rs.

efficient-kan is not on PyPI and its code is not part of this repository: point the script at
a checkout of it. The fixture was made from commit 7b6ce1c87f18c8bc90c208f6b494042344216b11
(2024-07-03, the repository's head); the script refuses a `kan.py` whose SHA-256 differs:

    git clone https://github.com/Blealtan/efficient-kan /tmp/efficient-kan
    python3 -m venv tools/.venv-torch             # gitignored (/tools/.venv*)
    tools/.venv-torch/bin/pip install torch numpy  # the CPU path of PyPI's wheel is all it uses
    tools/.venv-torch/bin/python tools/learn/kan_efficient_torch.py /tmp/efficient-kan \
        crates/learn/tests/fixtures/kan_efficient_torch.json

Everything runs in float64 on weights and inputs rounded to float32 (what the Rust layer
holds), so the fixture is efficient-kan's exact answer on the Rust side's own numbers.

Two layers, both initialised by efficient-kan's own `reset_parameters` (seeded, with
`scale_noise=1` so that the spline branch weighs as much as the SiLU one):

* "scaled": the default `enable_standalone_scale_spline=True`. Recorded: the weights, the
  B-spline bases, the forward and the regularisation loss on inputs inside and outside the
  grid; then `update_grid` on a batch, and what it leaves: the grid, `spline_weight`,
  `spline_scaler` (kept as it was), efficient-kan's own forward after the update, and the
  forward after the update with `spline_scaler` set to 1 (what vservo's update gives, see
  crates/learn/src/kan.rs: efficient-kan refits `spline_weight` to the *scaled* spline output
  but keeps the scaler, so its update multiplies each edge's spline by its scaler once more).
* "unscaled": `enable_standalone_scale_spline=False` (no scaler, i.e. a scaler of 1), where
  efficient-kan's update keeps the function: its forward after `update_grid` is compared
  with vservo's as it is.
"""
import hashlib
import importlib.util
import json
import os
import sys

import torch

COMMIT = "7b6ce1c87f18c8bc90c208f6b494042344216b11"
KAN_PY_SHA256 = "c2b984359fe483640fcc2313570bbbd2128eede99bdbf0fa586ec8e0e1a1ecb7"


def load_efficient_kan(root):
    path = os.path.join(root, "src", "efficient_kan", "kan.py")
    spec = importlib.util.spec_from_file_location("efficient_kan_kan", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    with open(path, "rb") as f:
        digest = hashlib.sha256(f.read()).hexdigest()
    return mod, digest


def as_f32(layer):
    """Round every parameter and buffer to float32 values (kept as float64 tensors)."""
    with torch.no_grad():
        for t in list(layer.parameters()) + list(layer.buffers()):
            t.copy_(t.float().double())


def f32(t):
    return t.float().double()


def lst(t):
    """Nested lists of floats with 9 significant digits: exact for the float32 inputs and
    weights, 1e-9 relative for the outputs (the test's tolerance is 1e-5)."""
    def r(v):
        return [r(u) for u in v] if isinstance(v, list) else float(f"{v:.9g}")
    return r(t.detach().tolist())


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    kan, digest = load_efficient_kan(sys.argv[1])
    if digest != KAN_PY_SHA256:
        sys.exit(f"kan.py has SHA-256 {digest}, not {KAN_PY_SHA256} (commit {COMMIT})")
    out = sys.argv[2]
    torch.set_default_dtype(torch.float64)
    n_in, n_out = 3, 2
    fixture = {
        "source": "tools/learn/kan_efficient_torch.py: efficient-kan's KANLinear in PyTorch "
        f"{torch.__version__}, float64",
        "efficient_kan_commit": COMMIT,
        "kan_py_sha256": digest,
        "in_features": n_in,
        "out_features": n_out,
        "grid_size": 5,
        "spline_order": 3,
        "grid_eps": 0.02,
        "margin": 0.01,
    }
    gen = torch.Generator().manual_seed(7)
    # inputs inside [-1, 1], in the outer knot spans (the extended grid reaches ±2.2) and
    # beyond it (every basis 0, only the SiLU branch), the last knot itself included
    x = f32(torch.cat([
        torch.rand(6, n_in, generator=gen) * 2.6 - 1.3,
        torch.tensor([[2.5, -2.4, 0.0], [-3.0, 2.2, -2.2]]),
    ]))
    # a batch whose range differs per input, so the update moves every input's knots; 24
    # samples make torch.linspace(0, 23, 6) = 0, 4.6, 9.2, 13.8, 18.4, 23, which int64
    # truncates (rounding would pick other samples)
    lo = torch.tensor([-0.8, -0.3, -1.2])
    hi = torch.tensor([0.9, 0.6, 0.4])
    xu = f32(lo + (hi - lo) * torch.rand(24, n_in, generator=gen))
    fixture["x"] = lst(x)
    fixture["update_x"] = lst(xu)
    for name, standalone in [("scaled", True), ("unscaled", False)]:
        torch.manual_seed(20240607 if standalone else 20240608)
        # scale_noise 1 (default 0.1) so that the spline branch is as large as the SiLU one
        layer = kan.KANLinear(
            n_in, n_out, scale_noise=1.0, enable_standalone_scale_spline=standalone
        )
        as_f32(layer)
        case = {
            "grid": lst(layer.grid),
            "base_weight": lst(layer.base_weight),
            "spline_weight": lst(layer.spline_weight),
        }
        if standalone:
            case["spline_scaler"] = lst(layer.spline_scaler)
        with torch.no_grad():
            if standalone:
                case["bases"] = lst(layer.b_splines(x))
                case["regularization_loss"] = float(layer.regularization_loss())
            case["y"] = lst(layer(x))
            layer.update_grid(xu, margin=fixture["margin"])
            case["updated_grid"] = lst(layer.grid)
            case["updated_spline_weight"] = lst(layer.spline_weight)
            case["y_update_x_after"] = lst(layer(xu))
            if standalone:
                case["updated_spline_scaler"] = lst(layer.spline_scaler)
                layer.spline_scaler.fill_(1.0)
                case["y_update_x_after_scaler_1"] = lst(layer(xu))
        fixture[name] = case
    with open(out, "w") as f:
        json.dump(fixture, f, separators=(",", ":"))
        f.write("\n")
    print(f"wrote {out} ({os.path.getsize(out)} bytes); kan.py sha256 {digest}")


if __name__ == "__main__":
    main()
