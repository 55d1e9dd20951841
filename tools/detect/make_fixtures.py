"""Parity fixtures for crates/detect: small random-weight DETRs built and run by Hugging Face
transformers (torch CPU, float32), saved with `save_pretrained`, plus input images and HF's
pixel values, pixel masks, logits, boxes and post-processed detections.

Run: tools/detect/make_fixtures.sh [CASE ...]  (makes the venv, then this script).
Writes crates/detect/tests/fixtures/<case>/{config.json, model.safetensors,
preprocessor_config.json, image0.png, image1.png, expected.safetensors, expected.json},
for every case or only the named ones (`make_fixtures.py OUT basic_stride16`): a skipped case
still draws its model's initial weights, so each case's weights are the same either way.
"""
import json
import os
import sys

import numpy as np
import torch
from PIL import Image
from safetensors.torch import save_file
from transformers import DetrConfig, DetrForObjectDetection, DetrImageProcessor, ResNetConfig

# DetrImageProcessor's default backend, which crates/detect/src/preprocess.rs follows bit for bit;
# without torchvision transformers falls back to DetrImageProcessorPil, whose resized uint8
# values differ by 1 here and there (0.0175 in pixel values, far above the test's 1e-3).
import torchvision

OUT = sys.argv[1] if len(sys.argv) > 1 else "crates/detect/tests/fixtures"
ONLY = set(sys.argv[2:])


def image(w, h, seed):
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:h, 0:w]
    img = np.stack([(x * 255 // max(w - 1, 1)), (y * 255 // max(h - 1, 1)), ((x + y) * 7) % 256], -1)
    img = img.astype(np.int32)
    for _ in range(4):
        x0, y0 = rng.integers(0, w - 8), rng.integers(0, h - 8)
        img[y0 : y0 + rng.integers(4, h // 2), x0 : x0 + rng.integers(4, w // 2)] = rng.integers(0, 256, 3)
    img += rng.integers(-20, 21, img.shape)
    return Image.fromarray(np.clip(img, 0, 255).astype(np.uint8), "RGB")


def randomize(model, seed, spread=False):
    """Random batch-norm statistics and norm affines; with `spread`, also every weight after the
    backbone: transformers' init (std 0.02, zero biases) leaves a small DETR's outputs equal
    across queries and within ~1e-5 across images, so a wrong backbone or mask would move them
    by less than the tolerance. N(0, 1/fan_in) weights, N(0, 0.1²) biases and N(0, 1) query
    embeddings make them depend on both."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, t in list(model.state_dict().items()):
            if spread and "backbone" not in name and "norm" not in name:
                if name.endswith("query_position_embeddings.weight"):
                    t.copy_(torch.randn(t.shape, generator=g))
                    continue
                if name.endswith(".weight") and t.dim() >= 2:
                    fan_in = t[0].numel()
                    t.copy_(torch.randn(t.shape, generator=g) / fan_in**0.5)
                    continue
                if name.endswith(".bias"):
                    t.copy_(torch.randn(t.shape, generator=g) * 0.1)
                    continue
            if name.endswith("running_var"):
                t.copy_(torch.rand(t.shape, generator=g) * 1.5 + 0.25)
            elif name.endswith("running_mean") or "normalization.bias" in name or "layer_norm.bias" in name or "layernorm.bias" in name:
                t.copy_(torch.randn(t.shape, generator=g) * 0.2)
            elif "normalization.weight" in name or "layer_norm.weight" in name or "layernorm.weight" in name:
                t.copy_(torch.rand(t.shape, generator=g) * 0.8 + 0.6)


CASES = [
    # basic blocks, resize needed (75 → 64 short side), batch of two with padding
    dict(
        name="basic_resize",
        backbone=dict(layer_type="basic", embedding_size=16, hidden_sizes=[16, 24, 32, 40], depths=[1, 2, 1, 1]),
        model=dict(d_model=32, encoder_layers=2, decoder_layers=2, encoder_attention_heads=4,
                   decoder_attention_heads=4, encoder_ffn_dim=64, decoder_ffn_dim=48, num_queries=7),
        labels=["bottle", "tvmonitor", "chair"],
        size={"shortest_edge": 64, "longest_edge": 128},
        images=[(100, 75), (70, 90)],
    ),
    # bottleneck blocks, no resize (short side already 64), HF auxiliary_loss chaining
    dict(
        name="bottleneck_noresize",
        backbone=dict(layer_type="bottleneck", embedding_size=16, hidden_sizes=[32, 48, 64, 96], depths=[1, 1, 2, 1]),
        model=dict(d_model=48, encoder_layers=1, decoder_layers=3, encoder_attention_heads=6,
                   decoder_attention_heads=2, encoder_ffn_dim=40, decoder_ffn_dim=64, num_queries=11,
                   auxiliary_loss=True),
        labels=["bottle", "tvmonitor", "chair", "pottedplant", "box"],
        size={"shortest_edge": 64, "longest_edge": 200},
        images=[(96, 64)],
    ),
    # basic blocks, upsampling (30 → 48), square-ish long image bound by longest_edge
    dict(
        name="basic_upsample",
        backbone=dict(layer_type="basic", embedding_size=8, hidden_sizes=[8, 16, 16, 24], depths=[2, 1, 1, 1]),
        model=dict(d_model=16, encoder_layers=1, decoder_layers=1, encoder_attention_heads=2,
                   decoder_attention_heads=2, encoder_ffn_dim=32, decoder_ffn_dim=32, num_queries=5),
        labels=["target"],
        size={"shortest_edge": 48, "longest_edge": 80},
        images=[(40, 30), (60, 20)],
    ),
    # a 3-stage ResNet (out_features ["stage3"], stride 16: tools/detect/small-detr-s16.toml's
    # shape, last stage wider than the others); one image unresized, one upsampled (40 → 48),
    # padded to a batch whose 5 × 5 feature grid (3 × 3 at stride 32) masks their 5 × 3 and 3 × 5
    dict(
        name="basic_stride16",
        backbone=dict(layer_type="basic", embedding_size=8, hidden_sizes=[8, 16, 24], depths=[1, 1, 1]),
        model=dict(d_model=32, encoder_layers=1, decoder_layers=2, encoder_attention_heads=4,
                   decoder_attention_heads=2, encoder_ffn_dim=48, decoder_ffn_dim=40, num_queries=6),
        labels=["bottle", "box", "cylinder", "sphere"],
        size={"shortest_edge": 48, "longest_edge": 80},
        images=[(72, 48), (40, 64)],
        spread=True,
    ),
]


def main():
    torch.manual_seed(0)
    unknown = ONLY - {c["name"] for c in CASES}
    if unknown:
        sys.exit(f"unknown cases {sorted(unknown)}; known: {[c['name'] for c in CASES]}")
    for ci, case in enumerate(CASES):
        d = os.path.join(OUT, case["name"])
        # DETR reads the last stage: stage4 of a standard ResNet, stage3 of a 3-stage one
        last = f"stage{len(case['backbone']['depths'])}"
        bb = ResNetConfig(out_features=[last], **case["backbone"])
        id2label = {i: n for i, n in enumerate(case["labels"])}
        cfg = DetrConfig(backbone_config=bb, use_timm_backbone=False, id2label=id2label,
                         label2id={n: i for i, n in id2label.items()}, **case["model"])
        model = DetrForObjectDetection(cfg).eval()
        if ONLY and case["name"] not in ONLY:
            continue  # its initial weights drawn all the same, so the next case's are unchanged
        os.makedirs(d, exist_ok=True)
        randomize(model, 100 + ci, case.get("spread", False))
        model.save_pretrained(d)
        proc = DetrImageProcessor(size=case["size"])
        proc.save_pretrained(d)
        imgs = [image(w, h, 10 * ci + k) for k, (w, h) in enumerate(case["images"])]
        for k, im in enumerate(imgs):
            im.save(os.path.join(d, f"image{k}.png"))
        # reload both from disk, as a user would
        model = DetrForObjectDetection.from_pretrained(d).eval()
        proc = DetrImageProcessor.from_pretrained(d)
        inputs = proc(images=imgs, return_tensors="pt")
        with torch.no_grad():
            out = model(pixel_values=inputs["pixel_values"], pixel_mask=inputs["pixel_mask"])
        probs = out.logits.softmax(-1)[..., :-1].max(-1).values
        threshold = float(probs.flatten().median())
        sizes = [(im.height, im.width) for im in imgs]
        dets = proc.post_process_object_detection(out, threshold=threshold, target_sizes=sizes)
        # each image alone too (no padding), for the single-image API
        singles = {}
        for k, im in enumerate(imgs):
            one = proc(images=[im], return_tensors="pt")
            with torch.no_grad():
                o1 = model(pixel_values=one["pixel_values"])
            singles[f"single{k}_pixel_values"] = one["pixel_values"][0].contiguous()
            singles[f"single{k}_logits"] = o1.logits[0].contiguous()
            singles[f"single{k}_boxes"] = o1.pred_boxes[0].contiguous()
        save_file(
            {
                "pixel_values": inputs["pixel_values"].contiguous(),
                "pixel_mask": inputs["pixel_mask"].to(torch.float32).contiguous(),
                "logits": out.logits.contiguous(),
                "pred_boxes": out.pred_boxes.contiguous(),
                **singles,
            },
            os.path.join(d, "expected.safetensors"),
        )
        meta = {
            "threshold": threshold,
            "images": [{"file": f"image{k}.png", "width": im.width, "height": im.height} for k, im in enumerate(imgs)],
            "detections": [
                {"scores": r["scores"].tolist(), "labels": r["labels"].tolist(), "boxes": r["boxes"].tolist()}
                for r in dets
            ],
            "torch": torch.__version__,
            "transformers": __import__("transformers").__version__,
            "torchvision": torchvision.__version__,
        }
        with open(os.path.join(d, "expected.json"), "w") as f:
            json.dump(meta, f, indent=1)
        print(case["name"], "pixel_values", tuple(inputs["pixel_values"].shape), "kept", [len(r["scores"]) for r in dets])


if __name__ == "__main__":
    main()
