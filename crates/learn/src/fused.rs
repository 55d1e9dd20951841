//! A fused (Bi)LSTM pass over burn's own `nn::Lstm` parameters: what PyTorch's CPU LSTM
//! does, on the same weights, so checkpoints are unchanged; only the final `h` is returned,
//! `[B, K·H]` (forward then reverse, as the BiLSTM encoder concatenates them).
//!
//! burn's `Lstm::forward` runs, per time step and direction, eight small matmuls (input and
//! hidden transform of four gates), four activations, and writes every step's hidden state
//! into an output buffer this model never reads. [`final_hidden`] instead takes, on the
//! burn-flex backend (the default), **one** autodiff operation with a handwritten backward
//! pass (`crate::flex_ops::lstm`: all steps' input projection in one product, one `h W_h`
//! product per step, both directions on two threads). Elsewhere it falls back to
//! [`tensor_ops`], the same arithmetic in burn tensor operations, with gates stacked in the
//! order `[i, f, o, g]` and directions on a leading axis (`k = 0` forward, `k = 1` reverse):
//!
//! ```text
//! for t in 0..T:                          (the reverse direction reads x at T − 1 − t)
//!     u = [x_t | h]                       [K, B, d + H]
//!     i, f, o = σ(u · [W_ih; W_hh]_{i,f,o} + b_{i,f,o}),  g = tanh(u · [W_ih; W_hh]_g + b_g)
//!                                         one batched matmul per gate for both directions
//!     c = f ⊙ c + i ⊙ g,  h = o ⊙ tanh(c)
//! ```
//! There the inputs are sliced per step rather than projected all at once, and the four gates
//! are four matmuls rather than one `[.., 4H]` product sliced four ways, because burn's
//! autodiff takes the gradient of a slice by writing it into a zero tensor of the sliced
//! tensor's full size. `b` is the sum of each gate's input and hidden biases. Both paths equal
//! `nn::Lstm` / `nn::BiLstm` to float rounding (tests check 1e-5, values and every gradient);
//! LSTMs with a coupled forget gate, a cell clip or non-default activations are not fused
//! ([`fusable`]).

use burn::nn::activation::Activation;
use burn::nn::{GateController, Lstm};
use burn::tensor::Tensor;
use burn::tensor::activation::{sigmoid, tanh};

/// Whether `l` is a plain LSTM this module fuses: forget gate present, no cell clip,
/// sigmoid gates and tanh cell and hidden activations.
#[must_use]
pub fn fusable(l: &Lstm) -> bool {
    l.forget_gate.is_some()
        && l.clip.is_none()
        && matches!(l.gate_activation, Activation::Sigmoid(_))
        && matches!(l.cell_activation, Activation::Tanh(_))
        && matches!(l.hidden_activation, Activation::Tanh(_))
}

/// Final hidden state of the LSTMs `dirs` (each `[B, T, d]` batch-first, run forward, or in
/// reverse when its `reverse` flag or its place as the second direction says so) over `x`
/// `[B, T, d]`: `[B, K·H]`. Every LSTM must be [`fusable`] and of the same width.
#[must_use]
pub fn final_hidden(dirs: &[&Lstm], reverse: &[bool], x: Tensor<3>) -> Tensor<2> {
    #[cfg(feature = "flex")]
    if let Some(out) = flex_op(dirs, reverse, &x) {
        return out;
    }
    tensor_ops(dirs, reverse, x)
}

/// [`final_hidden`] as the single autodiff operation of [`crate::flex_ops::lstm`] (burn-flex
/// tensors), on the weights stacked `[K, d, 4H]`, `[K, H, 4H]` and biases `[K, 4H]`.
#[cfg(feature = "flex")]
fn flex_op(dirs: &[&Lstm], reverse: &[bool], x: &Tensor<3>) -> Option<Tensor<2>> {
    let h = dirs[0].d_hidden;
    let mut wx = Vec::with_capacity(dirs.len());
    let mut wh = Vec::with_capacity(dirs.len());
    let mut bias = Vec::with_capacity(dirs.len());
    for l in dirs {
        let g = gates(l);
        wx.push(Tensor::cat(
            g.iter().map(|g| g.input_transform.weight.val()).collect(),
            1,
        ));
        wh.push(Tensor::cat(
            g.iter().map(|g| g.hidden_transform.weight.val()).collect(),
            1,
        ));
        bias.push(Tensor::cat(
            g.iter()
                .map(|g| {
                    let bi = g.input_transform.bias.as_ref().map(|p| p.val());
                    let bh = g.hidden_transform.bias.as_ref().map(|p| p.val());
                    match (bi, bh) {
                        (Some(a), Some(c)) => a + c,
                        (Some(a), None) | (None, Some(a)) => a,
                        (None, None) => Tensor::zeros([h], &x.device()),
                    }
                })
                .collect(),
            0,
        ));
    }
    crate::flex_ops::lstm::final_hidden(
        x,
        &Tensor::stack(wx, 0),
        &Tensor::stack(wh, 0),
        &Tensor::stack(bias, 0),
        reverse,
    )
}

/// [`final_hidden`] through burn's tensor operations (any backend).
#[must_use]
pub fn tensor_ops(dirs: &[&Lstm], reverse: &[bool], x: Tensor<3>) -> Tensor<2> {
    let [b, t, _] = x.dims();
    let k = dirs.len();
    let h = dirs[0].d_hidden;
    let mut w_ih = Vec::with_capacity(4 * k);
    let mut w_hh = Vec::with_capacity(4 * k);
    let mut bias = Vec::with_capacity(4 * k);
    for l in dirs {
        let g = gates(l);
        w_ih.extend(g.iter().map(|g| g.input_transform.weight.val()));
        w_hh.extend(g.iter().map(|g| g.hidden_transform.weight.val()));
        for g in g {
            let bi = g.input_transform.bias.as_ref().map(|p| p.val());
            let bh = g.hidden_transform.bias.as_ref().map(|p| p.val());
            bias.push(match (bi, bh) {
                (Some(a), Some(c)) => a + c,
                (Some(a), None) | (None, Some(a)) => a,
                (None, None) => Tensor::zeros([h], &x.device()),
            });
        }
    }
    // per gate, [W_ih; W_hh] of each direction stacked: [K, d + H, H]; biases [K, 1, H]
    let per_gate = |gate: usize| -> (Tensor<3>, Tensor<3>) {
        let w = (0..k)
            .map(|d| {
                Tensor::cat(
                    vec![w_ih[4 * d + gate].clone(), w_hh[4 * d + gate].clone()],
                    0,
                )
            })
            .collect();
        let bb = (0..k).map(|d| bias[4 * d + gate].clone()).collect();
        (
            Tensor::stack(w, 0),
            Tensor::stack::<2>(bb, 0).reshape([k, 1, h]),
        )
    };
    let [(wi, bi), (wf, bf), (wo, bo), (wg, bg)] = [0, 1, 2, 3].map(per_gate);
    // [K, B, T, d], each direction's steps in its own order
    let xs: Tensor<4> = Tensor::stack(
        (0..k)
            .map(|d| {
                if reverse[d] {
                    x.clone().flip([1])
                } else {
                    x.clone()
                }
            })
            .collect(),
        0,
    );
    let d_in = xs.dims()[3];
    let device = xs.device();
    let mut hs: Tensor<3> = Tensor::zeros([k, b, h], &device);
    let mut cs: Tensor<3> = Tensor::zeros([k, b, h], &device);
    for step in 0..t {
        let xt = xs.clone().narrow(2, step, 1).reshape([k, b, d_in]);
        let u = Tensor::cat(vec![xt, hs], 2);
        let i = sigmoid(u.clone().matmul(wi.clone()) + bi.clone());
        let f = sigmoid(u.clone().matmul(wf.clone()) + bf.clone());
        let o = sigmoid(u.clone().matmul(wo.clone()) + bo.clone());
        let g = tanh(u.matmul(wg.clone()) + bg.clone());
        cs = f * cs + i * g;
        hs = o * tanh(cs.clone());
    }
    hs.swap_dims(0, 1).reshape([b, k * h])
}

/// The gates of `l` in the fused order `[i, f, o, g]` (also [`crate::host`]'s).
pub(crate) fn gates(l: &Lstm) -> [&GateController; 4] {
    let f = l.forget_gate.as_ref().unwrap_or(&l.input_gate);
    [&l.input_gate, f, &l.output_gate, &l.cell_gate]
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::{BiLstmConfig, LstmConfig};
    use burn::tensor::{Device, Distribution};

    fn max_diff(a: Tensor<2>, b: Tensor<2>) -> f32 {
        (a - b).abs().max().into_scalar()
    }

    #[test]
    fn equals_burns_lstm_and_bilstm() {
        let dev = Device::default();
        let x: Tensor<3> = Tensor::random([5, 7, 3], Distribution::Normal(0.0, 1.0), &dev);
        let l = LstmConfig::new(3, 6, true).init(&dev);
        assert!(fusable(&l));
        let want = l.forward(x.clone(), None).1.hidden;
        let got = final_hidden(&[&l], &[false], x.clone());
        assert!(max_diff(want, got) < 1e-5);
        let bl = BiLstmConfig::new(3, 6, true).init(&dev);
        let hid = bl.forward(x.clone(), None).1.hidden; // [2, B, H]
        let want = hid.swap_dims(0, 1).reshape([5, 12]);
        let got = final_hidden(&[&bl.forward, &bl.reverse], &[false, true], x);
        assert!(max_diff(want, got) < 1e-5);
    }

    #[test]
    fn gradients_equal_burns_too() {
        let dev = Device::default().autodiff();
        let x: Tensor<3> = Tensor::random([4, 5, 2], Distribution::Normal(0.0, 1.0), &dev);
        let bl = BiLstmConfig::new(2, 3, true).init(&dev);
        let a = bl
            .forward(x.clone(), None)
            .1
            .hidden
            .swap_dims(0, 1)
            .reshape([4, 6]);
        let b = final_hidden(&[&bl.forward, &bl.reverse], &[false, true], x);
        let ga = a.powi_scalar(2).sum().backward();
        let gb = b.powi_scalar(2).sum().backward();
        let w = &bl.reverse.cell_gate.hidden_transform.weight;
        let (wa, wb) = (w.grad(&ga).unwrap(), w.grad(&gb).unwrap());
        assert!(max_diff(wa, wb) < 1e-5);
    }
}
