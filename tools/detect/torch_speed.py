"""PyTorch + transformers reference for `vservo detect bench`: DETR single-image CPU speed.

Times exactly what crates/detect/src/speed.rs times, per image: pre-processing (resize +
rescale + normalise: DetrImageProcessorPil, which is what DetrImageProcessor falls back to
in transformers 5 without torchvision; --processor torchvision for that backend), the
forward pass (DetrForObjectDetection) and post-processing (post_process_object_detection,
threshold 0.5, boxes scaled back to the image). Images are decoded to RGB8 before timing
(JPEG decoding excluded, as in Rust); one untimed warm-up round over all images, then
`--rounds` timed rounds; median and p90 of the rounds x images times, with the same index
rule as speed.rs (sorted[round((n-1)*p)]).

Venv (once, ~5 GB, PyPI's default CUDA torch wheel, only its CPU path is used):
    python3 -m venv tools/.venv-torch
    tools/.venv-torch/bin/pip install -r tools/detect/requirements-torch.txt

Make a random-weight (seeded) DETR folder that both sides load (`save_pretrained` layout:
config.json, model.safetensors, preprocessor_config.json):
    tools/.venv-torch/bin/python tools/detect/torch_speed.py --make out/detr-r50-800 --size 800x1333
    tools/.venv-torch/bin/python tools/detect/torch_speed.py --make out/detr-r50-480 --size 480x640
  --arch r50 (default) is facebook/detr-resnet-50's architecture: HF (timm-free) ResNet-50
  backbone, d_model 256, 6 encoder + 6 decoder layers, 8 heads, FFN 2048, 100 queries,
  91 classes. --arch tiny is a small ResNet-18-like model for a quick smoke test.
  --size SxL is DetrImageProcessor's {"shortest_edge": S, "longest_edge": L}: with 800x1333
  a 640x480 image becomes 1066x800; with 480x640 it stays 640x480.

Time it on the first N images of a VOC split (the same images, in the same order, as
`vservo detect bench --data VOCDIR --split test --images N`):
    tools/.venv-torch/bin/python tools/detect/torch_speed.py --time out/detr-r50-480 \
        --data out/voc-speed --n 3 --rounds 3 --threads 1
  (or --images DIR: the first N image files of a folder, sorted by name).
Prints one JSON line: the keys of `vservo detect bench --json` (images, runs, input,
median_ms, p90_ms, images_per_s, threads) plus impl, median_s, phases_median_ms
{pre, forward, post}, torch, transformers and the processor class.

tools/detect/torch_speed.sh runs both sides at 1 and 2 threads and writes torch_speed.json.
"""
import argparse
import json
import os
import re
import statistics
import sys
import time


def parse_size(s):
    m = re.fullmatch(r"(\d+)x(\d+)", s)
    if not m:
        raise argparse.ArgumentTypeError(f"--size {s!r}: expected SHORTxLONG, e.g. 800x1333")
    return int(m.group(1)), int(m.group(2))


def processor_class(kind):
    """DetrImageProcessorPil (PIL + numpy; what DetrImageProcessor falls back to without
    torchvision in transformers 5) or DetrImageProcessor (torchvision backend)."""
    import transformers

    if kind == "pil" and hasattr(transformers, "DetrImageProcessorPil"):
        return transformers.DetrImageProcessorPil
    return transformers.DetrImageProcessor


def make(out, size, arch, seed):
    import torch
    from transformers import DetrConfig, DetrForObjectDetection, ResNetConfig

    torch.manual_seed(seed)
    if arch == "r50":
        bb = ResNetConfig(layer_type="bottleneck", embedding_size=64, hidden_sizes=[256, 512, 1024, 2048],
                          depths=[3, 4, 6, 3], out_features=["stage4"])
        model = dict(d_model=256, encoder_layers=6, decoder_layers=6, encoder_attention_heads=8,
                     decoder_attention_heads=8, encoder_ffn_dim=2048, decoder_ffn_dim=2048, num_queries=100)
        n_labels = 91
    else:  # tiny: smoke test only
        bb = ResNetConfig(layer_type="basic", embedding_size=16, hidden_sizes=[16, 32, 48, 64],
                          depths=[1, 1, 1, 1], out_features=["stage4"])
        model = dict(d_model=32, encoder_layers=1, decoder_layers=1, encoder_attention_heads=4,
                     decoder_attention_heads=4, encoder_ffn_dim=64, decoder_ffn_dim=64, num_queries=10)
        n_labels = 5
    id2label = {i: f"LABEL_{i}" for i in range(n_labels)}
    cfg = DetrConfig(backbone_config=bb, use_timm_backbone=False, use_pretrained_backbone=False,
                     id2label=id2label, label2id={n: i for i, n in id2label.items()}, **model)
    m = DetrForObjectDetection(cfg).eval()
    os.makedirs(out, exist_ok=True)
    m.save_pretrained(out)
    processor_class("pil")(size={"shortest_edge": size[0], "longest_edge": size[1]}).save_pretrained(out)
    n_params = sum(p.numel() for p in m.parameters())
    print(json.dumps({"made": out, "arch": arch, "size": list(size), "seed": seed, "params": n_params}))


def voc_images(data, split, n):
    """First n image paths of ImageSets/Main/<split>.txt, found like VocSplit::image_path."""
    import xml.etree.ElementTree as ET

    with open(os.path.join(data, "ImageSets", "Main", f"{split}.txt")) as f:
        ids = [line.split()[0] for line in f if line.split()]
    paths = []
    for i in ids[:n]:
        fn = ET.parse(os.path.join(data, "Annotations", f"{i}.xml")).getroot().findtext("filename") or ""
        d = os.path.join(data, "JPEGImages")
        for p in (os.path.join(d, fn), os.path.join(d, f"{i}.jpg"), os.path.join(d, f"{i}.png")):
            if os.path.isfile(p):
                paths.append(p)
                break
        else:
            sys.exit(f"image of {i} not found under {d}")
    return paths


def time_it(args):
    import numpy as np
    import torch
    import transformers
    from PIL import Image
    from transformers import DetrForObjectDetection

    torch.set_num_threads(args.threads)
    if args.data:
        paths = voc_images(args.data, args.split, args.n)
    else:
        names = sorted(f for f in os.listdir(args.images) if f.lower().endswith((".jpg", ".jpeg", ".png")))
        paths = [os.path.join(args.images, f) for f in names[: args.n]]
    if not paths:
        sys.exit("no images")
    # decoded before timing, as speed.rs does (read_rgb)
    pils = [Image.open(p).convert("RGB") for p in paths]
    for im in pils:
        im.load()
    inputs_list = pils if args.input == "pil" else [np.asarray(im) for im in pils]
    sizes = [(im.height, im.width) for im in pils]

    proc = processor_class(args.processor).from_pretrained(args.time)
    model = DetrForObjectDetection.from_pretrained(args.time).eval()

    first = proc(images=inputs_list[0], return_tensors="pt")["pixel_values"].shape
    times, pre_t, fwd_t, post_t = [], [], [], []
    with torch.inference_mode():
        for rnd in range(args.rounds + 1):
            for img, hw in zip(inputs_list, sizes):
                t0 = time.perf_counter()
                inputs = proc(images=img, return_tensors="pt")
                t1 = time.perf_counter()
                outputs = model(**inputs)
                t2 = time.perf_counter()
                dets = proc.post_process_object_detection(outputs, threshold=0.5, target_sizes=[hw])
                t3 = time.perf_counter()
                del dets
                if rnd > 0:
                    times.append(t3 - t0)
                    pre_t.append(t1 - t0)
                    fwd_t.append(t2 - t1)
                    post_t.append(t3 - t2)
    times.sort()
    q = lambda p: times[round((len(times) - 1) * p)]
    med = q(0.5)
    print(json.dumps({
        "impl": "torch",
        "images": len(paths),
        "runs": len(times),
        "input": [int(first[-2]), int(first[-1])],
        "median_ms": med * 1e3,
        "p90_ms": q(0.9) * 1e3,
        "images_per_s": 1.0 / med,
        "threads": torch.get_num_threads(),
        "median_s": med,
        "phases_median_ms": {k: statistics.median(v) * 1e3 for k, v in
                             (("pre", pre_t), ("forward", fwd_t), ("post", post_t))},
        "input_kind": args.input,
        "processor": type(proc).__name__,
        "weights": args.time,
        "torch": torch.__version__,
        "transformers": transformers.__version__,
    }))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--make", metavar="DIR", help="write a random-weight DETR folder")
    g.add_argument("--time", metavar="DIR", help="time a DETR folder")
    ap.add_argument("--size", type=parse_size, default=(800, 1333), help="--make: SHORTxLONG (800x1333)")
    ap.add_argument("--arch", choices=["r50", "tiny"], default="r50", help="--make: architecture")
    ap.add_argument("--seed", type=int, default=0, help="--make: torch seed")
    src = ap.add_mutually_exclusive_group()
    src.add_argument("--data", metavar="VOCDIR", help="--time: VOC folder (images of --split, in order)")
    src.add_argument("--images", metavar="DIR", help="--time: folder of images (sorted by name)")
    ap.add_argument("--split", default="test", help="--time with --data: ImageSets/Main/SPLIT.txt")
    ap.add_argument("--n", type=int, default=20, help="--time: images")
    ap.add_argument("--rounds", type=int, default=5, help="--time: timed rounds after one warm-up round")
    ap.add_argument("--threads", type=int, default=1, help="--time: torch.set_num_threads")
    ap.add_argument("--input", choices=["numpy", "pil"], default="numpy",
                    help="--time: hand the processor an HWC uint8 array (like Rust's RGB8 buffer) or the PIL image")
    ap.add_argument("--processor", choices=["pil", "torchvision"], default="pil",
                    help="--time: DetrImageProcessorPil (default; no torchvision needed) or DetrImageProcessor "
                         "with its torchvision backend (needs torchvision matching torch)")
    args = ap.parse_args()
    if args.make:
        make(args.make, args.size, args.arch, args.seed)
    else:
        if not (args.data or args.images):
            ap.error("--time needs --data VOCDIR or --images DIR")
        time_it(args)


if __name__ == "__main__":
    main()
