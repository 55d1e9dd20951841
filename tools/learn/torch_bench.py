"""PyTorch counterpart of crates/learn/benches/step.rs.

BiLSTM (6 -> 64 per direction, W = 10) whose final forward/reverse hidden states are
concatenated (F = 128), then LayerNorm(128) and either
  KAN  [128, 8, 30] (efficient-kan KANLinear, grid 5, spline order 3), or
  MLP  Linear(128, 79) -> GELU -> Linear(79, 30)  (width matched as in models.rs),
output reshaped to [batch, 10, 3]; and the LSTM, TCN (two levels of dilated causal
convolutions, kernel 3) and pre-norm transformer (2 layers, 4 heads, FFN 128, GELU; the
standard nn.TransformerEncoder over every token) encoders (F = 64) with the MLP head. Times one training step (forward + MSE + backward +
AdamW, batch 256) and batch-1 inference (no_grad) at 1 and 2 threads, best-of-N.

Usage: python torch_bench.py [out.json]   (default: tools/learn/torch_timings.json)
Environment (compare_torch.sh interleaves one model and thread count at a time):
  TORCH_MODELS=lstm-mlp,tcn-mlp   only these models      TORCH_THREADS=1   only these counts
  TORCH_NO_INFER=1                training step only
"""

import json
import math
import os
import platform
import statistics
import sys
import time

import torch
import torch.nn.functional as F
from torch import nn

W, D_IN, HIDDEN, HORIZON, BATCH = 10, 6, 64, 10, 256
KAN_HIDDEN, GRID, ORDER = 8, 5, 3
MLP_HIDDEN = 79  # ModelConfig::matched_mlp_hidden() for bilstm, hidden 64


class KANLinear(nn.Module):
    """efficient-kan's KANLinear (Blealtan/efficient-kan), forward path only + params."""

    def __init__(self, d_in, d_out, grid_size=GRID, spline_order=ORDER, lo=-1.0, hi=1.0):
        super().__init__()
        self.d_in, self.d_out = d_in, d_out
        self.grid_size, self.spline_order = grid_size, spline_order
        h = (hi - lo) / grid_size
        grid = torch.arange(-spline_order, grid_size + spline_order + 1) * h + lo
        self.register_buffer("grid", grid.expand(d_in, -1).contiguous())
        self.base_weight = nn.Parameter(torch.empty(d_out, d_in))
        self.spline_weight = nn.Parameter(torch.empty(d_out, d_in, grid_size + spline_order))
        self.spline_scaler = nn.Parameter(torch.empty(d_out, d_in))
        nn.init.kaiming_uniform_(self.base_weight, a=math.sqrt(5))
        nn.init.kaiming_uniform_(self.spline_scaler, a=math.sqrt(5))
        noise = 0.5 * 0.1 / grid_size
        nn.init.uniform_(self.spline_weight, -noise, noise)

    def b_splines(self, x):
        grid = self.grid
        x = x.unsqueeze(-1)
        bases = ((x >= grid[:, :-1]) & (x < grid[:, 1:])).to(x.dtype)
        for k in range(1, self.spline_order + 1):
            bases = (x - grid[:, : -(k + 1)]) / (grid[:, k:-1] - grid[:, : -(k + 1)]) * bases[
                :, :, :-1
            ] + (grid[:, k + 1 :] - x) / (grid[:, k + 1 :] - grid[:, 1:(-k)]) * bases[:, :, 1:]
        return bases.contiguous()

    def forward(self, x):
        base = F.linear(F.silu(x), self.base_weight)
        w = (self.spline_weight * self.spline_scaler.unsqueeze(-1)).view(self.d_out, -1)
        spline = F.linear(self.b_splines(x).view(x.size(0), -1), w)
        return base + spline


class Predictor(nn.Module):
    def __init__(self, head):
        super().__init__()
        self.lstm = nn.LSTM(D_IN, HIDDEN, batch_first=True, bidirectional=True)
        f, out = 2 * HIDDEN, 3 * HORIZON
        self.norm = nn.LayerNorm(f)
        if head == "kan":
            self.head = nn.Sequential(KANLinear(f, KAN_HIDDEN), KANLinear(KAN_HIDDEN, out))
        else:
            self.head = nn.Sequential(nn.Linear(f, MLP_HIDDEN), nn.GELU(), nn.Linear(MLP_HIDDEN, out))

    def forward(self, x):
        b = x.size(0)
        _, (h, _) = self.lstm(x)  # [2, b, hidden]
        f = h.transpose(0, 1).reshape(b, 2 * HIDDEN)
        return self.head(self.norm(f)).view(b, HORIZON, 3)


class Encoders(nn.Module):
    """LSTM / TCN / transformer encoder (F = HIDDEN) + LayerNorm + the MLP head, as
    crates/learn/src/models.rs builds them (benches/step.rs `encoder_step`)."""

    def __init__(self, kind):
        super().__init__()
        self.kind = kind
        if kind == "lstm":
            self.lstm = nn.LSTM(D_IN, HIDDEN, batch_first=True)
        elif kind == "tcn":
            k, levels = 3, 1
            while 1 + 2 * (k - 1) * (2**levels - 1) < W:
                levels += 1
            self.k = k
            self.blocks = nn.ModuleList()
            for l in range(levels):
                c_in = D_IN if l == 0 else HIDDEN
                blk = nn.Module()
                blk.d = 2**l
                blk.conv1 = nn.Conv1d(c_in, HIDDEN, k, dilation=blk.d)
                blk.conv2 = nn.Conv1d(HIDDEN, HIDDEN, k, dilation=blk.d)
                blk.skip = nn.Conv1d(c_in, HIDDEN, 1) if c_in != HIDDEN else None
                self.blocks.append(blk)
        else:
            self.embed = nn.Linear(D_IN, HIDDEN)
            pos = torch.arange(W).unsqueeze(1)
            div = torch.exp(torch.arange(0, HIDDEN, 2) * (-math.log(10000.0) / HIDDEN))
            pe = torch.zeros(W, HIDDEN)
            pe[:, 0::2], pe[:, 1::2] = torch.sin(pos * div), torch.cos(pos * div)
            self.register_buffer("pe", pe)
            layer = nn.TransformerEncoderLayer(
                HIDDEN, 4, 2 * HIDDEN, dropout=0.0, activation="gelu", batch_first=True,
                norm_first=True,
            )
            self.encoder = nn.TransformerEncoder(layer, 2, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(HIDDEN)
        self.head = nn.Sequential(nn.Linear(HIDDEN, MLP_HIDDEN), nn.GELU(), nn.Linear(MLP_HIDDEN, 3 * HORIZON))

    def forward(self, x):
        b = x.size(0)
        if self.kind == "lstm":
            _, (h, _) = self.lstm(x)
            f = h[0]
        elif self.kind == "tcn":
            y = x.transpose(1, 2)
            for blk in self.blocks:
                pad = ((self.k - 1) * blk.d, 0)
                z = F.relu(blk.conv1(F.pad(y, pad)))
                z = F.relu(blk.conv2(F.pad(z, pad)))
                y = F.relu(z + (blk.skip(y) if blk.skip is not None else y))
            f = y[:, :, -1]
        else:
            f = self.encoder(self.embed(x) + self.pe)[:, -1]
        return self.head(self.norm(f)).view(b, HORIZON, 3)


def timeit(fn, inner, repeats):
    """Per-call seconds of `repeats` runs of `inner` calls each: (best, median)."""
    for _ in range(max(2, inner // 4)):
        fn()
    per = []
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(inner):
            fn()
        per.append((time.perf_counter() - t) / inner)
    return min(per), statistics.median(per)


def main():
    out_path = sys.argv[1] if len(sys.argv) > 1 else os.path.join(
        os.path.dirname(os.path.abspath(__file__)), "torch_timings.json"
    )
    torch.manual_seed(0)
    torch.set_num_interop_threads(1)
    res = {
        "torch": torch.__version__,
        "python": platform.python_version(),
        "cpu": platform.processor() or platform.machine(),
        "batch": BATCH,
        "window": W,
        "hidden": HIDDEN,
        "models": {},
    }
    models = [("bilstm-kan", lambda: Predictor("kan")), ("bilstm-mlp", lambda: Predictor("mlp"))]
    models += [(f"{k}-mlp", lambda k=k: Encoders(k)) for k in ("lstm", "tcn", "transformer")]
    only = os.environ.get("TORCH_MODELS")
    if only:
        models = [m for m in models if m[0] in only.split(",")]
    thread_counts = [int(t) for t in os.environ.get("TORCH_THREADS", "1,2").split(",")]
    with_infer = os.environ.get("TORCH_NO_INFER") != "1"
    for name, make in models:
        model = make()
        params = sum(p.numel() for p in model.parameters() if p.requires_grad)
        entry = {"params": params}
        opt = torch.optim.AdamW(model.parameters(), lr=1e-3, weight_decay=1e-4)
        x = torch.randn(BATCH, W, D_IN)
        y = torch.randn(BATCH, HORIZON, 3)
        x1 = torch.randn(1, W, D_IN)

        def step():
            opt.zero_grad(set_to_none=True)
            loss = F.mse_loss(model(x), y)
            loss.backward()
            opt.step()
            return loss.item()

        def infer():
            with torch.no_grad():
                return model(x1)

        for threads in thread_counts:
            torch.set_num_threads(threads)
            sb, sm = timeit(step, inner=10, repeats=7)
            ib, im = timeit(infer, inner=500, repeats=7) if with_infer else (math.nan, math.nan)
            entry[f"threads_{threads}"] = {
                "train_step_ms_best": sb * 1e3,
                "train_step_ms_median": sm * 1e3,
                "infer_us_best": ib * 1e6,
                "infer_us_median": im * 1e6,
            }
            print(
                f"{name} threads={threads} params={params} step {sb * 1e3:.2f} ms "
                f"(median {sm * 1e3:.2f}) infer {ib * 1e6:.1f} us (median {im * 1e6:.1f})",
                flush=True,
            )
        res["models"][name] = entry
    with open(out_path, "w") as fh:
        json.dump(res, fh, indent=2)
    print(f"wrote {out_path}")


if __name__ == "__main__":
    main()
