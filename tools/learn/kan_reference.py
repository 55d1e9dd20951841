#!/usr/bin/env python3
"""Reference outputs of efficient-kan's KANLinear (Blealtan/efficient-kan, src/efficient_kan/kan.py).

Superseded as the reference by tools/learn/kan_efficient_torch.py, which runs efficient-kan
itself in PyTorch (fixture kan_efficient_torch.json); kept for its fixture's larger layer.
Written when torch could not be installed here (only the multi-GB CUDA wheel is on PyPI), this
file re-implements efficient-kan's `KANLinear.b_splines`, `forward`, `curve2coeff`,
`update_grid` and `regularization_loss` line for line in numpy (float64), keeping the
original tensor layouts:

    grid          [in, grid_size + 2*order + 1]
    base_weight   [out, in]
    spline_weight [out, in, grid_size + order]
    spline_scaler [out, in]

Writes a JSON fixture with weights, inputs and outputs for the Rust parity test
(crates/learn/tests/kan_parity.rs). Usage: kan_reference.py OUT.json
"""
import json
import sys

import numpy as np


def silu(x):
    return x / (1.0 + np.exp(-x))


class KANLinear:
    def __init__(self, in_features, out_features, grid_size=5, spline_order=3,
                 grid_eps=0.02, grid_range=(-1.0, 1.0), rng=None):
        self.in_features = in_features
        self.out_features = out_features
        self.grid_size = grid_size
        self.spline_order = spline_order
        self.grid_eps = grid_eps
        h = (grid_range[1] - grid_range[0]) / grid_size
        knots = np.arange(-spline_order, grid_size + spline_order + 1) * h + grid_range[0]
        self.grid = np.tile(knots, (in_features, 1))
        rng = rng or np.random.default_rng(0)
        bound = 1.0 / np.sqrt(in_features)
        self.base_weight = rng.uniform(-bound, bound, (out_features, in_features))
        self.spline_weight = rng.uniform(-0.5, 0.5, (out_features, in_features, grid_size + spline_order))
        self.spline_scaler = rng.uniform(-bound, bound, (out_features, in_features))

    def b_splines(self, x):
        # x: [batch, in] -> [batch, in, grid_size + order]
        grid = self.grid
        x = x[:, :, None]
        bases = ((x >= grid[:, :-1]) & (x < grid[:, 1:])).astype(x.dtype)
        for k in range(1, self.spline_order + 1):
            bases = (
                (x - grid[:, : -(k + 1)]) / (grid[:, k:-1] - grid[:, : -(k + 1)]) * bases[:, :, :-1]
            ) + (
                (grid[:, k + 1:] - x) / (grid[:, k + 1:] - grid[:, 1:(-k)]) * bases[:, :, 1:]
            )
        return bases

    def scaled_spline_weight(self):
        return self.spline_weight * self.spline_scaler[:, :, None]

    def forward(self, x):
        base = silu(x) @ self.base_weight.T
        b = self.b_splines(x).reshape(x.shape[0], -1)
        spline = b @ self.scaled_spline_weight().reshape(self.out_features, -1).T
        return base + spline

    def curve2coeff(self, x, y):
        # x [batch, in], y [batch, in, out] -> [out, in, coeff]
        a = self.b_splines(x).transpose(1, 0, 2)  # [in, batch, coeff]
        b = y.transpose(1, 0, 2)  # [in, batch, out]
        sol = np.stack([np.linalg.lstsq(a[i], b[i], rcond=None)[0] for i in range(self.in_features)])
        return sol.transpose(2, 0, 1)

    def update_grid(self, x, margin=0.01):
        batch = x.shape[0]
        splines = self.b_splines(x).transpose(1, 0, 2)  # [in, batch, coeff]
        orig = self.scaled_spline_weight().transpose(1, 2, 0)  # [in, coeff, out]
        unreduced = np.matmul(splines, orig).transpose(1, 0, 2)  # [batch, in, out]
        x_sorted = np.sort(x, axis=0)
        idx = np.linspace(0, batch - 1, self.grid_size + 1).astype(np.int64)  # torch.linspace -> int64 truncates
        grid_adaptive = x_sorted[idx]
        uniform_step = (x_sorted[-1] - x_sorted[0] + 2 * margin) / self.grid_size
        grid_uniform = np.arange(self.grid_size + 1)[:, None] * uniform_step + x_sorted[0] - margin
        grid = self.grid_eps * grid_uniform + (1 - self.grid_eps) * grid_adaptive
        grid = np.concatenate([
            grid[:1] - uniform_step * np.arange(self.spline_order, 0, -1)[:, None],
            grid,
            grid[-1:] + uniform_step * np.arange(1, self.spline_order + 1)[:, None],
        ], axis=0)
        self.grid = grid.T.copy()
        self.spline_weight = self.curve2coeff(x, unreduced)

    def regularization_loss(self, regularize_activation=1.0, regularize_entropy=1.0):
        l1_fake = np.abs(self.spline_weight).mean(-1)
        act = l1_fake.sum()
        p = l1_fake / act
        ent = -np.sum(p * np.log(p))
        return regularize_activation * act + regularize_entropy * ent


def main():
    out = sys.argv[1] if len(sys.argv) > 1 else "kan_fixture.json"
    rng = np.random.default_rng(20240607)
    n_in, n_out, batch = 4, 3, 16
    layer = KANLinear(n_in, n_out, rng=rng)
    # Inputs inside and outside the grid range (outside: only the SiLU branch is non-zero).
    x = rng.uniform(-1.3, 1.3, (batch, n_in))
    y = layer.forward(x)
    bases = layer.b_splines(x)
    reg = layer.regularization_loss()
    fixture = {
        "source": "tools/learn/kan_reference.py (numpy port of efficient-kan KANLinear)",
        "in_features": n_in, "out_features": n_out, "grid_size": 5, "spline_order": 3,
        "grid": layer.grid.tolist(),
        "base_weight": layer.base_weight.tolist(),
        "spline_weight": layer.spline_weight.tolist(),
        "spline_scaler": layer.spline_scaler.tolist(),
        "x": x.tolist(), "y": y.tolist(), "bases": bases.tolist(),
        "regularization_loss": float(reg),
    }
    # Grid update on data inside the range: new grid, and the layer's function after the
    # update with efficient-kan's semantics (spline_weight <- lstsq solution, scaler kept).
    xu = rng.uniform(-0.8, 0.9, (64, n_in))
    layer.update_grid(xu)
    fixture["update_x"] = xu.tolist()
    fixture["updated_grid"] = layer.grid.tolist()
    fixture["updated_spline_weight"] = layer.spline_weight.tolist()
    with open(out, "w") as f:
        json.dump(fixture, f, indent=1)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
