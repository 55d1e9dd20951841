"""Reference outputs of scipy.optimize.linear_sum_assignment and of DETR's Hungarian matcher
for crates/detect (lsap.rs, matcher.rs).

lsap cases: random real matrices (square, wide, tall), small-integer matrices full of ties,
constant matrices, matrices with +inf (forbidden pairs), maximisation, and DETR-sized
matrices. matcher cases: DETR's HungarianMatcher (facebookresearch/detr models/matcher.py,
also transformers' DetrHungarianMatcher) transcribed in float32 numpy:

    C = 5 * L1(cxcywh_pred, cxcywh_tgt) + 1 * (-prob[:, tgt_label]) + 2 * (-GIoU(xyxy, xyxy))

solved per image by scipy. The probabilities (softmax of random logits in float32) are stored,
so the Rust side starts from the same numbers.

Usage: python lsap_fixture.py OUT_DIR   (writes lsap_scipy.json and matcher_detr.json)
"""

import json
import sys

import numpy as np
import scipy
from scipy.optimize import linear_sum_assignment


def enc(x):
    """JSON has no infinity: write +inf as the string "inf"."""
    return ["inf" if v == np.inf else float(v) for v in x]


def lsap_cases(rng):
    cases = []

    def add(name, c, maximize=False):
        r, k = linear_sum_assignment(c, maximize=maximize)
        cases.append(
            {
                "name": name,
                "rows": int(c.shape[0]),
                "cols": int(c.shape[1]),
                "maximize": maximize,
                "cost": enc(c.ravel()),
                "row_ind": [int(v) for v in r],
                "col_ind": [int(v) for v in k],
            }
        )

    for n in [1, 2, 3, 5, 8, 13, 30]:
        add(f"random square {n}", rng.random((n, n)))
    for nr, nc in [(2, 5), (5, 2), (3, 7), (7, 3), (1, 6), (6, 1), (10, 25), (25, 10)]:
        add(f"random {nr}x{nc}", rng.standard_normal((nr, nc)) * 10)
    # Ties: small integers, the case where scipy's tie-breaking shows.
    for nr, nc in [(4, 4), (6, 6), (5, 8), (8, 5), (10, 10), (12, 4), (4, 12)]:
        for k in range(3):
            add(f"ties {nr}x{nc} #{k}", rng.integers(0, 3, size=(nr, nc)).astype(np.float64))
    for nr, nc in [(3, 3), (5, 5), (3, 5), (5, 3)]:
        add(f"constant {nr}x{nc}", np.full((nr, nc), 2.5))
    for nr, nc in [(4, 4), (4, 6), (6, 4)]:
        c = rng.random((nr, nc))
        mask = rng.random((nr, nc)) < 0.3
        c[mask] = np.inf
        # keep it feasible: a diagonal of finite entries
        for i in range(min(nr, nc)):
            c[i, i] = rng.random()
        add(f"with inf {nr}x{nc}", c)
    for nr, nc in [(4, 4), (3, 6), (6, 3)]:
        add(f"maximize {nr}x{nc}", rng.random((nr, nc)), maximize=True)
        add(f"maximize ties {nr}x{nc}", rng.integers(0, 2, size=(nr, nc)).astype(float), True)
    # negative entries (shifted by the minimum inside scipy)
    add("negative 5x5", rng.standard_normal((5, 5)) - 100.0)
    # DETR-sized: 100 queries, a few targets (tall: transposed inside)
    add("detr 100x4", rng.random((100, 4)) * 7 - 3)
    return cases


def cxcywh_to_xyxy(b):
    cx, cy, w, h = b[:, 0], b[:, 1], b[:, 2], b[:, 3]
    half = np.float32(0.5)
    return np.stack([cx - half * w, cy - half * h, cx + half * w, cy + half * h], axis=1)


def box_area(b):
    return (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])


def generalized_box_iou(a, b):
    """DETR util/box_ops.py generalized_box_iou, float32 throughout."""
    area1, area2 = box_area(a), box_area(b)
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    wh = np.clip(rb - lt, 0, None)
    inter = wh[..., 0] * wh[..., 1]
    union = area1[:, None] + area2[None, :] - inter
    iou = inter / union
    lt = np.minimum(a[:, None, :2], b[None, :, :2])
    rb = np.maximum(a[:, None, 2:], b[None, :, 2:])
    wh = np.clip(rb - lt, 0, None)
    area = wh[..., 0] * wh[..., 1]
    return iou - (area - union) / area


def softmax(x):
    e = np.exp(x - x.max(axis=-1, keepdims=True))
    return e / e.sum(axis=-1, keepdims=True)


def random_cxcywh(rng, n):
    cx = rng.uniform(0.1, 0.9, n)
    cy = rng.uniform(0.1, 0.9, n)
    w = rng.uniform(0.02, 0.5, n)
    h = rng.uniform(0.02, 0.5, n)
    return np.stack([cx, cy, w, h], axis=1).astype(np.float32)


def matcher_cases(rng):
    cases = []
    for nq, nt, ncls in [(5, 2, 3), (10, 4, 6), (25, 6, 7), (8, 8, 2), (20, 0, 4), (100, 7, 20), (6, 1, 1)]:
        logits = rng.standard_normal((nq, ncls + 1)).astype(np.float32) * 2
        prob = softmax(logits).astype(np.float32)
        pred = random_cxcywh(rng, nq)
        labels = rng.integers(0, ncls, nt)
        tgt = random_cxcywh(rng, nt)
        # make some predictions near-copies of targets, so the matching is not arbitrary
        for k in range(min(nt, nq // 2)):
            pred[2 * k] = tgt[k] + rng.normal(0, 0.01, 4).astype(np.float32)
        if nt == 0:
            rows, cols, cost = [], [], []
        else:
            cost_class = -prob[:, labels]
            cost_bbox = np.abs(pred[:, None, :] - tgt[None, :, :]).sum(-1, dtype=np.float32)
            cost_giou = -generalized_box_iou(cxcywh_to_xyxy(pred), cxcywh_to_xyxy(tgt))
            c = (np.float32(5) * cost_bbox + np.float32(1) * cost_class
                 + np.float32(2) * cost_giou).astype(np.float32)
            r, k = linear_sum_assignment(c.astype(np.float64))
            rows, cols, cost = [int(v) for v in r], [int(v) for v in k], [float(v) for v in c.ravel()]
        cases.append(
            {
                "queries": nq,
                "classes": ncls,
                "prob": [float(v) for v in prob.ravel()],
                "pred_boxes": [float(v) for v in pred.ravel()],
                "labels": [int(v) for v in labels],
                "target_boxes": [float(v) for v in tgt.ravel()],
                "cost": cost,
                "query_ind": rows,
                "target_ind": cols,
            }
        )
    return cases


def main():
    out = sys.argv[1]
    rng = np.random.default_rng(20241010)
    meta = {"scipy": scipy.__version__, "numpy": np.__version__, "seed": 20241010}
    with open(f"{out}/lsap_scipy.json", "w") as f:
        json.dump({"meta": meta, "cases": lsap_cases(rng)}, f)
        f.write("\n")
    with open(f"{out}/matcher_detr.json", "w") as f:
        json.dump({"meta": meta, "weights": {"class": 1, "bbox": 5, "giou": 2},
                   "cases": matcher_cases(rng)}, f)
        f.write("\n")


if __name__ == "__main__":
    main()
