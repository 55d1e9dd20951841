//! Hugging Face `DetrForObjectDetection` folders: `config.json`, `model.safetensors` and,
//! when present, `preprocessor_config.json`, as `save_pretrained` writes them.
//!
//! Tensor names are read from the file and mapped onto one canonical layout, the hub's
//! (`facebook/detr-resnet-50`, and what transformers 5's `save_pretrained` still writes):
//! `model.backbone.conv_encoder.model.*`, `self_attn.out_proj`, `fc1`/`fc2` directly under
//! the layer. transformers 5's in-memory `state_dict()` names (`model.backbone.model.*`,
//! `o_proj`, `mlp.fc1`) are accepted too. Backbones: timm's ResNet (`conv1`, `bn1`,
//! `layerS.L.convK`, `downsample.{0,1}`) and transformers' own (`use_timm_backbone=False`:
//! `embedder.embedder.convolution`, `encoder.stages.S.layers.L.layer.K`, `shortcut`).
//! `num_batches_tracked` buffers are ignored, as HF's frozen batch-norm ignores them. A
//! missing, extra or wrong-shaped tensor is an error naming it. F32, F16 and BF16 load; the
//! model computes in f32.
//!
//! PyTorch `nn.Linear` stores `[out, in]`; burn's `Linear` `[in, out]`: transposed at the edge.
//! Convolution weights are `[out, in, kh, kw]` in both.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use burn::module::{Param, RunningState};
use burn::nn::attention::MultiHeadAttention;
use burn::nn::conv::Conv2d;
use burn::nn::{LayerNorm, Linear};
use burn::tensor::{Device, Tensor, TensorData};

use crate::error::{Error, Result};
use crate::model::backbone::{ConvBn, FrozenBatchNorm};
use crate::model::transformer::{DecoderLayer, EncoderLayer, Ffn};
use crate::model::{BackboneLayout, DetrConfig, DetrModel};
use crate::preprocess::ProcessorConfig;

pub use crate::hf_config::{HfConfig, config_json, parse_config};

/// A tensor on the host: shape and f32 values, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct HostTensor {
    /// Shape.
    pub shape: Vec<usize>,
    /// Values.
    pub data: Vec<f32>,
}

/// Map a stored tensor name to the canonical hub name; `None` for buffers to ignore.
#[must_use]
pub fn canonical_name(name: &str) -> Option<String> {
    if name.ends_with("num_batches_tracked") {
        return None;
    }
    let mut n = name.to_owned();
    if let Some(rest) = n.strip_prefix("model.backbone.model.") {
        n = format!("model.backbone.conv_encoder.model.{rest}");
    }
    n = n.replace(".o_proj.", ".out_proj.");
    n = n
        .replace(".mlp.fc1.", ".fc1.")
        .replace(".mlp.fc2.", ".fc2.");
    Some(n)
}

/// Read every tensor of a safetensors file, keyed by canonical name (value: stored name and
/// tensor).
pub fn read_safetensors(path: &Path) -> Result<BTreeMap<String, (String, HostTensor)>> {
    let bytes = std::fs::read(path).map_err(Error::io(path))?;
    let st = safetensors::SafeTensors::deserialize(&bytes).map_err(|e| Error::Safetensors {
        path: path.to_path_buf(),
        msg: e.to_string(),
    })?;
    let mut out = BTreeMap::new();
    for (name, view) in st.tensors() {
        let Some(canon) = canonical_name(&name) else {
            continue;
        };
        let shape = view.shape().to_vec();
        let raw = view.data();
        let data: Vec<f32> = match view.dtype() {
            safetensors::Dtype::F32 => raw
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
            safetensors::Dtype::F16 => raw
                .chunks_exact(2)
                .map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32())
                .collect(),
            safetensors::Dtype::BF16 => raw
                .chunks_exact(2)
                .map(|c| half::bf16::from_le_bytes([c[0], c[1]]).to_f32())
                .collect(),
            other => {
                return Err(Error::TensorShape {
                    path: path.to_path_buf(),
                    name,
                    found: shape,
                    dtype: format!("{other:?}"),
                    expected: vec![],
                });
            }
        };
        if let Some((prev, _)) = out.get(&canon) {
            return Err(Error::UnexpectedTensor {
                path: path.to_path_buf(),
                name: format!("{name} (same tensor as {prev})"),
                more: String::new(),
            });
        }
        out.insert(canon, (name, HostTensor { shape, data }));
    }
    Ok(out)
}

/// Visits every tensor of a [`DetrModel`] with its canonical name.
pub(crate) trait Visitor {
    fn t1(&mut self, name: &str, p: &mut Param<Tensor<1>>) -> Result<()>;
    /// `transposed`: a burn `Linear` weight (`[in, out]`, stored `[out, in]`).
    fn t2(&mut self, name: &str, p: &mut Param<Tensor<2>>, transposed: bool) -> Result<()>;
    fn t4(&mut self, name: &str, p: &mut Param<Tensor<4>>) -> Result<()>;
}

pub(crate) fn visit_linear(v: &mut dyn Visitor, name: &str, l: &mut Linear) -> Result<()> {
    v.t2(&format!("{name}.weight"), &mut l.weight, true)?;
    if let Some(b) = l.bias.as_mut() {
        v.t1(&format!("{name}.bias"), b)?;
    }
    Ok(())
}

fn visit_ln(v: &mut dyn Visitor, name: &str, l: &mut LayerNorm) -> Result<()> {
    v.t1(&format!("{name}.weight"), &mut l.gamma)?;
    if let Some(b) = l.beta.as_mut() {
        v.t1(&format!("{name}.bias"), b)?;
    }
    Ok(())
}

fn visit_conv(v: &mut dyn Visitor, name: &str, c: &mut Conv2d) -> Result<()> {
    v.t4(&format!("{name}.weight"), &mut c.weight)?;
    if let Some(b) = c.bias.as_mut() {
        v.t1(&format!("{name}.bias"), b)?;
    }
    Ok(())
}

fn visit_bn(v: &mut dyn Visitor, name: &str, bn: &mut FrozenBatchNorm) -> Result<()> {
    v.t1(&format!("{name}.weight"), &mut bn.weight)?;
    v.t1(&format!("{name}.bias"), &mut bn.bias)?;
    for (suffix, state) in [
        ("running_mean", &mut bn.running_mean),
        ("running_var", &mut bn.running_var),
    ] {
        // a buffer, visited as a frozen parameter and put back
        let mut p = Param::from_tensor(state.value()).set_require_grad(false);
        v.t1(&format!("{name}.{suffix}"), &mut p)?;
        *state = RunningState::new(p.val());
    }
    Ok(())
}

fn visit_mha(v: &mut dyn Visitor, name: &str, m: &mut MultiHeadAttention) -> Result<()> {
    visit_linear(v, &format!("{name}.q_proj"), &mut m.query)?;
    visit_linear(v, &format!("{name}.k_proj"), &mut m.key)?;
    visit_linear(v, &format!("{name}.v_proj"), &mut m.value)?;
    visit_linear(v, &format!("{name}.out_proj"), &mut m.output)
}

fn visit_ffn(v: &mut dyn Visitor, name: &str, f: &mut Ffn) -> Result<()> {
    visit_linear(v, &format!("{name}.fc1"), &mut f.fc1)?;
    visit_linear(v, &format!("{name}.fc2"), &mut f.fc2)
}

fn visit_convbn(
    v: &mut dyn Visitor,
    layout: BackboneLayout,
    conv: &str,
    bn: &str,
    cb: &mut ConvBn,
) -> Result<()> {
    let _ = layout;
    visit_conv(v, conv, &mut cb.conv)?;
    visit_bn(v, bn, &mut cb.bn)
}

fn visit_model(v: &mut dyn Visitor, m: &mut DetrModel, layout: BackboneLayout) -> Result<()> {
    let p = "model.backbone.conv_encoder.model";
    match layout {
        BackboneLayout::Hf => visit_convbn(
            v,
            layout,
            &format!("{p}.embedder.embedder.convolution"),
            &format!("{p}.embedder.embedder.normalization"),
            &mut m.backbone.stem,
        )?,
        BackboneLayout::Timm => visit_convbn(
            v,
            layout,
            &format!("{p}.conv1"),
            &format!("{p}.bn1"),
            &mut m.backbone.stem,
        )?,
    }
    for (s, stage) in m.backbone.stages.iter_mut().enumerate() {
        for (l, block) in stage.iter_mut().enumerate() {
            let (sc_conv, sc_bn) = match layout {
                BackboneLayout::Hf => {
                    let b = format!("{p}.encoder.stages.{s}.layers.{l}");
                    (
                        format!("{b}.shortcut.convolution"),
                        format!("{b}.shortcut.normalization"),
                    )
                }
                BackboneLayout::Timm => {
                    let b = format!("{p}.layer{}.{l}", s + 1);
                    (format!("{b}.downsample.0"), format!("{b}.downsample.1"))
                }
            };
            // HF visits the shortcut first; the order does not matter for loading.
            if let Some(sc) = block.shortcut.as_mut() {
                visit_convbn(v, layout, &sc_conv, &sc_bn, sc)?;
            }
            for (k, cb) in block.layers.iter_mut().enumerate() {
                let (c, b) = match layout {
                    BackboneLayout::Hf => {
                        let b = format!("{p}.encoder.stages.{s}.layers.{l}.layer.{k}");
                        (format!("{b}.convolution"), format!("{b}.normalization"))
                    }
                    BackboneLayout::Timm => {
                        let b = format!("{p}.layer{}.{l}", s + 1);
                        (format!("{b}.conv{}", k + 1), format!("{b}.bn{}", k + 1))
                    }
                };
                visit_convbn(v, layout, &c, &b, cb)?;
            }
        }
    }
    visit_conv(v, "model.input_projection", &mut m.input_projection)?;
    v.t2(
        "model.query_position_embeddings.weight",
        &mut m.query_position_embeddings,
        false,
    )?;
    for (i, l) in m.encoder.iter_mut().enumerate() {
        visit_encoder_layer(v, &format!("model.encoder.layers.{i}"), l)?;
    }
    for (i, l) in m.decoder.iter_mut().enumerate() {
        visit_decoder_layer(v, &format!("model.decoder.layers.{i}"), l)?;
    }
    visit_ln(v, "model.decoder.layernorm", &mut m.decoder_layernorm)?;
    visit_linear(v, "class_labels_classifier", &mut m.class_labels_classifier)?;
    for (i, l) in m.bbox_predictor.iter_mut().enumerate() {
        visit_linear(v, &format!("bbox_predictor.layers.{i}"), l)?;
    }
    Ok(())
}

fn visit_encoder_layer(v: &mut dyn Visitor, p: &str, l: &mut EncoderLayer) -> Result<()> {
    visit_mha(v, &format!("{p}.self_attn"), &mut l.self_attn)?;
    visit_ln(
        v,
        &format!("{p}.self_attn_layer_norm"),
        &mut l.self_attn_layer_norm,
    )?;
    visit_ffn(v, p, &mut l.ffn)?;
    visit_ln(v, &format!("{p}.final_layer_norm"), &mut l.final_layer_norm)
}

fn visit_decoder_layer(v: &mut dyn Visitor, p: &str, l: &mut DecoderLayer) -> Result<()> {
    visit_mha(v, &format!("{p}.self_attn"), &mut l.self_attn)?;
    visit_ln(
        v,
        &format!("{p}.self_attn_layer_norm"),
        &mut l.self_attn_layer_norm,
    )?;
    visit_mha(v, &format!("{p}.encoder_attn"), &mut l.encoder_attn)?;
    visit_ln(
        v,
        &format!("{p}.encoder_attn_layer_norm"),
        &mut l.encoder_attn_layer_norm,
    )?;
    visit_ffn(v, p, &mut l.ffn)?;
    visit_ln(v, &format!("{p}.final_layer_norm"), &mut l.final_layer_norm)
}

fn host_of<const D: usize>(t: &Tensor<D>) -> Result<Vec<f32>> {
    t.to_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .map_err(|e| Error::Invalid {
            what: "tensor data".into(),
            value: format!("{e:?}"),
            expected: "f32 values".into(),
        })
}

fn transpose2(data: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut out = vec![0f32; data.len()];
    for r in 0..rows {
        for c in 0..cols {
            out[c * rows + r] = data[r * cols + c];
        }
    }
    out
}

pub(crate) struct Loader<'a> {
    pub(crate) path: &'a Path,
    pub(crate) map: BTreeMap<String, (String, HostTensor)>,
    pub(crate) device: Device,
}

impl Loader<'_> {
    fn take(&mut self, name: &str, expected: Vec<usize>) -> Result<Vec<f32>> {
        let Some((stored, t)) = self.map.remove(name) else {
            return Err(Error::MissingTensor {
                path: self.path.to_path_buf(),
                name: name.to_owned(),
                shape: expected,
            });
        };
        if t.shape != expected {
            return Err(Error::TensorShape {
                path: self.path.to_path_buf(),
                name: stored,
                found: t.shape,
                dtype: "as stored".into(),
                expected,
            });
        }
        Ok(t.data)
    }
}

/// Put `t` in `p`, keeping the parameter's id and, on an autodiff device, whether it trains
/// (a loaded checkpoint must train on; frozen batch-norm statistics must stay frozen).
fn replace<const D: usize>(p: &mut Param<Tensor<D>>, t: Tensor<D>) {
    let old = std::mem::replace(p, Param::from_tensor(t.clone()));
    *p = if t.device().is_autodiff() {
        old.map(|o| t.set_require_grad(o.is_require_grad()))
    } else {
        old.map(|_| t)
    };
}

impl Visitor for Loader<'_> {
    fn t1(&mut self, name: &str, p: &mut Param<Tensor<1>>) -> Result<()> {
        let shape = p.lazy_shape().dims::<1>();
        let data = self.take(name, shape.to_vec())?;
        replace(
            p,
            Tensor::from_data(TensorData::new(data, shape), &self.device),
        );
        Ok(())
    }
    fn t2(&mut self, name: &str, p: &mut Param<Tensor<2>>, transposed: bool) -> Result<()> {
        let [a, b] = p.lazy_shape().dims::<2>();
        let t = if transposed {
            let data = self.take(name, vec![b, a])?;
            TensorData::new(transpose2(&data, b, a), [a, b])
        } else {
            TensorData::new(self.take(name, vec![a, b])?, [a, b])
        };
        replace(p, Tensor::from_data(t, &self.device));
        Ok(())
    }
    fn t4(&mut self, name: &str, p: &mut Param<Tensor<4>>) -> Result<()> {
        let shape = p.lazy_shape().dims::<4>();
        let data = self.take(name, shape.to_vec())?;
        replace(
            p,
            Tensor::from_data(TensorData::new(data, shape), &self.device),
        );
        Ok(())
    }
}

pub(crate) struct Saver {
    pub(crate) out: Vec<(String, HostTensor)>,
}

impl Visitor for Saver {
    fn t1(&mut self, name: &str, p: &mut Param<Tensor<1>>) -> Result<()> {
        let t = p.val();
        let shape = t.dims().to_vec();
        self.out.push((
            name.to_owned(),
            HostTensor {
                shape,
                data: host_of(&t)?,
            },
        ));
        Ok(())
    }
    fn t2(&mut self, name: &str, p: &mut Param<Tensor<2>>, transposed: bool) -> Result<()> {
        let t = p.val();
        let [a, b] = t.dims();
        let data = host_of(&t)?;
        let (shape, data) = if transposed {
            (vec![b, a], transpose2(&data, a, b))
        } else {
            (vec![a, b], data)
        };
        self.out.push((name.to_owned(), HostTensor { shape, data }));
        Ok(())
    }
    fn t4(&mut self, name: &str, p: &mut Param<Tensor<4>>) -> Result<()> {
        let t = p.val();
        let shape = t.dims().to_vec();
        self.out.push((
            name.to_owned(),
            HostTensor {
                shape,
                data: host_of(&t)?,
            },
        ));
        Ok(())
    }
}

/// Load the model's tensors from `path` (a `model.safetensors`) into `model` in place.
/// Every tensor of the file must be used and every model tensor present.
pub fn load_weights(
    model: &mut DetrModel,
    layout: BackboneLayout,
    path: &Path,
    device: &Device,
) -> Result<()> {
    let map = read_safetensors(path)?;
    let mut loader = Loader {
        path,
        map,
        device: device.clone(),
    };
    visit_model(&mut loader, model, layout)?;
    if let Some((_, (stored, _))) = loader.map.iter().next() {
        let n = loader.map.len();
        return Err(Error::UnexpectedTensor {
            path: path.to_path_buf(),
            name: stored.clone(),
            more: if n > 1 {
                format!(", and {} more", n - 1)
            } else {
                String::new()
            },
        });
    }
    Ok(())
}

/// All tensors of `model` under their hub names, in visiting order.
pub fn named_tensors(
    model: &DetrModel,
    layout: BackboneLayout,
) -> Result<Vec<(String, HostTensor)>> {
    let mut m = model.clone();
    let mut saver = Saver { out: Vec::new() };
    visit_model(&mut saver, &mut m, layout)?;
    Ok(saver.out)
}

/// Serialise tensors as a safetensors file (F32, `{"format": "pt"}` metadata as HF writes).
pub fn safetensors_bytes(tensors: &[(String, HostTensor)], path: &Path) -> Result<Vec<u8>> {
    let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = Vec::new();
    let _ = views;
    let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = tensors
        .iter()
        .map(|(n, t)| {
            (
                n.clone(),
                t.shape.clone(),
                t.data.iter().flat_map(|x| x.to_le_bytes()).collect(),
            )
        })
        .collect();
    let mut views = Vec::with_capacity(bytes.len());
    for (n, shape, b) in &bytes {
        let v = safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), b)
            .map_err(|e| Error::Safetensors {
                path: path.to_path_buf(),
                msg: format!("{n}: {e}"),
            })?;
        views.push((n.clone(), v));
    }
    let meta = std::collections::HashMap::from([("format".to_owned(), "pt".to_owned())]);
    safetensors::tensor::serialize(views, Some(meta)).map_err(|e| Error::Safetensors {
        path: path.to_path_buf(),
        msg: e.to_string(),
    })
}

/// A DETR loaded from a folder: its shape, weights and image processor.
#[derive(Debug, Clone)]
pub struct Loaded {
    /// The model's shape and class names.
    pub config: DetrConfig,
    /// The weights.
    pub model: DetrModel,
    /// Pre-processing settings (`preprocessor_config.json`, or DETR's defaults).
    pub processor: ProcessorConfig,
}

/// Load a Hugging Face DETR folder onto `device`.
pub fn load_folder(dir: &Path, device: &Device) -> Result<Loaded> {
    let cpath = dir.join("config.json");
    let text = std::fs::read_to_string(&cpath).map_err(Error::io(&cpath))?;
    let config = HfConfig::from_json_str(&text, &cpath)?.to_detr(&cpath)?;
    let mut model = config.init(device)?;
    let wpath = dir.join("model.safetensors");
    if !wpath.exists() {
        return Err(Error::Io {
            path: wpath,
            source: std::io::Error::new(
                std::io::ErrorKind::NotFound,
                "no model.safetensors in the folder (pytorch_model.bin is not read)",
            ),
        });
    }
    load_weights(&mut model, config.backbone.layout, &wpath, device)?;
    let ppath = dir.join("preprocessor_config.json");
    let processor = if ppath.exists() {
        ProcessorConfig::from_file(&ppath)?
    } else {
        ProcessorConfig::default()
    };
    Ok(Loaded {
        config,
        model,
        processor,
    })
}

/// Save as a Hugging Face folder (`config.json`, `model.safetensors`,
/// `preprocessor_config.json`), each file written atomically.
pub fn save_folder(
    dir: &Path,
    config: &DetrConfig,
    model: &DetrModel,
    processor: &ProcessorConfig,
) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(Error::io(dir))?;
    let tensors = named_tensors(model, config.backbone.layout)?;
    let wpath: PathBuf = dir.join("model.safetensors");
    vservo_io::write_atomic(&wpath, &safetensors_bytes(&tensors, &wpath)?)?;
    let cpath = dir.join("config.json");
    let text = serde_json::to_string_pretty(&config_json(config)).unwrap_or_default();
    vservo_io::write_atomic(&cpath, text.as_bytes())?;
    let ppath = dir.join("preprocessor_config.json");
    let text = serde_json::to_string_pretty(&processor.to_json()).unwrap_or_default();
    Ok(vservo_io::write_atomic(&ppath, text.as_bytes())?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::{ModelSpec, TrainConfig};
    use serde_json::json;

    fn three_stage() -> DetrConfig {
        let cfg = TrainConfig {
            model: ModelSpec {
                hidden_sizes: vec![8, 16, 32],
                depths: vec![1, 1, 2],
                ..ModelSpec::default()
            },
            ..TrainConfig::default()
        };
        cfg.detr_config_for(&["a".into(), "b".into()])
    }

    #[test]
    fn a_three_stage_backbone_round_trips_as_transformers_names_it() {
        let cfg = three_stage();
        cfg.validate().unwrap();
        let v = config_json(&cfg);
        let b = &v["backbone_config"];
        assert_eq!(b["out_features"], json!(["stage3"]));
        assert_eq!(b["out_indices"], json!([3]));
        assert_eq!(
            b["stage_names"],
            json!(["stem", "stage1", "stage2", "stage3"])
        );
        assert_eq!(parse_config(&v, Path::new("config.json")).unwrap(), cfg);
        // stride 16 on the device too: 4 (stem + pool) · 2 · 2
        let model = cfg.init(&Device::default()).unwrap();
        assert_eq!(model.backbone.stride(), 16);
    }

    #[test]
    fn an_out_feature_other_than_the_last_stage_is_refused() {
        let mut v = config_json(&three_stage());
        v["backbone_config"]["out_features"] = json!(["stage4"]);
        let e = parse_config(&v, Path::new("config.json"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("backbone_config.out_features") && e.contains("stage3"),
            "{e}"
        );
    }
}
