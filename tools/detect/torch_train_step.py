"""PyTorch + transformers reference for `vservo detect bench --train`: one DETR training step.

Times what crates/detect/src/step_speed.rs times, per step, on the same fixed batch (the first
`--batch` images of a VOC split, no flip, no crop): pre-processing of the batch
(DetrImageProcessor, shortest edge `--short`, longest `--long`), the forward pass of
DetrForObjectDetection with labels (auxiliary decoding losses on, Hungarian matching by scipy,
the set loss with transformers' default weights: class 1, L1 5, GIoU 2, no-object 0.1),
backward, gradient clipping by global norm 0.1, and AdamW (lr 1e-4, backbone 1e-5, weight
decay 1e-4): DETR's main.py recipe and vservo's TrainConfig defaults. One untimed warm-up
step, then `--rounds` timed ones; median and p90 with speed.rs's index rule.

    tools/.venv-torch/bin/python tools/detect/torch_train_step.py --weights models/small-detr \
        --data data/voc-cv --split train --batch 4 --short 240 --rounds 5 --threads 1

Prints one JSON line with the keys of `vservo detect bench --train --json` (batch, input, runs,
median_ms, p90_ms, images_per_s, loss, first_loss, threads) plus impl, torch and transformers;
first_loss is the warm-up step's, at the folder's weights before any update (the same
weights and batch as vservo's first_loss; the matchers' random parts, if any, differ).
tools/detect/torch_train_step.sh runs both sides at 1 and 2 threads.
"""
import argparse
import json
import os
import statistics
import time
import xml.etree.ElementTree as ET


def voc_batch(data, split, n):
    """The first n images of the split: RGB arrays and (names, [x0, y0, x1, y1]) boxes."""
    import numpy as np
    from PIL import Image

    ids = open(os.path.join(data, "ImageSets", "Main", f"{split}.txt")).read().split()[:n]
    images, objects = [], []
    for i in ids:
        root = ET.parse(os.path.join(data, "Annotations", f"{i}.xml")).getroot()
        fname = root.findtext("filename") or f"{i}.jpg"
        images.append(np.asarray(Image.open(os.path.join(data, "JPEGImages", fname)).convert("RGB")))
        objs = []
        for o in root.findall("object"):
            b = o.find("bndbox")
            box = [float(b.findtext(k)) for k in ("xmin", "ymin", "xmax", "ymax")]
            objs.append((o.findtext("name").strip(), [box[0] - 1, box[1] - 1, box[2], box[3]]))
        objects.append(objs)
    return images, objects


def labels_of(objects, images, label2id):
    """transformers' DETR targets: class ids and normalised (cx, cy, w, h)."""
    import torch

    out = []
    for objs, img in zip(objects, images):
        h, w = img.shape[:2]
        cls, boxes = [], []
        for name, (x0, y0, x1, y1) in objs:
            x0, x1 = max(0.0, min(w, x0)), max(0.0, min(w, x1))
            y0, y1 = max(0.0, min(h, y0)), max(0.0, min(h, y1))
            if x1 <= x0 or y1 <= y0:
                continue
            cls.append(label2id[name])
            boxes.append([(x0 + x1) / 2 / w, (y0 + y1) / 2 / h, (x1 - x0) / w, (y1 - y0) / h])
        out.append(
            {
                "class_labels": torch.tensor(cls, dtype=torch.long),
                "boxes": torch.tensor(boxes, dtype=torch.float32).reshape(-1, 4),
            }
        )
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--weights", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="train")
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--short", type=int, default=240)
    ap.add_argument("--long", type=int, default=427)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()

    import torch
    import transformers
    from transformers import DetrForObjectDetection, DetrImageProcessor

    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    model = DetrForObjectDetection.from_pretrained(a.weights, auxiliary_loss=True)
    model.train()
    proc = DetrImageProcessor(size={"shortest_edge": a.short, "longest_edge": a.long})
    images, objects = voc_batch(a.data, a.split, a.batch)
    label2id = {n: int(i) for i, n in model.config.id2label.items()}
    labels = labels_of(objects, images, label2id)
    backbone = [p for n, p in model.named_parameters() if "backbone" in n and p.requires_grad]
    rest = [p for n, p in model.named_parameters() if "backbone" not in n and p.requires_grad]
    opt = torch.optim.AdamW(
        [{"params": rest}, {"params": backbone, "lr": 1e-5}], lr=1e-4, weight_decay=1e-4
    )
    times = []
    for r in range(a.rounds + 1):
        t0 = time.perf_counter()
        enc = proc(images=images, return_tensors="pt")
        outputs = model(pixel_values=enc["pixel_values"], pixel_mask=enc["pixel_mask"], labels=labels)
        loss = outputs.loss
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 0.1)
        opt.step()
        dt = (time.perf_counter() - t0) * 1e3
        if r > 0:
            times.append((dt, float(loss.detach())))
        else:
            first_loss = float(loss.detach())
    times.sort()
    q = lambda p: times[round((len(times) - 1) * p)]  # noqa: E731
    median_ms, med_loss = q(0.5)
    shape = list(enc["pixel_values"].shape)
    print(
        json.dumps(
            {
                "impl": "pytorch",
                "batch": a.batch,
                "input": shape[2:],
                "runs": len(times),
                "median_ms": median_ms,
                "p90_ms": q(0.9)[0],
                "images_per_s": a.batch * 1e3 / median_ms,
                "loss": med_loss,
                "first_loss": first_loss,
                "threads": a.threads,
                "mean_ms": statistics.mean(t for t, _ in times),
                # transformers' DETR freezes the backbone's stem and first stage, as DETR's
                # main.py does; vservo trains every parameter
                "trainable_params": sum(p.numel() for p in model.parameters() if p.requires_grad),
                "params": sum(p.numel() for p in model.parameters()),
                "torch": torch.__version__,
                "transformers": transformers.__version__,
            }
        )
    )


if __name__ == "__main__":
    main()
