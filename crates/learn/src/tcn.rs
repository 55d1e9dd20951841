//! The TCN encoder's pass over burn's own `Conv1d` parameters, for the feature the
//! predictors read: the last time step of the last block. Same weights and arithmetic as
//! [`TemporalBlock::forward`] (checkpoints and [`crate::host`] unchanged), in
//! a form that trains faster on the CPU.
//!
//! A causal convolution of kernel `k` and dilation `d` over `x` `[B, T, C]` (time-major,
//! channels last), left-padded with `(k−1)·d` zeros to `x̃`, is one product of the stacked
//! taps with the weight `w` `[H, C, k]` laid out `[k·C, H]`:
//!
//! ```text
//! y[b, t, o] = bias[o] + Σ_j Σ_c w[o, c, j] · x̃[b, t + j·d, c]
//!            = ([x̃_{t} | x̃_{t+d} | … | x̃_{t+(k−1)d}] · W)[b, t, o],   W[j·C + c, o] = w[o, c, j]
//! ```
//!
//! so each convolution is a `[B·T, k·C] × [k·C, H]` matmul, forward and backward, where
//! burn-flex's `conv1d` goes through a 3-D convolution and its input gradient through a 3-D
//! transposed convolution. The last block's second convolution and residual are computed for
//! the last time step only (nothing else is read). Only stride-1, ungrouped convolutions with
//! the causal padding `((k−1)·d, 0)` take this path ([`fusable`]); the tests compare it with
//! the `Conv1d` blocks to 1e-5 in value and in every parameter's gradient.

use burn::module::Module;
use burn::nn::PaddingConfig1d;
use burn::nn::conv::Conv1d;
use burn::tensor::Tensor;
use burn::tensor::activation::relu;

/// One TCN residual block.
#[derive(Module, Debug)]
pub struct TemporalBlock {
    /// First dilated causal convolution.
    pub conv1: Conv1d,
    /// Second dilated causal convolution.
    pub conv2: Conv1d,
    /// 1×1 convolution on the skip path when the widths differ.
    pub skip: Option<Conv1d>,
}

impl TemporalBlock {
    /// `[batch, c_in, W] → [batch, hidden, W]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let y = relu(self.conv1.forward(x.clone()));
        let y = relu(self.conv2.forward(y));
        let res = match &self.skip {
            Some(s) => s.forward(x),
            None => x,
        };
        relu(y + res)
    }
}

/// Temporal convolutional network.
#[derive(Module, Debug)]
pub struct Tcn {
    /// Residual blocks, dilation `2^l`.
    pub blocks: Vec<TemporalBlock>,
}

fn causal(c: &Conv1d) -> bool {
    c.stride == 1
        && c.groups == 1
        && matches!(c.padding, PaddingConfig1d::Explicit(l, 0) if l == (c.kernel_size - 1) * c.dilation)
}

fn pointwise(c: &Conv1d) -> bool {
    c.stride == 1
        && c.groups == 1
        && c.kernel_size == 1
        && matches!(
            c.padding,
            PaddingConfig1d::Explicit(0, 0) | PaddingConfig1d::Valid
        )
}

/// Whether every block of `tcn` is one this module computes exactly.
#[must_use]
pub fn fusable(tcn: &Tcn) -> bool {
    !tcn.blocks.is_empty()
        && tcn
            .blocks
            .iter()
            .all(|b| causal(&b.conv1) && causal(&b.conv2) && b.skip.as_ref().is_none_or(pointwise))
}

/// The last time step `[B, H]` of `tcn` over `x` `[B, T, C]` (time-major). `tcn` must be
/// [`fusable`].
#[must_use]
pub fn last_step(tcn: &Tcn, x: Tensor<3>) -> Tensor<2> {
    let n = tcn.blocks.len();
    let mut x = x;
    for blk in &tcn.blocks[..n - 1] {
        x = block(blk, x, false);
    }
    let y = block(&tcn.blocks[n - 1], x, true);
    let [b, _, h] = y.dims();
    y.reshape([b, h])
}

/// One residual block, `[B, T, C] → [B, T, H]` (`[B, 1, H]`, the last step, when `last`).
fn block(blk: &TemporalBlock, x: Tensor<3>, last: bool) -> Tensor<3> {
    let t = x.dims()[1];
    let y = relu(conv(&blk.conv1, x.clone(), false));
    let y = relu(conv(&blk.conv2, y, last));
    let x = if last { x.narrow(1, t - 1, 1) } else { x };
    let res = match &blk.skip {
        Some(s) => conv(s, x, false),
        None => x,
    };
    relu(y + res)
}

/// The causal convolution `c` over `x` `[B, T, C]` as one product: `[B, T, H]`, or the last
/// step `[B, 1, H]` when `last`.
fn conv(c: &Conv1d, x: Tensor<3>, last: bool) -> Tensor<3> {
    let [b, t, ci] = x.dims();
    let w = c.weight.val();
    let [h, _, k] = w.dims();
    let d = c.dilation;
    let pad = (k - 1) * d;
    let xp = if pad > 0 {
        let zeros = Tensor::<3>::zeros([b, pad, ci], &x.device());
        Tensor::cat(vec![zeros, x], 1)
    } else {
        x
    };
    let (t0, rows) = if last { (t - 1, 1) } else { (0, t) };
    let cols = if k == 1 {
        xp.narrow(1, t0, rows)
    } else {
        Tensor::cat(
            (0..k)
                .map(|j| xp.clone().narrow(1, t0 + j * d, rows))
                .collect(),
            2,
        )
    };
    let wm = w.permute([2, 1, 0]).reshape([k * ci, h]);
    let mut y = cols.reshape([b * rows, k * ci]).matmul(wm);
    if let Some(bias) = &c.bias {
        y = y + bias.val().reshape([1, h]);
    }
    y.reshape([b, rows, h])
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use burn::tensor::{Device, Distribution, Tensor};

    use crate::models::{Encoder, EncoderKind, HeadKind, ModelConfig};
    use crate::testing::{max_rel, param_grads};

    #[test]
    fn last_step_equals_the_conv1d_blocks_in_value_and_every_gradient() {
        let dev = Device::default().autodiff();
        // kernel 3 / 2 layers with a 1×1 skip; kernel 2 / odd window; kernel 4
        for (k, w, c_in, h) in [(3, 10, 6, 16), (2, 7, 5, 5), (4, 12, 3, 8)] {
            let cfg = ModelConfig::new(EncoderKind::Tcn, HeadKind::Mlp)
                .with_window(w)
                .with_d_input(c_in)
                .with_hidden(h)
                .with_tcn_kernel(k);
            let model = cfg.init(&dev).unwrap();
            let Encoder::Tcn(tcn) = &model.encoder else {
                panic!("not a TCN")
            };
            assert!(super::fusable(tcn));
            let x: Tensor<3> =
                Tensor::random([9, w, c_in], Distribution::Normal(0.0, 1.0), &dev).require_grad();
            let mut y = x.clone().swap_dims(1, 2);
            for blk in &tcn.blocks {
                y = blk.forward(y);
            }
            let want = y.narrow(2, w - 1, 1).reshape([9, h]);
            let got = super::last_step(tcn, x.clone());
            assert!(max_rel(got.clone(), want.clone()) < 1e-5, "k {k}: value");
            let r: Tensor<2> = Tensor::random([9, h], Distribution::Normal(0.0, 1.0), &dev);
            let ga = (want * r.clone()).sum().backward();
            let gb = (got * r).sum().backward();
            let e = max_rel(x.grad(&gb).unwrap(), x.grad(&ga).unwrap());
            assert!(e < 1e-5, "k {k}: input gradient {e}");
            let (pa, pb) = (param_grads(tcn, &ga), param_grads(tcn, &gb));
            assert_eq!(pa.len(), pb.len());
            for (i, (a, b)) in pa.into_iter().zip(pb).enumerate() {
                let e = max_rel(b, a);
                assert!(e < 1e-5, "k {k}: parameter {i} gradient {e}");
            }
        }
    }
}
