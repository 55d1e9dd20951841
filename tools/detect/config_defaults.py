"""Writes the `config.json` files transformers 5 saves for a few `DetrConfig` variants, and what
transformers reads back from each, into `crates/detect/tests/fixtures/config_defaults/`.

`save_pretrained` leaves out every key whose value equals `PreTrainedConfig`'s default (e.g.
`id2label` for the default two labels), so a reader must apply transformers' defaults to what
is missing; `crates/detect/tests/config_defaults.rs` checks that `vservo_detect::hf` does.

Needs transformers only (no torch): a configuration is saved without building a model.

    python3 -m venv tools/.venv-hf && tools/.venv-hf/bin/pip install transformers
    tools/.venv-hf/bin/python tools/detect/config_defaults.py
"""

import json
import pathlib
import sys
import tempfile

import transformers
from transformers import DetrConfig, ResNetConfig

OUT = pathlib.Path(__file__).resolve().parents[2] / "crates/detect/tests/fixtures/config_defaults"

SMALL_RESNET = dict(
    embedding_size=8,
    hidden_sizes=[8, 16, 24, 32],
    depths=[1, 1, 1, 1],
    layer_type="basic",
    out_features=["stage4"],
)
SMALL = dict(
    use_timm_backbone=False,
    d_model=16,
    encoder_layers=1,
    decoder_layers=1,
    encoder_attention_heads=2,
    decoder_attention_heads=2,
    encoder_ffn_dim=32,
    decoder_ffn_dim=32,
    num_queries=5,
)

VARIANTS = {
    # everything default: timm ResNet-50, two labels
    "default": lambda: DetrConfig(),
    # a small HF ResNet DETR with the default two labels (the folder the issue names)
    "small_two_labels": lambda: DetrConfig(backbone_config=ResNetConfig(**SMALL_RESNET), **SMALL),
    # three labels: id2label is written
    "small_three_labels": lambda: DetrConfig(
        backbone_config=ResNetConfig(**SMALL_RESNET), num_labels=3, **SMALL
    ),
    # two named labels: id2label differs from the default, so it is written
    "small_named_labels": lambda: DetrConfig(
        backbone_config=ResNetConfig(**SMALL_RESNET),
        id2label={0: "cup", 1: "box"},
        label2id={"cup": 0, "box": 1},
        **SMALL,
    ),
}


def omitted(full: dict, saved: dict, prefix: str = "") -> dict:
    """Keys of `full` (transformers' view after loading) absent from `saved` (the file), with
    the values transformers gives them; nested keys of `backbone_config` joined with dots."""
    out = {}
    for k, v in full.items():
        if k not in saved:
            out[prefix + k] = v
        elif k == "backbone_config" and isinstance(v, dict) and isinstance(saved[k], dict):
            out.update(omitted(v, saved[k], prefix + k + "."))
    return dict(sorted(out.items()))


def truth(c: DetrConfig) -> dict:
    """What the Rust reader must agree on, as transformers holds it."""
    b = c.backbone_config
    backbone = {"model_type": b.model_type}
    if b.model_type == "resnet":
        for k in [
            "embedding_size",
            "hidden_sizes",
            "depths",
            "layer_type",
            "downsample_in_first_stage",
            "downsample_in_bottleneck",
            "out_features",
        ]:
            backbone[k] = getattr(b, k)
    else:
        backbone["backbone"] = b.backbone
    t = {
        k: getattr(c, k)
        for k in [
            "num_labels",
            "d_model",
            "encoder_layers",
            "decoder_layers",
            "encoder_attention_heads",
            "decoder_attention_heads",
            "encoder_ffn_dim",
            "decoder_ffn_dim",
            "num_queries",
            "dropout",
            "auxiliary_loss",
        ]
    }
    t["id2label"] = [c.id2label[i] for i in range(c.num_labels)]
    t["backbone"] = backbone
    return t


def main() -> None:
    out = pathlib.Path(sys.argv[1]) if len(sys.argv) > 1 else OUT
    expected = {"transformers": transformers.__version__, "variants": {}}
    for name, make in VARIANTS.items():
        d = out / name
        d.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory() as tmp:
            make().save_pretrained(tmp)
            text = (pathlib.Path(tmp) / "config.json").read_text()
            back = DetrConfig.from_pretrained(tmp)
        (d / "config.json").write_text(text)
        saved = json.loads(text)
        expected["variants"][name] = {
            "omitted": omitted(back.to_dict(), saved),
            "transformers_reads": truth(back),
        }
    (out / "expected.json").write_text(json.dumps(expected, indent=1) + "\n")
    print(json.dumps(expected, indent=1))


if __name__ == "__main__":
    main()
