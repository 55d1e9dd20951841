//! DETR, DEtection TRansformer (Carion et al., *End-to-End Object Detection with
//! Transformers*, ECCV 2020), the detector of the paper's §3.2, laid out as Hugging Face's
//! `DetrForObjectDetection` so its weights load tensor for tensor ([`crate::hf`]).
//!
//! `pixel_values` `[B, 3, H, W]` (ImageNet-normalised, see [`crate::preprocess`]) and a pixel
//! mask (1 = real pixel, 0 = padding) →
//! backbone ([`backbone`], stride 32) `[B, C, h, w]` → 1×1 `input_projection` to `d_model` →
//! flatten to `[B, h·w, d]` with sine positions ([`position`]) → encoder → decoder on
//! `num_queries` learned query positions (input zeros) → final decoder LayerNorm →
//! class head `[B, Q, num_labels + 1]` (the last class is "no object") and a 3-layer box MLP
//! with ReLU and a sigmoid: `[B, Q, 4]` as `(cx, cy, w, h)` relative to the unpadded image.
//! With `aux`, the same heads on the LayerNorm'd output of every decoder layer (DETR's
//! auxiliary decoding losses).

pub mod backbone;
pub mod fused;
pub mod position;
pub mod transformer;

use burn::module::{Module, Param};
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::tensor::activation::{relu, sigmoid};
use burn::tensor::{Bool, Device, Distribution, Tensor, TensorData};
use serde::{Deserialize, Serialize};

pub use backbone::{BackboneConfig, BackboneLayout, BlockKind, ResNet};
use transformer::{DecoderLayer, EncoderLayer};

use crate::error::{Error, Result};

/// Shape of a DETR; the subset of HF's `DetrConfig` that the forward pass depends on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DetrConfig {
    /// The ResNet backbone.
    pub backbone: BackboneConfig,
    /// Transformer width (HF `d_model`, 256 in DETR-R50).
    pub d_model: usize,
    /// Encoder layers (6).
    pub encoder_layers: usize,
    /// Decoder layers (6).
    pub decoder_layers: usize,
    /// Encoder attention heads (8).
    pub encoder_attention_heads: usize,
    /// Decoder attention heads (8).
    pub decoder_attention_heads: usize,
    /// Encoder FFN width (2048).
    pub encoder_ffn_dim: usize,
    /// Decoder FFN width (2048).
    pub decoder_ffn_dim: usize,
    /// Object queries (100).
    pub num_queries: usize,
    /// Real classes; the class head has one more, "no object" (91 for COCO's DETR).
    pub num_labels: usize,
    /// Transformer dropout during training (0.1).
    pub dropout: f64,
    /// Class names by label id (`id2label`), `num_labels` long.
    pub id2label: Vec<String>,
    /// HF's `auxiliary_loss`: when true, HF feeds each decoder layer the *LayerNorm'd* output
    /// of the previous one (and normalises the last twice); the original DETR does not. Kept
    /// so that such HF models give HF's numbers; our own models save `false`.
    #[serde(default)]
    pub auxiliary_loss: bool,
}

impl DetrConfig {
    /// DETR-R50 as `facebook/detr-resnet-50` (timm backbone, 91 labels).
    #[must_use]
    pub fn detr_resnet50() -> Self {
        Self {
            backbone: BackboneConfig {
                layout: BackboneLayout::Timm,
                ..resnet_or_default(50)
            },
            d_model: 256,
            encoder_layers: 6,
            decoder_layers: 6,
            encoder_attention_heads: 8,
            decoder_attention_heads: 8,
            encoder_ffn_dim: 2048,
            decoder_ffn_dim: 2048,
            num_queries: 100,
            num_labels: 91,
            dropout: 0.1,
            id2label: (0..91).map(|i| format!("LABEL_{i}")).collect(),
            auxiliary_loss: false,
        }
    }

    /// Multiply-adds of one forward pass on a `height × width` input, counted analytically:
    /// convolutions, linear layers and the two attention products (normalisations,
    /// activations, softmax and pooling left out). This is what DETR's paper and fvcore
    /// report as "GFLOPs" (one multiply-add counted once).
    #[must_use]
    pub fn macs(&self, height: usize, width: usize) -> f64 {
        let (mut f, [h, w], c) = self.backbone.macs(height, width);
        let (s, d, q) = ((h * w) as f64, self.d_model as f64, self.num_queries as f64);
        let lin = |n: f64, i: f64, o: f64| n * i * o;
        f += lin(s, c as f64, d);
        // attention: q, k, v and out projections, and the two products QKᵀ and AV
        let attn = |nq: f64, nk: f64| 2.0 * lin(nq, d, d) + 2.0 * lin(nk, d, d) + 2.0 * nq * nk * d;
        let enc_ffn = self.encoder_ffn_dim as f64;
        let dec_ffn = self.decoder_ffn_dim as f64;
        f += self.encoder_layers as f64 * (attn(s, s) + 2.0 * lin(s, d, enc_ffn));
        f += self.decoder_layers as f64 * (attn(q, q) + attn(q, s) + 2.0 * lin(q, d, dec_ffn));
        f + lin(q, d, (self.num_labels + 1) as f64) + 2.0 * lin(q, d, d) + lin(q, d, 4.0)
    }

    /// Check that the shape is buildable.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &str, value: String, expected: &str| {
            Err(Error::Invalid {
                what: field.into(),
                value,
                expected: expected.into(),
            })
        };
        let b = &self.backbone;
        let stages_ok = match b.layout {
            BackboneLayout::Timm => b.depths.len() == 4,
            BackboneLayout::Hf => (1..=4).contains(&b.depths.len()),
        };
        if !stages_ok || b.hidden_sizes.len() != b.depths.len() {
            return bad(
                "backbone.hidden_sizes/depths",
                format!("{:?}/{:?}", b.hidden_sizes, b.depths),
                "four stages (timm), or one to four of equal length (transformers' ResNet)",
            );
        }
        if b.depths.contains(&0) || b.hidden_sizes.contains(&0) || b.embedding_size == 0 {
            return bad(
                "backbone.depths",
                format!("{:?}", b.depths),
                "positive sizes",
            );
        }
        if b.block == BlockKind::Bottleneck && b.hidden_sizes.iter().any(|h| !h.is_multiple_of(4)) {
            return bad(
                "backbone.hidden_sizes",
                format!("{:?}", b.hidden_sizes),
                "multiples of 4 for bottleneck blocks",
            );
        }
        if self.d_model == 0 || !self.d_model.is_multiple_of(2) {
            return bad(
                "d_model",
                self.d_model.to_string(),
                "a positive even number",
            );
        }
        for (f, h) in [
            ("encoder_attention_heads", self.encoder_attention_heads),
            ("decoder_attention_heads", self.decoder_attention_heads),
        ] {
            if h == 0 || !self.d_model.is_multiple_of(h) {
                return bad(f, h.to_string(), "a divisor of d_model");
            }
        }
        if self.num_queries == 0 || self.num_labels == 0 || self.decoder_layers == 0 {
            return bad(
                "num_queries/num_labels/decoder_layers",
                format!(
                    "{}/{}/{}",
                    self.num_queries, self.num_labels, self.decoder_layers
                ),
                "positive",
            );
        }
        if self.id2label.len() != self.num_labels {
            return bad(
                "id2label",
                format!("{} names", self.id2label.len()),
                &format!("{} names (num_labels)", self.num_labels),
            );
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return bad("dropout", self.dropout.to_string(), "in [0, 1)");
        }
        Ok(())
    }

    /// A freshly initialised model (DETR's init: Xavier attention, default linear, query
    /// embeddings N(0, 1), backbone Kaiming with zero-initialised residual branches).
    pub fn init(&self, device: &Device) -> Result<DetrModel> {
        self.validate()?;
        let d = self.d_model;
        let c = self.backbone.out_channels();
        Ok(DetrModel {
            backbone: self.backbone.init(true, device),
            input_projection: Conv2dConfig::new([c, d], [1, 1]).init(device),
            query_position_embeddings: Param::from_tensor(Tensor::random(
                [self.num_queries, d],
                Distribution::Normal(0.0, 1.0),
                device,
            )),
            encoder: (0..self.encoder_layers)
                .map(|_| {
                    EncoderLayer::new(
                        d,
                        self.encoder_attention_heads,
                        self.encoder_ffn_dim,
                        self.dropout,
                        device,
                    )
                })
                .collect(),
            decoder: (0..self.decoder_layers)
                .map(|_| {
                    DecoderLayer::new(
                        d,
                        self.decoder_attention_heads,
                        self.decoder_ffn_dim,
                        self.dropout,
                        device,
                    )
                })
                .collect(),
            decoder_layernorm: LayerNormConfig::new(d).init(device),
            class_labels_classifier: LinearConfig::new(d, self.num_labels + 1).init(device),
            bbox_predictor: vec![
                LinearConfig::new(d, d).init(device),
                LinearConfig::new(d, d).init(device),
                LinearConfig::new(d, 4).init(device),
            ],
            d_model: d,
            hf_aux_chain: self.auxiliary_loss,
        })
    }
}

fn resnet_or_default(depth: usize) -> BackboneConfig {
    BackboneConfig::resnet(depth, BackboneLayout::Hf).unwrap_or(BackboneConfig {
        block: BlockKind::Basic,
        embedding_size: 64,
        hidden_sizes: vec![64, 128, 256, 512],
        depths: vec![2, 2, 2, 2],
        downsample_in_first_stage: false,
        downsample_in_bottleneck: false,
        layout: BackboneLayout::Hf,
    })
}

/// The pixel mask of a batch: `[B, H, W]` row-major, true = real pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct PixelMask {
    /// Batch size.
    pub batch: usize,
    /// Height in pixels.
    pub height: usize,
    /// Width in pixels.
    pub width: usize,
    /// `batch·height·width` flags.
    pub data: Vec<bool>,
}

/// Class logits and boxes of one set of predictions.
#[derive(Debug, Clone)]
pub struct Predictions {
    /// `[B, Q, num_labels + 1]`, the last class is "no object".
    pub logits: Tensor<3>,
    /// `[B, Q, 4]`, `(cx, cy, w, h)` in `[0, 1]` of the unpadded image.
    pub boxes: Tensor<3>,
}

/// The output of [`DetrModel::forward`].
#[derive(Debug, Clone)]
pub struct DetrOutput {
    /// The final decoder layer's predictions.
    pub last: Predictions,
    /// Predictions of decoder layers `0 … L−2` (empty unless asked for).
    pub aux: Vec<Predictions>,
    /// The encoder's output `[B, h·w, d]`, row-major over the feature grid (what training's
    /// dense auxiliary head reads).
    pub memory: Tensor<3>,
    /// The feature grid `[h, w]` (stride 32).
    pub grid: [usize; 2],
}

/// What the encoder hands the decoder.
#[derive(Debug, Clone)]
pub struct Encoded {
    /// Encoder output `[B, h·w, d]`, row-major over the feature grid.
    pub memory: Tensor<3>,
    /// Sine positions `[B, h·w, d]`.
    pub pos: Tensor<3>,
    /// Padding tokens `[B, h·w]` (true = padding), `None` when there are none.
    pub pad: Option<Tensor<2, Bool>>,
    /// Feature grid `[h, w]` (stride 32).
    pub grid: [usize; 2],
}

impl Encoded {
    /// The same memory repeated `n` times along the batch (`[n·B, …]`, copy-major), for
    /// decoding several query groups at once.
    #[must_use]
    pub fn repeat(&self, n: usize) -> Self {
        Self {
            memory: self.memory.clone().repeat_dim(0, n),
            pos: self.pos.clone().repeat_dim(0, n),
            pad: self.pad.clone().map(|p| p.repeat_dim(0, n)),
            grid: self.grid,
        }
    }
}

/// A DETR (module tree mirrors HF's `DetrForObjectDetection`).
#[derive(Module, Debug)]
pub struct DetrModel {
    /// The CNN.
    pub backbone: ResNet,
    /// 1×1 conv from the backbone's channels to `d_model`.
    pub input_projection: Conv2d,
    /// Learned query positions `[Q, d]`.
    pub query_position_embeddings: Param<Tensor<2>>,
    /// Encoder layers.
    pub encoder: Vec<EncoderLayer>,
    /// Decoder layers.
    pub decoder: Vec<DecoderLayer>,
    /// LayerNorm on the decoder output (and on each layer's, for auxiliary losses).
    pub decoder_layernorm: LayerNorm,
    /// `d → num_labels + 1`.
    pub class_labels_classifier: Linear,
    /// Box MLP `d → d → d → 4`.
    pub bbox_predictor: Vec<Linear>,
    /// Transformer width.
    pub d_model: usize,
    /// HF's chained decoder LayerNorm (see [`DetrConfig::auxiliary_loss`]).
    pub hf_aux_chain: bool,
}

impl DetrModel {
    /// Run the heads on decoder states `[B, Q, d]`.
    fn heads(&self, h: Tensor<3>) -> Predictions {
        let logits = self.class_labels_classifier.forward(h.clone());
        let n = self.bbox_predictor.len();
        let mut b = h;
        for (i, l) in self.bbox_predictor.iter().enumerate() {
            b = l.forward(b);
            if i + 1 < n {
                b = relu(b);
            }
        }
        Predictions {
            logits,
            boxes: sigmoid(b),
        }
    }

    /// Forward pass. `pixel_values` `[B, 3, H, W]`; `mask` `None` means every pixel is real.
    /// With `aux`, also the predictions of every decoder layer but the last.
    pub fn forward(
        &self,
        pixel_values: Tensor<4>,
        mask: Option<&PixelMask>,
        aux: bool,
    ) -> Result<DetrOutput> {
        let enc = self.encode(pixel_values, mask)?;
        Ok(self.forward_encoded(enc, aux))
    }

    /// The decoder and heads on the encoder's memory (the rest of [`Self::forward`]).
    #[must_use]
    pub fn forward_encoded(&self, enc: Encoded, aux: bool) -> DetrOutput {
        let [b, _, _] = enc.memory.dims();
        let q = self.query_position_embeddings.val();
        let query_pos: Tensor<3> = q.unsqueeze::<3>().repeat_dim(0, b);
        let (last, aux_out) = self.decode(&enc, query_pos, aux);
        DetrOutput {
            last,
            aux: aux_out,
            memory: enc.memory,
            grid: enc.grid,
        }
    }

    /// Backbone, projection and encoder: the memory the decoder reads.
    pub fn encode(&self, pixel_values: Tensor<4>, mask: Option<&PixelMask>) -> Result<Encoded> {
        let [b, _, hh, ww] = pixel_values.dims();
        if let Some(m) = mask
            && (m.batch != b || m.height != hh || m.width != ww || m.data.len() != b * hh * ww)
        {
            return Err(Error::Invalid {
                what: "pixel_mask".into(),
                value: format!("[{}, {}, {}]", m.batch, m.height, m.width),
                expected: format!("[{b}, {hh}, {ww}] like pixel_values"),
            });
        }
        let feat = self.backbone.forward(pixel_values);
        let src = self.input_projection.forward(feat);
        let [_, d, h, w] = src.dims();
        let src = src.reshape([b, d, h * w]).swap_dims(1, 2);
        Ok(self.encode_tokens(src, [h, w], [hh, ww], mask))
    }

    /// The encoder on the projected backbone tokens `src` `[B, h·w, d]` of the grid `[h, w]`
    /// (row-major), for `pixel_values` of `[hh, ww]` with `mask` (checked by the caller).
    #[must_use]
    pub fn encode_tokens(
        &self,
        src: Tensor<3>,
        [h, w]: [usize; 2],
        [hh, ww]: [usize; 2],
        mask: Option<&PixelMask>,
    ) -> Encoded {
        let device = src.device();
        let [b, s, d] = src.dims();
        // Feature-level mask and positions, on the host.
        let mut pos = Vec::with_capacity(b * s * d);
        let mut pad = Vec::with_capacity(b * s);
        let mut any_pad = false;
        let full = vec![true; s];
        let mut cached_full: Option<Vec<f32>> = None;
        for i in 0..b {
            let fm = match mask {
                Some(m) => {
                    position::downsample_mask(&m.data[i * hh * ww..(i + 1) * hh * ww], hh, ww, h, w)
                }
                None => full.clone(),
            };
            if fm.iter().all(|&x| x) {
                let e = cached_full.get_or_insert_with(|| position::sine_embedding(&full, h, w, d));
                pos.extend_from_slice(e);
            } else {
                pos.extend(position::sine_embedding(&fm, h, w, d));
            }
            any_pad |= fm.iter().any(|&x| !x);
            pad.extend(fm.iter().map(|&x| !x));
        }
        let pos: Tensor<3> = Tensor::from_data(TensorData::new(pos, [b, s, d]), &device);
        let pad: Option<Tensor<2, Bool>> =
            any_pad.then(|| Tensor::from_data(TensorData::new(pad, [b, s]), &device));
        let mut x = src;
        for l in &self.encoder {
            x = l.forward(x, &pos, pad.as_ref());
        }
        Encoded {
            memory: x,
            pos,
            pad,
            grid: [h, w],
        }
    }

    /// The decoder on queries at `query_pos` `[B, Q, d]` (input zeros) reading `enc`: the
    /// last layer's predictions and, with `aux`, every earlier layer's.
    pub fn decode(
        &self,
        enc: &Encoded,
        query_pos: Tensor<3>,
        aux: bool,
    ) -> (Predictions, Vec<Predictions>) {
        let t = Tensor::zeros(query_pos.dims(), &query_pos.device());
        self.decode_from(enc, t, query_pos, None, aux)
    }

    /// The decoder from input `t` `[B, Q, d]` (DETR's queries start at zeros; training's
    /// denoising queries, [`crate::denoise`], do not), the queries of `self_pad` `[B, Q]`
    /// (true = hidden) hidden from self-attention.
    pub fn decode_from(
        &self,
        enc: &Encoded,
        mut t: Tensor<3>,
        query_pos: Tensor<3>,
        self_pad: Option<&Tensor<2, Bool>>,
        aux: bool,
    ) -> (Predictions, Vec<Predictions>) {
        let mut aux_out = Vec::new();
        let nl = self.decoder.len();
        for (i, l) in self.decoder.iter().enumerate() {
            t = l.forward(
                t,
                &query_pos,
                &enc.memory,
                &enc.pos,
                enc.pad.as_ref(),
                self_pad,
            );
            if self.hf_aux_chain {
                t = self.decoder_layernorm.forward(t);
                if aux && i + 1 < nl {
                    aux_out.push(self.heads(t.clone()));
                }
            } else if aux && i + 1 < nl {
                aux_out.push(self.heads(self.decoder_layernorm.forward(t.clone())));
            }
        }
        (self.heads(self.decoder_layernorm.forward(t)), aux_out)
    }
}
