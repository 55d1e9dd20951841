//! A fused (Bi)LSTM forward pass over burn's own `nn::Lstm` parameters: what PyTorch's CPU
//! LSTM does, on the same weights, so checkpoints are unchanged.
//!
//! burn's `Lstm::forward` runs, per time step and direction, eight small matmuls (input and
//! hidden transform of four gates), four activations, and writes every step's hidden state
//! into an output buffer this model never reads. Here, with gates stacked in the order
//! `[i, f, o, g]` and directions stacked on a leading axis (`k = 0` forward, `k = 1` reverse):
//!
//! ```text
//! X = x · [W_ih⁰ | W_ih¹] + b            one matmul for all steps and directions, [B, T, K·4H]
//! for t in 0..T:                          (the reverse direction reads X at T − 1 − t)
//!     z = X_t + h · W_hh                  one batched matmul for both directions, [K, B, 4H]
//!     (i, f, o) = σ(z[.., 0..3H]),  g = tanh(z[.., 3H..4H])
//!     c = f ⊙ c + i ⊙ g,  h = o ⊙ tanh(c)
//! ```
//! and only the final `h` is returned, `[B, K·H]` (forward then reverse, as the BiLSTM
//! encoder concatenates them). `b` is the sum of each gate's input and hidden biases. Equal
//! to `nn::Lstm` / `nn::BiLstm` to float rounding (a test checks 1e-5); LSTMs with a coupled
//! forget gate, a cell clip or non-default activations are not fused ([`fusable`]).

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
    let [b, t, _] = x.dims();
    let k = dirs.len();
    let h = dirs[0].d_hidden;
    let mut w_ih = Vec::with_capacity(4 * k);
    let mut w_hh = Vec::with_capacity(k);
    let mut bias = Vec::with_capacity(4 * k);
    for l in dirs {
        let g = gates(l);
        w_ih.extend(g.iter().map(|g| g.input_transform.weight.val()));
        w_hh.push(Tensor::cat(
            g.iter().map(|g| g.hidden_transform.weight.val()).collect(),
            1,
        ));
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
    let w_ih = Tensor::cat(w_ih, 1); // [d, K·4H]
    let w_hh: Tensor<3> = Tensor::stack(w_hh, 0); // [K, H, 4H]
    let bias = Tensor::cat(bias, 0); // [K·4H]
    let xp = x.matmul(w_ih.unsqueeze()) + bias.unsqueeze::<3>(); // [B, T, K·4H]
    // [K, B, T, 4H], each direction's steps in its own order
    let per_dir: Vec<Tensor<3>> = (0..k)
        .map(|d| {
            let s = xp.clone().narrow(2, d * 4 * h, 4 * h);
            if reverse[d] { s.flip([1]) } else { s }
        })
        .collect();
    let xs: Tensor<4> = Tensor::stack(per_dir, 0);
    let device = xs.device();
    let mut hs: Tensor<3> = Tensor::zeros([k, b, h], &device);
    let mut cs: Tensor<3> = Tensor::zeros([k, b, h], &device);
    for step in 0..t {
        let z = xs.clone().narrow(2, step, 1).reshape([k, b, 4 * h]) + hs.matmul(w_hh.clone());
        let s = sigmoid(z.clone().narrow(2, 0, 3 * h));
        let g = tanh(z.narrow(2, 3 * h, h));
        let i = s.clone().narrow(2, 0, h);
        let f = s.clone().narrow(2, h, h);
        let o = s.narrow(2, 2 * h, h);
        cs = f * cs + i * g;
        hs = o * tanh(cs.clone());
    }
    hs.swap_dims(0, 1).reshape([b, k * h])
}

/// The gates of `l` in the fused order `[i, f, o, g]`.
fn gates(l: &Lstm) -> [&GateController; 4] {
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
