//! The transformer encoder's pass over burn's own `TransformerEncoder` parameters, for the
//! feature the predictors read: the last token's output. Same weights, same arithmetic as
//! `TransformerEncoder::forward` (so checkpoints and [`crate::host`] are unchanged), in a
//! form that trains several times faster on the CPU.
//!
//! Per layer, with burn's pre-norm order (`norm_2` before attention, `norm_1` before the
//! feed-forward; post-norm applies them after the residual sums instead):
//!
//! ```text
//! x ← x + W_o · MHA(W_q n, W_k n, W_v n),  n = LN_2(x)
//! x ← x + FFN(LN_1(x)),                    FFN = W_2 · GELU(W_1 · + b_1) + b_2
//! MHA(Q, K, V) = concat_h softmax(Q_h K_hᵀ / √d_k) V_h
//! ```
//!
//! What differs from burn's forward:
//! - every linear map runs on the `[B·T, D]` matrix of all tokens. On a `[B, T, D]` input
//!   burn's `linear` keeps the batched form when `T` is small (here `T = 10`, `D = 64`): `B`
//!   gemm calls of 10 rows each, forward and for the input gradient, where one call of `B·T`
//!   rows does the same products;
//! - the attention of all heads is one operation on burn-flex (`crate::flex_ops::attention`,
//!   its backward written out); elsewhere [`attention_tensor_ops`], burn's own arithmetic;
//! - the last layer computes its query, attention and feed-forward for the last token only
//!   (the other tokens' outputs are never read), keys and values for all tokens.
//!
//! Only encoders without dropout or masks, with the plain softmax, take this path
//! ([`fusable`]); the tests compare it with `TransformerEncoder::forward` to 1e-5 in value and
//! in every parameter's gradient.

use burn::nn::activation::Activation;
use burn::nn::attention::MultiHeadAttention;
use burn::nn::transformer::{PositionWiseFeedForward, TransformerEncoder, TransformerEncoderLayer};
use burn::tensor::Tensor;
use burn::tensor::activation::softmax;

/// Whether `enc` is an encoder this module computes exactly: no dropout anywhere, the plain
/// softmax.
#[must_use]
pub fn fusable(enc: &TransformerEncoder) -> bool {
    enc.dropout == 0.0
        && enc.layers.iter().all(|l| {
            l.dropout.prob == 0.0
                && l.mha.dropout.prob == 0.0
                && l.pwff.dropout.prob == 0.0
                && !l.mha.quiet_softmax
        })
}

/// The last token's output `[B, D]` of `enc` over `x` `[B, T, D]` (no masks). `enc` must be
/// [`fusable`].
#[must_use]
pub fn last_token(enc: &TransformerEncoder, x: Tensor<3>) -> Tensor<2> {
    let [b, t, d] = x.dims();
    let mut x = x.reshape([b * t, d]);
    let n = enc.layers.len();
    for (i, layer) in enc.layers.iter().enumerate() {
        x = self_attention_layer(layer, x, b, t, i + 1 == n);
    }
    if n == 0 {
        x = last_rows(x, b, t);
    }
    x
}

/// The rows of the last token, `[B·T, D]` → `[B, D]`.
fn last_rows(m: Tensor<2>, b: usize, t: usize) -> Tensor<2> {
    let d = m.dims()[1];
    m.reshape([b, t, d]).narrow(1, t - 1, 1).reshape([b, d])
}

/// One layer, `[B·T, D]` → `[B·T, D]`; with `last`, for the last token only (queries, residual
/// and feed-forward), `[B·T, D]` → `[B, D]`, keys and values still from every token.
fn self_attention_layer(
    l: &TransformerEncoderLayer,
    x: Tensor<2>,
    b: usize,
    t: usize,
    last: bool,
) -> Tensor<2> {
    let d = x.dims()[1];
    let n = if l.norm_first {
        l.norm_2.forward(x.clone())
    } else {
        x.clone()
    };
    let (x, nq, tq) = if last {
        (last_rows(x, b, t), last_rows(n.clone(), b, t), 1)
    } else {
        (x, n.clone(), t)
    };
    let (q, k, v) = qkv(&l.mha, nq, n, b, tq, t);
    let a = attention(q, k, v, l.mha.n_heads).reshape([b * tq, d]);
    finish(l, x, l.mha.output.forward(a))
}

/// Query rows `[B, Tq, D]` from `nq` `[B·Tq, D]`, keys and values `[B, Tk, D]` from `nk`.
fn qkv(
    mha: &MultiHeadAttention,
    nq: Tensor<2>,
    nk: Tensor<2>,
    b: usize,
    tq: usize,
    tk: usize,
) -> (Tensor<3>, Tensor<3>, Tensor<3>) {
    let d = mha.d_model;
    (
        mha.query.forward(nq).reshape([b, tq, d]),
        mha.key.forward(nk.clone()).reshape([b, tk, d]),
        mha.value.forward(nk).reshape([b, tk, d]),
    )
}

/// The residual sums and the feed-forward, given the attention output `a` (projected).
fn finish(l: &TransformerEncoderLayer, x: Tensor<2>, a: Tensor<2>) -> Tensor<2> {
    let x = x + a;
    if l.norm_first {
        let f = feed_forward(&l.pwff, l.norm_1.forward(x.clone()));
        x + f
    } else {
        let x = l.norm_1.forward(x);
        let f = feed_forward(&l.pwff, x.clone());
        l.norm_2.forward(x + f)
    }
}

/// `W_2 GELU(W_1 x)`, GELU as one operation (`crate::flex_ops::gelu`); another activation
/// through burn's module (no dropout: the encoder is [`fusable`]).
fn feed_forward(f: &PositionWiseFeedForward, x: Tensor<2>) -> Tensor<2> {
    if matches!(f.activation, Activation::Gelu(_)) {
        f.linear_outer
            .forward(crate::flex_ops::gelu::gelu(f.linear_inner.forward(x)))
    } else {
        f.forward(x)
    }
}

/// `concat_h softmax(Q_h K_hᵀ / √d_k) V_h` over `q` `[B, Tq, D]`, `k`, `v` `[B, Tk, D]`,
/// head `h` on the columns `h·d_k .. (h+1)·d_k`: `[B, Tq, D]`. One operation on burn-flex
/// (see the module doc), else [`attention_tensor_ops`].
#[must_use]
pub fn attention(q: Tensor<3>, k: Tensor<3>, v: Tensor<3>, heads: usize) -> Tensor<3> {
    #[cfg(feature = "flex")]
    if let Some(out) = crate::flex_ops::attention::attention(&q, &k, &v, heads) {
        return out;
    }
    attention_tensor_ops(q, k, v, heads)
}

/// [`attention`] in burn tensor operations, as `MultiHeadAttention::forward` computes it.
#[must_use]
pub fn attention_tensor_ops(q: Tensor<3>, k: Tensor<3>, v: Tensor<3>, heads: usize) -> Tensor<3> {
    let [b, tq, d] = q.dims();
    let tk = k.dims()[1];
    let dk = d / heads;
    let split = |m: Tensor<3>, t| m.reshape([b, t, heads, dk]).swap_dims(1, 2);
    #[allow(clippy::cast_precision_loss)] // a head width
    let scores = split(q, tq)
        .matmul(split(k, tk).transpose())
        .div_scalar((dk as f32).sqrt());
    softmax(scores, 3)
        .matmul(split(v, tk))
        .swap_dims(1, 2)
        .reshape([b, tq, d])
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use burn::nn::transformer::{TransformerEncoderConfig, TransformerEncoderInput};
    use burn::tensor::{Device, Distribution, Tensor};

    use super::*;
    use crate::testing::{max_rel, param_grads};

    #[test]
    fn last_token_equals_burns_encoder_in_value_and_every_gradient() {
        let dev = Device::default().autodiff();
        // odd sizes; pre- and post-norm; one and three layers
        for (layers, norm_first, heads, t) in [(2, true, 4, 10), (1, true, 2, 7), (3, false, 3, 5)]
        {
            let d = 12;
            let enc = TransformerEncoderConfig::new(d, 2 * d, heads, layers)
                .with_dropout(0.0)
                .with_norm_first(norm_first)
                .init(&dev);
            assert!(fusable(&enc));
            let x: Tensor<3> =
                Tensor::random([9, t, d], Distribution::Normal(0.0, 1.0), &dev).require_grad();
            let want = enc.forward(TransformerEncoderInput::new(x.clone()));
            let want = want.narrow(1, t - 1, 1).reshape([9, d]);
            let got = last_token(&enc, x.clone());
            let r = max_rel(got.clone(), want.clone());
            assert!(
                r < 1e-5,
                "{layers} layers, norm_first {norm_first}: value {r}"
            );
            let w: Tensor<2> = Tensor::random([9, d], Distribution::Normal(0.0, 1.0), &dev);
            let ga = (want * w.clone()).sum().backward();
            let gb = (got * w).sum().backward();
            let r = max_rel(x.grad(&gb).unwrap(), x.grad(&ga).unwrap());
            assert!(r < 1e-5, "input gradient {r}");
            let (pa, pb) = (param_grads(&enc, &ga), param_grads(&enc, &gb));
            assert_eq!(pa.len(), pb.len());
            // relative to the largest gradient: the key bias's is zero in exact arithmetic
            // (a constant added to every score of a row), rounding noise on both paths
            let scale = pa
                .iter()
                .map(|g| g.clone().abs().max().into_scalar::<f32>())
                .fold(0.0_f32, f32::max);
            for (i, (a, b)) in pa.into_iter().zip(pb).enumerate() {
                let r = (b - a).abs().max().into_scalar::<f32>() / scale;
                assert!(r < 1e-5, "{layers} layers: parameter {i} gradient {r}");
            }
        }
    }

    #[test]
    fn fused_attention_equals_the_tensor_path() {
        let dev = Device::default().autodiff();
        for (heads, tq, tk) in [(4, 10, 10), (3, 1, 7), (1, 4, 4)] {
            let d = 12;
            let r = |t| {
                Tensor::<3>::random([5, t, d], Distribution::Normal(0.0, 1.5), &dev).require_grad()
            };
            let (q, k, v) = (r(tq), r(tk), r(tk));
            let want = attention_tensor_ops(q.clone(), k.clone(), v.clone(), heads);
            let got = crate::flex_ops::attention::attention(&q, &k, &v, heads).unwrap();
            assert!(max_rel(got.clone(), want.clone()) < 1e-5);
            let w: Tensor<3> = Tensor::random([5, tq, d], Distribution::Normal(0.0, 1.0), &dev);
            let ga = (want * w.clone()).sum().backward();
            let gb = (got * w).sum().backward();
            for (name, t) in [("q", &q), ("k", &k), ("v", &v)] {
                let r = max_rel(t.grad(&gb).unwrap(), t.grad(&ga).unwrap());
                assert!(r < 1e-5, "heads {heads} tq {tq}: d{name} differs by {r}");
            }
        }
        // plain tensors take it too
        let dev = Device::default();
        let r = |t| Tensor::<3>::random([3, t, 8], Distribution::Normal(0.0, 1.0), &dev);
        let (q, k, v) = (r(2), r(6), r(6));
        let got = crate::flex_ops::attention::attention(&q, &k, &v, 2).unwrap();
        assert!(max_rel(got, attention_tensor_ops(q, k, v, 2)) < 1e-5);
    }
}
