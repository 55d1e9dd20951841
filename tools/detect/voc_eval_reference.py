"""An independent numpy implementation of the PASCAL VOC detection metric, written from the
published algorithm of the devkit's Python port (voc_eval.py of py-faster-rcnn, as kept in
detectron2's detectron2/evaluation/pascal_voc_evaluation.py), run on random ground truth and
detections, for crates/detect/tests/voc_eval_numpy.rs.

One deliberate change from detectron2: a detection matches when IoU >= 0.5 (the MATLAB
devkit's VOCevaldet.m), where the Python port writes IoU > 0.5; with the random non-integer
boxes used here no IoU is exactly 0.5, so the two agree. Sorting uses a stable argsort (scores
are distinct anyway).

Usage: python voc_eval_reference.py OUT.json
"""

import json
import sys

import numpy as np


def voc_ap(rec, prec, use_07_metric):
    if use_07_metric:
        ap = 0.0
        for t in np.arange(0.0, 1.1, 0.1):
            if np.sum(rec >= t) == 0:
                p = 0
            else:
                p = np.max(prec[rec >= t])
            ap = ap + p / 11.0
        return float(ap)
    mrec = np.concatenate(([0.0], rec, [1.0]))
    mpre = np.concatenate(([0.0], prec, [0.0]))
    for i in range(mpre.size - 1, 0, -1):
        mpre[i - 1] = np.maximum(mpre[i - 1], mpre[i])
    i = np.where(mrec[1:] != mrec[:-1])[0]
    return float(np.sum((mrec[i + 1] - mrec[i]) * mpre[i + 1]))


def voc_eval(images, gts, dets, classname, ovthresh=0.5):
    class_recs = {}
    npos = 0
    for im in images:
        R = [g for g in gts if g["image"] == im and g["class"] == classname]
        bbox = np.array([g["bbox"] for g in R], dtype=float).reshape(-1, 4)
        difficult = np.array([g["difficult"] for g in R], dtype=bool)
        npos += int(np.sum(~difficult))
        class_recs[im] = {"bbox": bbox, "difficult": difficult, "det": [False] * len(R)}
    D = [d for d in dets if d["class"] == classname]
    confidence = np.array([d["score"] for d in D], dtype=float)
    BB = np.array([d["bbox"] for d in D], dtype=float).reshape(-1, 4)
    order = np.argsort(-confidence, kind="stable")
    BB = BB[order, :]
    image_ids = [D[k]["image"] for k in order]
    nd = len(image_ids)
    tp = np.zeros(nd)
    fp = np.zeros(nd)
    for d in range(nd):
        R = class_recs[image_ids[d]]
        bb = BB[d, :]
        ovmax = -np.inf
        BBGT = R["bbox"]
        if BBGT.size > 0:
            ixmin = np.maximum(BBGT[:, 0], bb[0])
            iymin = np.maximum(BBGT[:, 1], bb[1])
            ixmax = np.minimum(BBGT[:, 2], bb[2])
            iymax = np.minimum(BBGT[:, 3], bb[3])
            iw = np.maximum(ixmax - ixmin + 1.0, 0.0)
            ih = np.maximum(iymax - iymin + 1.0, 0.0)
            inters = iw * ih
            uni = ((bb[2] - bb[0] + 1.0) * (bb[3] - bb[1] + 1.0)
                   + (BBGT[:, 2] - BBGT[:, 0] + 1.0) * (BBGT[:, 3] - BBGT[:, 1] + 1.0) - inters)
            overlaps = inters / uni
            ovmax = np.max(overlaps)
            jmax = np.argmax(overlaps)
        if ovmax >= ovthresh:
            if not R["difficult"][jmax]:
                if not R["det"][jmax]:
                    tp[d] = 1.0
                    R["det"][jmax] = True
                else:
                    fp[d] = 1.0
        else:
            fp[d] = 1.0
    fp = np.cumsum(fp)
    tp = np.cumsum(tp)
    rec = tp / float(npos)
    prec = tp / np.maximum(tp + fp, np.finfo(np.float64).eps)
    return {
        "npos": npos,
        "ap_07": voc_ap(rec, prec, True),
        "ap_all": voc_ap(rec, prec, False),
        "recall": [float(v) for v in rec],
        "precision": [float(v) for v in prec],
    }


def random_case(rng, n_images, classes):
    images = [f"{k:06d}" for k in range(n_images)]
    gts, dets = [], []
    for im in images:
        for _ in range(rng.integers(0, 5)):
            c = classes[rng.integers(len(classes))]
            x0, y0 = rng.integers(1, 400), rng.integers(1, 300)
            w, h = rng.integers(8, 120), rng.integers(8, 120)
            box = [int(x0), int(y0), int(x0 + w), int(y0 + h)]
            gts.append({"image": im, "class": c, "bbox": box,
                        "difficult": bool(rng.random() < 0.15)})
            # 0-3 detections near it: good, sloppy, or duplicates; sometimes the wrong class
            for _ in range(rng.integers(0, 4)):
                jitter = rng.normal(0, rng.choice([1.5, 6.0, 20.0]), 4)
                b = [round(float(v + j), 1) for v, j in zip(box, jitter)]
                b = [min(b[0], b[2]), min(b[1], b[3]), max(b[0], b[2]), max(b[1], b[3])]
                dc = c if rng.random() < 0.9 else classes[rng.integers(len(classes))]
                dets.append({"image": im, "class": dc, "score": float(rng.random()), "bbox": b})
        for _ in range(rng.integers(0, 3)):  # background false positives
            x0, y0 = rng.uniform(1, 400), rng.uniform(1, 300)
            b = [round(x0, 1), round(y0, 1), round(x0 + rng.uniform(5, 80), 1),
                 round(y0 + rng.uniform(5, 80), 1)]
            dets.append({"image": im, "class": classes[rng.integers(len(classes))],
                         "score": float(rng.random() * 0.7), "bbox": b})
    rng.shuffle(dets)
    present = sorted({g["class"] for g in gts if not g["difficult"]})
    results = {c: voc_eval(images, gts, dets, c) for c in present}
    return {
        "images": images,
        "ground_truth": gts,
        "detections": dets,
        "classes": results,
        "map_07": float(np.mean([r["ap_07"] for r in results.values()])),
        "map_all": float(np.mean([r["ap_all"] for r in results.values()])),
    }


def main():
    rng = np.random.default_rng(2007)
    classes = ["bottle", "chair", "tvmonitor", "pottedplant"]
    cases = [random_case(rng, n, classes) for n in (5, 20, 60)]
    with open(sys.argv[1], "w") as f:
        json.dump({"numpy": np.__version__, "seed": 2007, "cases": cases}, f)
        f.write("\n")


if __name__ == "__main__":
    main()
