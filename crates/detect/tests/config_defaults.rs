//! `config.json` files as transformers 5 saves them (`tools/detect/config_defaults.py`:
//! `DetrConfig` variants through `save_pretrained`, which leaves out every key equal to
//! `PreTrainedConfig`'s default) read as transformers reads them: each key it left out means
//! what transformers fills in for it, and a small model saved with the default two labels (no
//! `id2label` in the file) loads.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use serde_json::Value;
use vservo_detect::model::backbone::{BackboneLayout, BlockKind};
use vservo_detect::{Detr, DetrConfig, ProcessorConfig, hf};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/config_defaults")
}

fn expected() -> Value {
    serde_json::from_str(&std::fs::read_to_string(fixtures().join("expected.json")).unwrap())
        .unwrap()
}

fn saved(variant: &str) -> (Value, PathBuf) {
    let p = fixtures().join(variant).join("config.json");
    (
        serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap(),
        p,
    )
}

/// Our reading of `variant` equals what transformers read back from the same file.
fn agrees_with_transformers(variant: &str, ours: &DetrConfig, theirs: &Value) {
    let n = |k: &str| theirs[k].as_u64().unwrap() as usize;
    assert_eq!(ours.num_labels, n("num_labels"), "{variant}: num_labels");
    let labels: Vec<String> = serde_json::from_value(theirs["id2label"].clone()).unwrap();
    assert_eq!(ours.id2label, labels, "{variant}: id2label");
    for (k, v) in [
        ("d_model", ours.d_model),
        ("encoder_layers", ours.encoder_layers),
        ("decoder_layers", ours.decoder_layers),
        ("encoder_attention_heads", ours.encoder_attention_heads),
        ("decoder_attention_heads", ours.decoder_attention_heads),
        ("encoder_ffn_dim", ours.encoder_ffn_dim),
        ("decoder_ffn_dim", ours.decoder_ffn_dim),
        ("num_queries", ours.num_queries),
    ] {
        assert_eq!(v, n(k), "{variant}: {k}");
    }
    assert_eq!(Some(ours.dropout), theirs["dropout"].as_f64(), "{variant}");
    assert_eq!(
        Some(ours.auxiliary_loss),
        theirs["auxiliary_loss"].as_bool(),
        "{variant}"
    );
    let b = &theirs["backbone"];
    let ob = &ours.backbone;
    match b["model_type"].as_str().unwrap() {
        "resnet" => {
            assert_eq!(ob.layout, BackboneLayout::Hf, "{variant}");
            let block = match b["layer_type"].as_str().unwrap() {
                "basic" => BlockKind::Basic,
                _ => BlockKind::Bottleneck,
            };
            assert_eq!(ob.block, block, "{variant}");
            assert_eq!(
                ob.embedding_size,
                b["embedding_size"].as_u64().unwrap() as usize
            );
            let v = |k: &str| -> Vec<usize> { serde_json::from_value(b[k].clone()).unwrap() };
            assert_eq!(ob.hidden_sizes, v("hidden_sizes"), "{variant}");
            assert_eq!(ob.depths, v("depths"), "{variant}");
            assert_eq!(
                Some(ob.downsample_in_first_stage),
                b["downsample_in_first_stage"].as_bool()
            );
            assert_eq!(
                Some(ob.downsample_in_bottleneck),
                b["downsample_in_bottleneck"].as_bool()
            );
        }
        "timm_backbone" => {
            assert_eq!(
                b["backbone"], "resnet50",
                "{variant}: the fixtures' timm backbone"
            );
            assert_eq!(ob.layout, BackboneLayout::Timm, "{variant}");
            assert_eq!(
                (ob.block, ob.depths.as_slice()),
                (BlockKind::Bottleneck, &[3, 4, 6, 3][..]),
                "{variant}: ResNet-50"
            );
        }
        other => panic!("{variant}: backbone {other} in the fixture"),
    }
}

#[test]
fn every_variant_reads_as_transformers_reads_it() {
    let exp = expected();
    let variants = exp["variants"].as_object().unwrap();
    assert_eq!(variants.len(), 4);
    for (name, v) in variants {
        let (cfg, path) = saved(name);
        let ours = hf::parse_config(&cfg, &path).unwrap();
        agrees_with_transformers(name, &ours, &v["transformers_reads"]);
    }
}

/// One check per key transformers left out of a file: writing in the value transformers gives
/// it changes nothing in our reading (so our default for it is transformers').
#[test]
fn each_omitted_key_reads_as_its_transformers_value() {
    let exp = expected();
    let mut keys = std::collections::BTreeSet::new();
    for (name, v) in exp["variants"].as_object().unwrap() {
        let (cfg, path) = saved(name);
        let ours = hf::parse_config(&cfg, &path).unwrap();
        for (key, value) in v["omitted"].as_object().unwrap() {
            let mut filled = cfg.clone();
            match key.split_once('.') {
                Some((outer, inner)) => filled[outer][inner] = value.clone(),
                None => filled[key.as_str()] = value.clone(),
            }
            let with = hf::parse_config(&filled, &path).unwrap();
            assert_eq!(with, ours, "{name}: `{key}` = {value} read differently");
            keys.insert(key.clone());
        }
    }
    // the keys transformers 5.27 leaves out; `id2label` (and `label2id`) among them, which
    // carries the number of classes
    for k in ["id2label", "label2id", "dtype", "architectures"] {
        assert!(keys.contains(k), "{k} not among the omitted keys {keys:?}");
    }
}

/// The folder: a small DETR saved with the default two labels has no `id2label` in its
/// `config.json`, and its class head is `[2 + 1, d]`; it loads.
#[test]
fn a_folder_saved_without_id2label_loads_with_two_labels() {
    let (cfg, path) = saved("small_two_labels");
    assert!(cfg.get("id2label").is_none() && cfg.get("num_labels").is_none());
    let parsed = hf::parse_config(&cfg, &path).unwrap();
    assert_eq!(parsed.id2label, ["LABEL_0", "LABEL_1"]);
    let dev = vservo_detect::default_device();
    let model = parsed.init(&dev).unwrap();
    let dir = std::env::temp_dir().join(format!("vservo-detect-cfgdef-{}", std::process::id()));
    Detr::from_parts(parsed.clone(), model, ProcessorConfig::default(), &dev)
        .save(&dir)
        .unwrap();
    // the weights of a two-label model under the file transformers wrote
    std::fs::copy(&path, dir.join("config.json")).unwrap();
    let detr = Detr::load(&dir).unwrap();
    assert_eq!(detr.config, parsed);
    let dets = detr.detect(&vec![128u8; 32 * 24 * 3], 32, 24, 0.0).unwrap();
    assert_eq!(dets.len(), 5);
    assert!(dets.iter().all(|d| d.label < 2));
    std::fs::remove_dir_all(&dir).unwrap();
}
