//! A Hugging Face DETR `config.json`, read as transformers reads it and written as
//! transformers 5 writes it.
//!
//! [`HfConfig`] is the file as a serde struct: every key optional, a key left out taking
//! transformers' default (`DetrConfig.__init__`, and `PreTrainedConfig`'s two labels for
//! `id2label`; checked against transformers in `tests/config_defaults.rs`), keys this crate does
//! not use ignored. [`HfConfig::to_detr`] validates it into a [`DetrConfig`]: the activation,
//! position embedding, dilation and backbone this crate implements, `id2label` keys `0..n`.
//! Backbones: transformers' own ResNet (`backbone_config.model_type = "resnet"`, any number of
//! stages, DETR reading the last) or timm's (`"timm_backbone"`, or the hub's top-level
//! `backbone`), by depth.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Deserialize;
use serde_json::{Value, json};

use crate::error::{Error, Result};
use crate::model::{BackboneConfig, BackboneLayout, BlockKind, DetrConfig};

/// `config.json`'s `backbone_config`.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(default)]
pub struct HfBackbone {
    /// `resnet` (transformers' ResNet) or `timm_backbone`.
    pub model_type: Option<String>,
    /// timm: `resnet18` … `resnet101`.
    pub backbone: Option<String>,
    /// `basic` or `bottleneck` (default).
    pub layer_type: Option<String>,
    /// Only `relu`.
    pub hidden_act: Option<String>,
    /// Stem channels (default 64).
    pub embedding_size: Option<usize>,
    /// Channels per stage.
    pub hidden_sizes: Option<Vec<usize>>,
    /// Blocks per stage.
    pub depths: Option<Vec<usize>>,
    /// The stage DETR reads: the last.
    pub out_features: Option<Vec<String>>,
    /// Stride 2 in the first stage (default false).
    pub downsample_in_first_stage: bool,
    /// Stride in the bottleneck's first 1 × 1 (default false).
    pub downsample_in_bottleneck: bool,
}

/// A DETR `config.json` (module doc).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default)]
pub struct HfConfig {
    /// `detr`.
    pub model_type: Option<String>,
    /// Only `relu`.
    pub activation_function: Option<String>,
    /// Only `sine`.
    pub position_embedding_type: Option<String>,
    /// Only false (no DC5).
    pub dilation: Option<bool>,
    /// transformers' or timm's ResNet.
    pub backbone_config: Option<HfBackbone>,
    /// The hub's top-level timm backbone name.
    pub backbone: Option<String>,
    /// Class names by id, `"0"…"n−1"`.
    pub id2label: Option<BTreeMap<String, String>>,
    /// Read when `id2label` is absent (default 2).
    pub num_labels: Option<usize>,
    /// Model width (256).
    pub d_model: usize,
    /// Encoder layers (6).
    pub encoder_layers: usize,
    /// Decoder layers (6).
    pub decoder_layers: usize,
    /// Encoder heads (8).
    pub encoder_attention_heads: usize,
    /// Decoder heads (8).
    pub decoder_attention_heads: usize,
    /// Encoder feed-forward width (2048).
    pub encoder_ffn_dim: usize,
    /// Decoder feed-forward width (2048).
    pub decoder_ffn_dim: usize,
    /// Object queries (100).
    pub num_queries: usize,
    /// Dropout (0.1).
    pub dropout: f64,
    /// Auxiliary decoding losses (false).
    pub auxiliary_loss: bool,
}

impl Default for HfConfig {
    /// transformers' defaults.
    fn default() -> Self {
        Self {
            model_type: None,
            activation_function: None,
            position_embedding_type: None,
            dilation: None,
            backbone_config: None,
            backbone: None,
            id2label: None,
            num_labels: None,
            d_model: 256,
            encoder_layers: 6,
            decoder_layers: 6,
            encoder_attention_heads: 8,
            decoder_attention_heads: 8,
            encoder_ffn_dim: 2048,
            decoder_ffn_dim: 2048,
            num_queries: 100,
            dropout: 0.1,
            auxiliary_loss: false,
        }
    }
}

fn parse_err(path: &Path, msg: impl Into<String>) -> Error {
    Error::Parse {
        path: path.to_path_buf(),
        line: 0,
        msg: msg.into(),
    }
}

fn only(what: &str, value: Option<&String>, want: &str) -> Result<()> {
    match value {
        Some(x) if x != want => Err(Error::Invalid {
            what: what.into(),
            value: x.clone(),
            expected: format!("{want:?} (the only one implemented)"),
        }),
        _ => Ok(()),
    }
}

impl HfConfig {
    /// Parses the file's text; a malformed file or a key of the wrong type is an error naming
    /// the line and column.
    ///
    /// # Errors
    /// [`Error::Parse`] naming `path`.
    pub fn from_json_str(text: &str, path: &Path) -> Result<Self> {
        serde_json::from_str(text).map_err(|e| parse_err(path, e.to_string()))
    }

    /// Reads a parsed JSON value.
    ///
    /// # Errors
    /// [`Error::Parse`] naming `path` for a key of the wrong type.
    pub fn from_value(v: &Value, path: &Path) -> Result<Self> {
        Self::deserialize(v).map_err(|e| parse_err(path, e.to_string()))
    }

    /// The model this file describes, validated (module doc).
    ///
    /// # Errors
    /// [`Error::Invalid`] for what this crate does not implement or an inconsistent shape;
    /// [`Error::Parse`] for `id2label` keys that are not `0..n`.
    pub fn to_detr(&self, path: &Path) -> Result<DetrConfig> {
        if let Some(mt) = &self.model_type
            && mt != "detr"
        {
            return Err(parse_err(
                path,
                format!("model_type = {mt:?}, expected \"detr\""),
            ));
        }
        only(
            "activation_function",
            self.activation_function.as_ref(),
            "relu",
        )?;
        only(
            "position_embedding_type",
            self.position_embedding_type.as_ref(),
            "sine",
        )?;
        if self.dilation == Some(true) {
            return Err(Error::Invalid {
                what: "dilation".into(),
                value: "true".into(),
                expected: "false (DC5 backbones are not implemented)".into(),
            });
        }
        let backbone = self.backbone_cfg()?;
        let id2label = self.labels(path)?;
        let cfg = DetrConfig {
            backbone,
            d_model: self.d_model,
            encoder_layers: self.encoder_layers,
            decoder_layers: self.decoder_layers,
            encoder_attention_heads: self.encoder_attention_heads,
            decoder_attention_heads: self.decoder_attention_heads,
            encoder_ffn_dim: self.encoder_ffn_dim,
            decoder_ffn_dim: self.decoder_ffn_dim,
            num_queries: self.num_queries,
            num_labels: id2label.len(),
            dropout: self.dropout,
            id2label,
            auxiliary_loss: self.auxiliary_loss,
        };
        cfg.validate()?;
        Ok(cfg)
    }

    fn backbone_cfg(&self) -> Result<BackboneConfig> {
        match self.backbone_config.as_ref() {
            Some(b) if b.model_type.as_deref() == Some("resnet") => hf_resnet(b),
            other => {
                // timm: backbone_config {model_type: timm_backbone, backbone: "resnet50"}
                // (transformers 5) or the hub's top-level {use_timm_backbone, backbone}.
                if let Some(mt) = other.and_then(|b| b.model_type.as_ref())
                    && mt != "timm_backbone"
                {
                    return Err(Error::Invalid {
                        what: "backbone_config.model_type".into(),
                        value: mt.clone(),
                        expected: "\"resnet\" or \"timm_backbone\"".into(),
                    });
                }
                let name = other
                    .and_then(|b| b.backbone.as_deref())
                    .or(self.backbone.as_deref())
                    .unwrap_or("resnet50");
                name.strip_prefix("resnet")
                    .and_then(|d| d.parse::<usize>().ok())
                    .and_then(|d| BackboneConfig::resnet(d, BackboneLayout::Timm))
                    .ok_or_else(|| Error::Invalid {
                        what: "backbone".into(),
                        value: name.into(),
                        expected: "resnet18, resnet34, resnet50 or resnet101".into(),
                    })
            }
        }
    }

    /// Class names in id order. transformers' `save_pretrained` leaves `id2label` out when it
    /// equals `PreTrainedConfig`'s default, two labels `LABEL_0`, `LABEL_1` (which it reads back
    /// then); `num_labels` is never written but is read when present
    /// (`tools/detect/config_defaults.py`).
    fn labels(&self, path: &Path) -> Result<Vec<String>> {
        let Some(m) = &self.id2label else {
            let n = self.num_labels.unwrap_or(2);
            return Ok((0..n).map(|i| format!("LABEL_{i}")).collect());
        };
        let mut pairs: Vec<(usize, &String)> = m
            .iter()
            .map(|(k, x)| {
                let id = k.parse::<usize>().map_err(|_| {
                    parse_err(path, format!("id2label key {k:?} is not an integer"))
                })?;
                Ok((id, x))
            })
            .collect::<Result<_>>()?;
        pairs.sort();
        if pairs.iter().enumerate().any(|(i, (id, _))| *id != i) {
            return Err(parse_err(path, "id2label keys are not 0..n"));
        }
        Ok(pairs.into_iter().map(|(_, n)| n.clone()).collect())
    }
}

/// transformers' own ResNet; DETR reads the last stage, which HF names `stage{N}` after
/// `depths`, so a 3-stage ResNet (stride 16) is `out_features: ["stage3"]`.
fn hf_resnet(b: &HfBackbone) -> Result<BackboneConfig> {
    only("backbone_config.hidden_act", b.hidden_act.as_ref(), "relu")?;
    let missing = |key: &str| Error::Invalid {
        what: format!("backbone_config.{key}"),
        value: "missing".into(),
        expected: "a list of integers, one per stage".into(),
    };
    let depths = b.depths.clone().ok_or_else(|| missing("depths"))?;
    let hidden_sizes = b
        .hidden_sizes
        .clone()
        .ok_or_else(|| missing("hidden_sizes"))?;
    let last = format!("stage{}", depths.len());
    if let Some(of) = &b.out_features
        && of.last() != Some(&last)
    {
        return Err(Error::Invalid {
            what: "backbone_config.out_features".into(),
            value: format!("{of:?}"),
            expected: format!(
                "ending with \"{last}\" (the last of {} stages)",
                depths.len()
            ),
        });
    }
    let block = match b.layer_type.as_deref().unwrap_or("bottleneck") {
        "basic" => BlockKind::Basic,
        "bottleneck" => BlockKind::Bottleneck,
        other => {
            return Err(Error::Invalid {
                what: "backbone_config.layer_type".into(),
                value: other.into(),
                expected: "\"basic\" or \"bottleneck\"".into(),
            });
        }
    };
    Ok(BackboneConfig {
        block,
        embedding_size: b.embedding_size.unwrap_or(64),
        hidden_sizes,
        depths,
        downsample_in_first_stage: b.downsample_in_first_stage,
        downsample_in_bottleneck: b.downsample_in_bottleneck,
        layout: BackboneLayout::Hf,
    })
}

/// Parse a `DetrConfig` from a Hugging Face `config.json` value (read from `path`, for errors):
/// [`HfConfig::from_value`] then [`HfConfig::to_detr`].
///
/// # Errors
/// As those two.
pub fn parse_config(v: &Value, path: &Path) -> Result<DetrConfig> {
    HfConfig::from_value(v, path)?.to_detr(path)
}

/// The `config.json` value for `cfg`, as transformers 5 writes it (loadable by
/// `DetrForObjectDetection.from_pretrained`).
#[must_use]
pub fn config_json(cfg: &DetrConfig) -> Value {
    let b = &cfg.backbone;
    let backbone_config = match b.layout {
        BackboneLayout::Hf => json!({
            "model_type": "resnet",
            "layer_type": match b.block { BlockKind::Basic => "basic", BlockKind::Bottleneck => "bottleneck" },
            "embedding_size": b.embedding_size,
            "hidden_sizes": b.hidden_sizes,
            "depths": b.depths,
            "downsample_in_first_stage": b.downsample_in_first_stage,
            "downsample_in_bottleneck": b.downsample_in_bottleneck,
            "hidden_act": "relu",
            "num_channels": 3,
            "out_features": [format!("stage{}", b.depths.len())],
            "out_indices": [b.depths.len()],
            "stage_names": std::iter::once("stem".to_string())
                .chain((1..=b.depths.len()).map(|s| format!("stage{s}")))
                .collect::<Vec<_>>(),
        }),
        BackboneLayout::Timm => {
            let depth = match (b.block, b.depths.as_slice()) {
                (BlockKind::Basic, [2, 2, 2, 2]) => "resnet18",
                (BlockKind::Basic, _) => "resnet34",
                (BlockKind::Bottleneck, [3, 4, 23, 3]) => "resnet101",
                _ => "resnet50",
            };
            json!({
                "model_type": "timm_backbone",
                "backbone": depth,
                "num_channels": 3,
                "features_only": true,
                "use_pretrained_backbone": false,
                "out_indices": [1, 2, 3, 4],
            })
        }
    };
    let id2label: serde_json::Map<String, Value> = cfg
        .id2label
        .iter()
        .enumerate()
        .map(|(i, n)| (i.to_string(), Value::String(n.clone())))
        .collect();
    let label2id: serde_json::Map<String, Value> = cfg
        .id2label
        .iter()
        .enumerate()
        .map(|(i, n)| (n.clone(), json!(i)))
        .collect();
    json!({
        "architectures": ["DetrForObjectDetection"],
        "model_type": "detr",
        "activation_function": "relu",
        "activation_dropout": 0.0,
        "attention_dropout": 0.0,
        "auxiliary_loss": cfg.auxiliary_loss,
        "backbone_config": backbone_config,
        "d_model": cfg.d_model,
        "decoder_attention_heads": cfg.decoder_attention_heads,
        "decoder_ffn_dim": cfg.decoder_ffn_dim,
        "decoder_layers": cfg.decoder_layers,
        "dilation": false,
        "dropout": cfg.dropout,
        "encoder_attention_heads": cfg.encoder_attention_heads,
        "encoder_ffn_dim": cfg.encoder_ffn_dim,
        "encoder_layers": cfg.encoder_layers,
        "id2label": id2label,
        "label2id": label2id,
        "num_channels": 3,
        "num_queries": cfg.num_queries,
        "position_embedding_type": "sine",
        "dtype": "float32",
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrong_types_and_unimplemented_choices_are_named() {
        let p = Path::new("config.json");
        let err = HfConfig::from_json_str("{\n  \"d_model\": 2.5\n}", p)
            .unwrap_err()
            .to_string();
        assert!(err.contains("line 2"), "{err}");
        for (v, says) in [
            (json!({"model_type": "yolo"}), "model_type"),
            (
                json!({"activation_function": "gelu"}),
                "activation_function",
            ),
            (json!({"dilation": true}), "dilation"),
            (json!({"backbone": "vgg16"}), "backbone"),
            (
                json!({"backbone_config": {"model_type": "swin"}}),
                "model_type",
            ),
            (
                json!({"backbone_config": {"model_type": "resnet", "depths": [1, 1]}}),
                "hidden_sizes",
            ),
            (json!({"id2label": {"0": "a", "2": "b"}}), "0..n"),
            (json!({"id2label": {"x": "a"}}), "not an integer"),
            (json!({"num_queries": -1}), "num_queries"),
        ] {
            let err = parse_config(&v, p).unwrap_err().to_string();
            assert!(err.contains(says) || err.contains("invalid"), "{v}: {err}");
        }
        // an empty file is DETR-ResNet-50 with two labels
        let c = parse_config(&json!({}), p).unwrap();
        assert_eq!((c.d_model, c.num_queries, c.num_labels), (256, 100, 2));
    }
}
