//! The eight predictors: {LSTM, BiLSTM, TCN, Transformer} encoder × {MLP, KAN} head.
//!
//! Every model maps a window of standardised features `[batch, W, 6]` to all horizons at once,
//! `[batch, H, 3]` (standardised targets, see [`crate::data`]). The encoder turns the window
//! into one feature vector `[batch, F]`:
//! - LSTM (`F = hidden`): the last hidden state;
//! - BiLSTM (`F = 2·hidden`): the final forward and reverse hidden states, concatenated
//!   (the paper's §3.4.3 encoder);
//! - TCN (Bai, Kolter & Koltun 2018, `F = hidden`): residual blocks of two dilated causal
//!   convolutions (kernel `k`, dilation `2^l`, left padding `(k−1)·2^l`) with ReLU and a
//!   1×1 convolution on the skip path when widths differ; levels are added until the
//!   receptive field `1 + 2(k−1)(2^L − 1)` covers `W`; the last time step is the feature
//!   (weight normalisation and dropout are left out);
//! - Transformer (`F = hidden`): linear embedding, sinusoidal positional encoding, pre-norm
//!   encoder layers (multi-head self-attention + GELU feed-forward of width `2·hidden`), the
//!   last token is the feature.
//!
//! Heads see `LayerNorm(F)` (which keeps a KAN's inputs inside its grid) and output `3H`:
//! - MLP: `Linear(F → m) → GELU → Linear(m → 3H)`;
//! - KAN: `KAN([F, kan_hidden, 3H])` ([`crate::kan`]).
//!
//! Optionally (`linear_skip`) a linear map of the whole window is added to the output, and
//! (`ridge_residual`, name suffix `+ridge`) the network learns the residual of ridge regression.
//!
//! The MLP width `m` defaults to the value that makes both heads' parameter counts equal as
//! nearly as an integer width allows ([`ModelConfig::matched_mlp_hidden`]); encoders are
//! identical across heads, so whole models are matched too.

use burn::config::Config;
use burn::module::Module;
use burn::nn::conv::Conv1dConfig;
use burn::nn::transformer::{
    TransformerEncoder, TransformerEncoderConfig, TransformerEncoderInput,
};
use burn::nn::{
    BiLstm, BiLstmConfig, LayerNorm, LayerNormConfig, Linear, LinearConfig, Lstm, LstmConfig,
    PaddingConfig1d, PositionalEncoding, PositionalEncodingConfig,
};
use burn::tensor::{Device, Tensor};

use crate::error::{Error, Result};
use crate::fused;
use crate::kan::{Kan, KanConfig};
pub use crate::tcn::{Tcn, TemporalBlock};
use crate::{tcn, transformer};

/// Sequence encoder family.
#[derive(Config, Debug, Copy, PartialEq, Eq, Hash)]
pub enum EncoderKind {
    /// Unidirectional LSTM.
    Lstm,
    /// Bidirectional LSTM.
    BiLstm,
    /// Temporal convolutional network.
    Tcn,
    /// Transformer encoder.
    Transformer,
}

/// Output head family.
#[derive(Config, Debug, Copy, PartialEq, Eq, Hash)]
pub enum HeadKind {
    /// Two-layer perceptron.
    Mlp,
    /// Two-layer Kolmogorov–Arnold network.
    Kan,
}

impl EncoderKind {
    /// All four, in table order.
    pub const ALL: [Self; 4] = [Self::Lstm, Self::BiLstm, Self::Tcn, Self::Transformer];

    /// Lower-case name.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Lstm => "lstm",
            Self::BiLstm => "bilstm",
            Self::Tcn => "tcn",
            Self::Transformer => "transformer",
        }
    }
}

impl HeadKind {
    /// Both, in table order.
    pub const ALL: [Self; 2] = [Self::Mlp, Self::Kan];

    /// Lower-case name.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Mlp => "mlp",
            Self::Kan => "kan",
        }
    }
}

/// Configuration of a [`Predictor`].
#[derive(Config, Debug, PartialEq)]
pub struct ModelConfig {
    /// Encoder family.
    pub encoder: EncoderKind,
    /// Head family.
    pub head: HeadKind,
    /// Window length `W`, samples (default 10).
    #[config(default = 10)]
    pub window: usize,
    /// Horizons `H` (default 10).
    #[config(default = 10)]
    pub horizon: usize,
    /// Input features per step (default 6, see [`crate::data`]).
    #[config(default = 6)]
    pub d_input: usize,
    /// Encoder width: LSTM hidden size per direction, TCN channels, transformer `d_model`
    /// (default 64).
    #[config(default = 64)]
    pub hidden: usize,
    /// TCN kernel size (default 3).
    #[config(default = 3)]
    pub tcn_kernel: usize,
    /// Transformer layers (default 2).
    #[config(default = 2)]
    pub transformer_layers: usize,
    /// Attention heads (default 4; must divide `hidden`).
    #[config(default = 4)]
    pub n_heads: usize,
    /// KAN hidden width (default 8).
    #[config(default = 8)]
    pub kan_hidden: usize,
    /// KAN grid intervals (default 5).
    #[config(default = 5)]
    pub kan_grid: usize,
    /// KAN spline order (default 3).
    #[config(default = 3)]
    pub kan_order: usize,
    /// MLP hidden width; `None` = matched to the KAN head's parameter count.
    #[config(default = "None")]
    pub mlp_hidden: Option<usize>,
    /// Add a linear map of the whole window to the output, `ŷ = head(enc(x)) + A·vec(x) + b`
    /// (LSTNet's autoregressive component, Lai et al. 2018; default false = paper-faithful).
    /// Same for both heads, so head matching is unaffected.
    #[config(default = false)]
    pub linear_skip: bool,
    /// Learn the residual of ridge regression instead of the whole target (name suffix
    /// `+ridge`, see [`crate::train`]; default false).
    #[config(default = false)]
    pub ridge_residual: bool,
}

impl ModelConfig {
    /// `"{encoder}-{head}"`, e.g. `"bilstm-kan"`, with `"+skip"` appended when
    /// `linear_skip` is on and `"+ridge"` for a ridge-residual model.
    #[must_use]
    pub fn name(&self) -> String {
        let skip = if self.linear_skip { "+skip" } else { "" };
        let ridge = if self.ridge_residual { "+ridge" } else { "" };
        format!("{}-{}{skip}{ridge}", self.encoder.name(), self.head.name())
    }

    /// Parse a `"{encoder}-{head}[+skip][+ridge]"` name (default sizes).
    pub fn from_name(name: &str) -> Result<Self> {
        let (name, ridge) = match name.strip_suffix("+ridge") {
            Some(b) => (b, true),
            None => (name, false),
        };
        let (base, skip) = match name.strip_suffix("+skip") {
            Some(b) => (b, true),
            None => (name, false),
        };
        let (e, h) = base.split_once('-').unwrap_or((base, ""));
        let encoder = EncoderKind::ALL.into_iter().find(|k| k.name() == e);
        let head = HeadKind::ALL.into_iter().find(|k| k.name() == h);
        match (encoder, head) {
            (Some(e), Some(h)) => Ok(Self::new(e, h)
                .with_linear_skip(skip)
                .with_ridge_residual(ridge)),
            _ => Err(Error::InvalidConfig {
                field: "model",
                value: name.to_owned(),
                expected: "{lstm,bilstm,tcn,transformer}-{mlp,kan}[+skip][+ridge]",
            }),
        }
    }

    /// Copy with window, horizon and input width taken from the data options.
    #[must_use]
    pub fn for_data(&self, data: &crate::data::DataConfig) -> Self {
        self.clone()
            .with_window(data.window)
            .with_horizon(data.horizon)
            .with_d_input(data.d_input())
    }

    /// All eight models with default sizes.
    #[must_use]
    pub fn all() -> Vec<Self> {
        EncoderKind::ALL
            .into_iter()
            .flat_map(|e| HeadKind::ALL.into_iter().map(move |h| Self::new(e, h)))
            .collect()
    }

    /// Range checks.
    pub fn validate(&self) -> Result<()> {
        let bad = |field, value: usize, expected| {
            Err(Error::InvalidConfig {
                field,
                value: value.to_string(),
                expected,
            })
        };
        if self.window == 0 || self.horizon == 0 || self.d_input == 0 || self.hidden == 0 {
            return bad("window/horizon/d_input/hidden", 0, ">= 1");
        }
        if self.encoder == EncoderKind::Transformer
            && (self.n_heads == 0 || !self.hidden.is_multiple_of(self.n_heads))
        {
            return bad("n_heads", self.n_heads, "a divisor of hidden");
        }
        if self.tcn_kernel < 2 {
            return bad("tcn_kernel", self.tcn_kernel, ">= 2");
        }
        if self.kan_hidden == 0 || self.kan_grid == 0 {
            return bad("kan_hidden/kan_grid", 0, ">= 1");
        }
        Ok(())
    }

    /// Encoder output width `F`.
    #[must_use]
    pub fn d_feature(&self) -> usize {
        match self.encoder {
            EncoderKind::BiLstm => 2 * self.hidden,
            _ => self.hidden,
        }
    }

    fn d_out(&self) -> usize {
        3 * self.horizon
    }

    fn kan_config(&self) -> KanConfig {
        KanConfig::new(vec![self.d_feature(), self.kan_hidden, self.d_out()])
            .with_grid_size(self.kan_grid)
            .with_spline_order(self.kan_order)
    }

    /// Trainable parameters of the KAN head (LayerNorm included).
    #[must_use]
    pub fn kan_head_params(&self) -> usize {
        2 * self.d_feature() + self.kan_config().num_params()
    }

    /// MLP width whose head has the KAN head's parameter count, rounded to the nearest.
    #[must_use]
    pub fn matched_mlp_hidden(&self) -> usize {
        let (f, o) = (self.d_feature() as f64, self.d_out() as f64);
        let p = self.kan_head_params() as f64 - 2.0 * f - o;
        ((p / (f + 1.0 + o)).round() as usize).max(1)
    }

    /// MLP width actually used.
    #[must_use]
    pub fn mlp_width(&self) -> usize {
        self.mlp_hidden.unwrap_or_else(|| self.matched_mlp_hidden())
    }

    /// TCN levels: the fewest with receptive field `1 + 2(k−1)(2^L − 1) ≥ W`.
    #[must_use]
    pub fn tcn_levels(&self) -> usize {
        let mut l = 1;
        while 1 + 2 * (self.tcn_kernel - 1) * ((1 << l) - 1) < self.window && l < 16 {
            l += 1;
        }
        l
    }

    /// Build the model on `device`.
    pub fn init(&self, device: &Device) -> Result<Predictor> {
        self.validate()?;
        let h = self.hidden;
        let encoder = match self.encoder {
            EncoderKind::Lstm => Encoder::Lstm(LstmConfig::new(self.d_input, h, true).init(device)),
            EncoderKind::BiLstm => {
                Encoder::BiLstm(BiLstmConfig::new(self.d_input, h, true).init(device))
            }
            EncoderKind::Tcn => {
                let k = self.tcn_kernel;
                let blocks = (0..self.tcn_levels())
                    .map(|l| {
                        let d = 1 << l;
                        let c_in = if l == 0 { self.d_input } else { h };
                        let conv = |ci| {
                            Conv1dConfig::new(ci, h, k)
                                .with_dilation(d)
                                .with_padding(PaddingConfig1d::Explicit((k - 1) * d, 0))
                                .init(device)
                        };
                        TemporalBlock {
                            conv1: conv(c_in),
                            conv2: conv(h),
                            skip: (c_in != h).then(|| Conv1dConfig::new(c_in, h, 1).init(device)),
                        }
                    })
                    .collect();
                Encoder::Tcn(Tcn { blocks })
            }
            EncoderKind::Transformer => Encoder::Transformer(TransformerEnc {
                embed: LinearConfig::new(self.d_input, h).init(device),
                pos: PositionalEncodingConfig::new(h)
                    .with_max_sequence_size(self.window.max(16))
                    .init(device),
                encoder: TransformerEncoderConfig::new(
                    h,
                    2 * h,
                    self.n_heads,
                    self.transformer_layers,
                )
                .with_dropout(0.0)
                .with_norm_first(true)
                .init(device),
            }),
        };
        let f = self.d_feature();
        let norm = LayerNormConfig::new(f).init(device);
        let head = match self.head {
            HeadKind::Mlp => {
                let m = self.mlp_width();
                Head::Mlp(MlpHead {
                    norm,
                    l1: LinearConfig::new(f, m).init(device),
                    l2: LinearConfig::new(m, self.d_out()).init(device),
                })
            }
            HeadKind::Kan => Head::Kan(KanHead {
                norm,
                kan: self.kan_config().init(device),
            }),
        };
        let skip = self
            .linear_skip
            .then(|| LinearConfig::new(self.window * self.d_input, self.d_out()).init(device));
        Ok(Predictor {
            encoder,
            head,
            skip,
            horizon: self.horizon,
        })
    }
}

/// Transformer encoder with embedding and positional encoding.
#[derive(Module, Debug)]
pub struct TransformerEnc {
    /// Input embedding `d_input → hidden`.
    pub embed: Linear,
    /// Sinusoidal positional encoding.
    pub pos: PositionalEncoding,
    /// Encoder layers.
    pub encoder: TransformerEncoder,
}

/// The encoder of a [`Predictor`].
#[derive(Module, Debug)]
#[allow(clippy::large_enum_variant)] // one per model, never in collections
pub enum Encoder {
    /// LSTM.
    Lstm(Lstm),
    /// BiLSTM.
    BiLstm(BiLstm),
    /// TCN.
    Tcn(Tcn),
    /// Transformer.
    Transformer(TransformerEnc),
}

impl Encoder {
    /// `[batch, W, d_input] → [batch, F]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<2> {
        let [b, w, _] = x.dims();
        match self {
            // the fused pass (crate::fused) on burn's own parameters, when they allow it
            Self::Lstm(l) if fused::fusable(l) => fused::final_hidden(&[l], &[l.reverse], x),
            Self::Lstm(l) => l.forward(x, None).1.hidden,
            Self::BiLstm(l) if fused::fusable(&l.forward) && fused::fusable(&l.reverse) => {
                fused::final_hidden(&[&l.forward, &l.reverse], &[false, true], x)
            }
            Self::BiLstm(l) => {
                let hid = l.forward(x, None).1.hidden; // [2, b, h]
                let h = hid.dims()[2];
                hid.swap_dims(0, 1).reshape([b, 2 * h])
            }
            // each causal convolution as one product (see crate::tcn)
            Self::Tcn(t) if tcn::fusable(t) => tcn::last_step(t, x),
            Self::Tcn(t) => {
                let mut y = x.swap_dims(1, 2);
                for blk in &t.blocks {
                    y = blk.forward(y);
                }
                let c = y.dims()[1];
                y.narrow(2, w - 1, 1).reshape([b, c])
            }
            Self::Transformer(t) => {
                // the embedding on the [B·W, d] matrix: one product (see crate::transformer)
                let d = x.dims()[2];
                let c = t.encoder.d_model;
                let e = t.embed.forward(x.reshape([b * w, d])).reshape([b, w, c]);
                let e = t.pos.forward(e);
                if transformer::fusable(&t.encoder) {
                    return transformer::last_token(&t.encoder, e);
                }
                let y = t.encoder.forward(TransformerEncoderInput::new(e));
                y.narrow(1, w - 1, 1).reshape([b, c])
            }
        }
    }
}

/// MLP head.
#[derive(Module, Debug)]
pub struct MlpHead {
    /// Input normalisation.
    pub norm: LayerNorm,
    /// Hidden layer.
    pub l1: Linear,
    /// Output layer.
    pub l2: Linear,
}

/// KAN head.
#[derive(Module, Debug)]
pub struct KanHead {
    /// Input normalisation (keeps inputs inside the spline grid).
    pub norm: LayerNorm,
    /// Two KAN layers.
    pub kan: Kan,
}

/// The head of a [`Predictor`].
#[derive(Module, Debug)]
#[allow(clippy::large_enum_variant)] // one per model, never in collections
pub enum Head {
    /// MLP.
    Mlp(MlpHead),
    /// KAN.
    Kan(KanHead),
}

/// Encoder + head.
#[derive(Module, Debug)]
pub struct Predictor {
    /// Sequence encoder.
    pub encoder: Encoder,
    /// Output head.
    pub head: Head,
    /// Optional linear skip from the flattened window.
    pub skip: Option<Linear>,
    /// Horizons `H`.
    pub horizon: usize,
}

impl Predictor {
    /// `[batch, W, d_input] → [batch, H, 3]` (standardised targets).
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [b, w, d] = x.dims();
        let lin = self
            .skip
            .as_ref()
            .map(|s| s.forward(x.clone().reshape([b, w * d])));
        let f = self.encoder.forward(x);
        let y = match &self.head {
            Head::Mlp(m) => {
                m.l2.forward(crate::flex_ops::gelu::gelu(m.l1.forward(m.norm.forward(f))))
            }
            Head::Kan(k) => k.kan.forward(k.norm.forward(f)),
        };
        let y = match lin {
            Some(l) => y + l,
            None => y,
        };
        y.reshape([b, self.horizon, 3])
    }

    /// KAN regularisation (`None` for MLP heads), `[1]`.
    pub fn regularization_loss(&self, lambda_act: f64, lambda_ent: f64) -> Option<Tensor<1>> {
        match &self.head {
            Head::Kan(k) if lambda_act > 0.0 || lambda_ent > 0.0 => {
                k.kan.regularization_loss(lambda_act, lambda_ent)
            }
            _ => None,
        }
    }

    /// KAN grid update on the head inputs of `x` (`[batch, W, d_input]`); MLP heads are
    /// returned unchanged.
    pub fn update_grid(self, x: Tensor<3>, margin: f64) -> Result<Self> {
        match self.head {
            Head::Kan(k) => {
                let z = k.norm.forward(self.encoder.forward(x));
                let kan = k.kan.update_grid(z, margin)?;
                Ok(Self {
                    head: Head::Kan(KanHead { norm: k.norm, kan }),
                    encoder: self.encoder,
                    skip: self.skip,
                    horizon: self.horizon,
                })
            }
            Head::Mlp(_) => Ok(self),
        }
    }

    /// Trainable parameters (the KAN knot grids are excluded).
    #[must_use]
    pub fn trainable_params(&self) -> usize {
        let grids: usize = match &self.head {
            Head::Kan(k) => k
                .kan
                .layers
                .iter()
                .map(|l| l.grid.dims().iter().product::<usize>())
                .sum(),
            Head::Mlp(_) => 0,
        };
        self.num_params() - grids
    }

    /// Trainable parameters of the head alone.
    #[must_use]
    pub fn head_params(&self) -> usize {
        match &self.head {
            Head::Kan(k) => {
                k.norm.num_params()
                    + k.kan
                        .layers
                        .iter()
                        .map(|l| l.num_params() - l.grid.dims().iter().product::<usize>())
                        .sum::<usize>()
            }
            Head::Mlp(m) => m.num_params(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    #[test]
    fn all_eight_models_map_windows_to_horizons() {
        let device = Device::default();
        let x = Tensor::<3>::random([2, 10, 6], Distribution::Normal(0.0, 1.0), &device);
        for cfg in ModelConfig::all() {
            let cfg = cfg.with_hidden(16);
            let m = cfg.init(&device).unwrap();
            let y = m.forward(x.clone());
            assert_eq!(y.dims(), [2, 10, 3], "{}", cfg.name());
            assert!(m.trainable_params() > 0);
            assert_eq!(ModelConfig::from_name(&cfg.name()).unwrap().head, cfg.head);
            let skip = cfg.clone().with_linear_skip(true).init(&device).unwrap();
            assert_eq!(skip.forward(x.clone()).dims(), [2, 10, 3]);
            assert_eq!(skip.trainable_params(), m.trainable_params() + 60 * 30 + 30);
            let parsed = ModelConfig::from_name(&format!("{}+skip", cfg.name())).unwrap();
            assert!(parsed.linear_skip && parsed.name().ends_with("+skip"));
        }
    }

    #[test]
    fn heads_are_parameter_matched() {
        let device = Device::default();
        for enc in EncoderKind::ALL {
            let kan = ModelConfig::new(enc, HeadKind::Kan).init(&device).unwrap();
            let mlp = ModelConfig::new(enc, HeadKind::Mlp).init(&device).unwrap();
            let cfg = ModelConfig::new(enc, HeadKind::Kan);
            assert_eq!(kan.head_params(), cfg.kan_head_params());
            let (a, b) = (kan.head_params() as f64, mlp.head_params() as f64);
            let step = (cfg.d_feature() + 1 + 30) as f64;
            assert!(
                (a - b).abs() <= step / 2.0 + 1.0,
                "{enc:?}: kan {a} mlp {b}"
            );
        }
    }

    #[test]
    fn tcn_is_causal() {
        let device = Device::default();
        let m = ModelConfig::new(EncoderKind::Tcn, HeadKind::Mlp)
            .with_hidden(8)
            .init(&device)
            .unwrap();
        let Encoder::Tcn(t) = &m.encoder else {
            panic!("not a tcn")
        };
        let x = Tensor::<3>::random([1, 6, 10], Distribution::Normal(0.0, 1.0), &device);
        let y1 = t.blocks[0].forward(x.clone());
        // Changing the last input step must not change earlier outputs.
        let x2 = x.clone().slice_assign(
            [0..1, 0..6, 9..10],
            Tensor::<3>::ones([1, 6, 1], &device) * 5.0,
        );
        let y2 = t.blocks[0].forward(x2);
        let d = (y1.narrow(2, 0, 9) - y2.narrow(2, 0, 9)).abs().max();
        let d = crate::kan::to_f64(d.into_data()).unwrap()[0];
        assert!(d < 1e-7, "{d}");
    }
}
