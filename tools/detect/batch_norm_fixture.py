#!/usr/bin/env python3
"""PyTorch's BatchNorm2d in training mode, the reference for the batch statistics of
crates/detect/src/model/backbone.rs (`FrozenBatchNorm::forward_batch`); writes
crates/detect/tests/fixtures/batch_norm_torch.json.

    python3 -m venv tools/.venv-torch              # gitignored (/tools/.venv*)
    tools/.venv-torch/bin/pip install torch          # the CPU path of PyPI's wheel is all it uses
    tools/.venv-torch/bin/python tools/detect/batch_norm_fixture.py \
        crates/detect/tests/fixtures/batch_norm_torch.json

Two training-mode steps on two inputs `[2, 3, 3, 2]` (12 values a channel, so the unbiased
variance PyTorch keeps in `running_var` is 12/11 of the biased one it normalises by), float64
on float32-rounded inputs, recording after each step the output and `running_mean` /
`running_var`: once with momentum 0.1 (PyTorch's default) and once with `momentum=None`
(the cumulative average `1/(i + 1)` of the precise-batch-norm pass).
"""
import json
import sys

import torch


def r(v):
    return [r(u) for u in v] if isinstance(v, list) else float(f"{v:.9g}")


def main():
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    torch.set_default_dtype(torch.float64)
    gen = torch.Generator().manual_seed(3)
    shape = (2, 3, 3, 2)
    scale = torch.tensor([1.0, 0.5, 3.0]).reshape(1, 3, 1, 1)
    shift = torch.tensor([0.0, -1.0, 2.0]).reshape(1, 3, 1, 1)
    inputs = [
        (torch.randn(*shape, generator=gen) * scale + shift).float().double() for _ in range(2)
    ]
    fixture = {
        "source": f"tools/detect/batch_norm_fixture.py: torch.nn.BatchNorm2d (PyTorch "
        f"{torch.__version__}), training mode, float64",
        "shape": list(shape),
        "eps": 1e-5,
        "inputs": [r(x.tolist()) for x in inputs],
    }
    for name, momentum in [("momentum_0.1", 0.1), ("momentum_none", None)]:
        bn = torch.nn.BatchNorm2d(3, eps=1e-5, momentum=momentum)
        bn.train()
        steps = []
        for x in inputs:
            with torch.no_grad():
                y = bn(x)
            steps.append({
                "output": r(y.tolist()),
                "running_mean": r(bn.running_mean.tolist()),
                "running_var": r(bn.running_var.tolist()),
            })
        fixture[name] = {"momentum": momentum, "steps": steps}
    with open(sys.argv[1], "w") as f:
        json.dump(fixture, f, separators=(",", ":"))
        f.write("\n")
    print(f"wrote {sys.argv[1]}")


if __name__ == "__main__":
    main()
