//! DETR's transformer (Carion et al., ECCV 2020, §3.2): post-norm encoder and decoder layers,
//! positions added to queries and keys only, never to values.
//!
//! Encoder layer, `x` `[B, S, d]`, spatial positions `p` `[B, S, d]`:
//! `x = LN(x + MHA(q = x + p, k = x + p, v = x))`, `x = LN(x + W₂ relu(W₁ x))`.
//! Decoder layer, queries `t` `[B, Q, d]`, query positions `q` `[B, Q, d]`, memory `m`:
//! `t = LN(t + MHA(t + q, t + q, t))`, `t = LN(t + MHA(t + q, m + p, m))`, then the FFN as
//! above. Attention is burn's [`MultiHeadAttention`] (`softmax(QKᵀ/√d_k)V`, padded keys
//! masked); its `query/key/value/output` are HF's `q_proj/k_proj/v_proj/out_proj`.

use burn::module::Module;
use burn::nn::attention::{MhaInput, MultiHeadAttention, MultiHeadAttentionConfig};
use burn::nn::{Dropout, DropoutConfig, LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::tensor::activation::relu;
use burn::tensor::{Bool, Device, Tensor};

/// Position-wise feed-forward block `W₂ relu(W₁ x)` (HF `fc1`, `fc2`).
#[derive(Module, Debug)]
pub struct Ffn {
    /// `d → d_ffn`.
    pub fc1: Linear,
    /// `d_ffn → d`.
    pub fc2: Linear,
    /// Dropout after the activation and after `fc2` (HF `activation_dropout`, `dropout`).
    pub dropout: Dropout,
}

impl Ffn {
    fn new(d: usize, d_ffn: usize, dropout: f64, device: &Device) -> Self {
        Self {
            fc1: LinearConfig::new(d, d_ffn).init(device),
            fc2: LinearConfig::new(d_ffn, d).init(device),
            dropout: DropoutConfig::new(dropout).init(),
        }
    }

    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        self.dropout
            .forward(self.fc2.forward(relu(self.fc1.forward(x))))
    }
}

fn mha(d: usize, heads: usize, device: &Device) -> MultiHeadAttention {
    MultiHeadAttentionConfig::new(d, heads)
        .with_dropout(0.0)
        .with_initializer(burn::nn::Initializer::XavierUniform { gain: 1.0 })
        .init(device)
}

fn attend(
    attn: &MultiHeadAttention,
    q: Tensor<3>,
    k: Tensor<3>,
    v: Tensor<3>,
    pad: Option<&Tensor<2, Bool>>,
) -> Tensor<3> {
    let mut input = MhaInput::new(q, k, v);
    if let Some(m) = pad {
        input = input.mask_pad(m.clone());
    }
    attn.forward(input).context
}

/// One post-norm encoder layer.
#[derive(Module, Debug)]
pub struct EncoderLayer {
    /// Self-attention.
    pub self_attn: MultiHeadAttention,
    /// LayerNorm after self-attention.
    pub self_attn_layer_norm: LayerNorm,
    /// Feed-forward block.
    pub ffn: Ffn,
    /// LayerNorm after the FFN.
    pub final_layer_norm: LayerNorm,
    /// Dropout on the attention output.
    pub dropout: Dropout,
}

impl EncoderLayer {
    /// A fresh layer.
    #[must_use]
    pub fn new(d: usize, heads: usize, d_ffn: usize, dropout: f64, device: &Device) -> Self {
        Self {
            self_attn: mha(d, heads, device),
            self_attn_layer_norm: LayerNormConfig::new(d).init(device),
            ffn: Ffn::new(d, d_ffn, dropout, device),
            final_layer_norm: LayerNormConfig::new(d).init(device),
            dropout: DropoutConfig::new(dropout).init(),
        }
    }

    /// `x, pos: [B, S, d]`, `pad: [B, S]` (true = padding) `→ [B, S, d]`.
    #[must_use]
    pub fn forward(
        &self,
        x: Tensor<3>,
        pos: &Tensor<3>,
        pad: Option<&Tensor<2, Bool>>,
    ) -> Tensor<3> {
        let qk = x.clone() + pos.clone();
        let a = attend(&self.self_attn, qk.clone(), qk, x.clone(), pad);
        let x = self
            .self_attn_layer_norm
            .forward(x + self.dropout.forward(a));
        let f = self.ffn.forward(x.clone());
        self.final_layer_norm.forward(x + f)
    }
}

/// One post-norm decoder layer.
#[derive(Module, Debug)]
pub struct DecoderLayer {
    /// Self-attention among the queries.
    pub self_attn: MultiHeadAttention,
    /// LayerNorm after self-attention.
    pub self_attn_layer_norm: LayerNorm,
    /// Cross-attention to the encoder memory.
    pub encoder_attn: MultiHeadAttention,
    /// LayerNorm after cross-attention.
    pub encoder_attn_layer_norm: LayerNorm,
    /// Feed-forward block.
    pub ffn: Ffn,
    /// LayerNorm after the FFN.
    pub final_layer_norm: LayerNorm,
    /// Dropout on the attention outputs.
    pub dropout: Dropout,
}

impl DecoderLayer {
    /// A fresh layer.
    #[must_use]
    pub fn new(d: usize, heads: usize, d_ffn: usize, dropout: f64, device: &Device) -> Self {
        Self {
            self_attn: mha(d, heads, device),
            self_attn_layer_norm: LayerNormConfig::new(d).init(device),
            encoder_attn: mha(d, heads, device),
            encoder_attn_layer_norm: LayerNormConfig::new(d).init(device),
            ffn: Ffn::new(d, d_ffn, dropout, device),
            final_layer_norm: LayerNormConfig::new(d).init(device),
            dropout: DropoutConfig::new(dropout).init(),
        }
    }

    /// `t, query_pos: [B, Q, d]`, `memory, pos: [B, S, d]`, `pad: [B, S]`, `self_pad: [B, Q]`
    /// (queries hidden from self-attention; true = hidden) `→ [B, Q, d]`.
    #[must_use]
    pub fn forward(
        &self,
        t: Tensor<3>,
        query_pos: &Tensor<3>,
        memory: &Tensor<3>,
        pos: &Tensor<3>,
        pad: Option<&Tensor<2, Bool>>,
        self_pad: Option<&Tensor<2, Bool>>,
    ) -> Tensor<3> {
        let qk = t.clone() + query_pos.clone();
        let a = attend(&self.self_attn, qk.clone(), qk, t.clone(), self_pad);
        let t = self
            .self_attn_layer_norm
            .forward(t + self.dropout.forward(a));
        let a = attend(
            &self.encoder_attn,
            t.clone() + query_pos.clone(),
            memory.clone() + pos.clone(),
            memory.clone(),
            pad,
        );
        let t = self
            .encoder_attn_layer_norm
            .forward(t + self.dropout.forward(a));
        let f = self.ffn.forward(t.clone());
        self.final_layer_norm.forward(t + f)
    }
}
