//! The fused (Bi)LSTM of [`crate::fused`] as **one** operation of burn's autodiff graph on the
//! burn-flex CPU backend, with its backward pass (back-propagation through time) written out.
//!
//! Why by hand: through burn's tensor API a training step records ~14 operations per time
//! step and direction (slices, concatenations, four gate products, activations, the cell
//! update), each with its own allocation, graph node and backward closure, and the gradient
//! of every slice is written into a zero tensor of the sliced tensor's full size. That graph,
//! not arithmetic, is where burn spent its BiLSTM training step (2-3× PyTorch's). PyTorch's
//! CPU LSTM is likewise one operator with a handwritten backward. burn 0.22 lets a crate
//! register such an operation (`burn::backend::autodiff::ops::Backward` on the primitive
//! tensors); no crate provides an LSTM one.
//!
//! Rows are batch samples, gates are stacked `[i, f, o, g]` along the columns, `K`
//! directions (`k = 0` forward; a reverse direction reads `x` at `τ_k(t) = T − 1 − t`):
//!
//! ```text
//! forward, per direction k, from h₋₁ = c₋₁ = 0:
//!     P_k = X_k W_x,k + b_k                       every step's input projection at once
//!     z_t = P_k[t] + h_{t−1} W_h,k                one [K, B, H]·[K, H, 4H] product per step
//!     i, f, o = σ(z_{i,f,o}),  g = tanh(z_g)
//!     c_t = f ⊙ c_{t−1} + i ⊙ g,   h_t = o ⊙ tanh(c_t)          output h_{T−1}: [B, K·H]
//! backward, from ∂h = ∂L/∂h_{T−1}, ∂c = 0, for t = T − 1 … 0:
//!     ∂c += ∂h ⊙ o ⊙ (1 − tanh² c_t)
//!     ∂z_o = ∂h ⊙ tanh c_t ⊙ o(1 − o)       ∂z_i = ∂c ⊙ g ⊙ i(1 − i)
//!     ∂z_g = ∂c ⊙ i ⊙ (1 − g²)              ∂z_f = ∂c ⊙ c_{t−1} ⊙ f(1 − f)
//!     ∂c ← ∂c ⊙ f,   ∂h ← ∂z_t W_hᵀ
//!     ∂W_h += h_{t−1}ᵀ ∂z_t,  ∂W_x += X_tᵀ ∂z_t,  ∂b += Σ_rows ∂z_t,  ∂X_t = ∂z_t W_xᵀ
//! ```
//!
//! The products are burn-flex's own (the `gemm` crate, batched over the directions, which
//! flex spreads over its rayon pool); the element-wise work is one pass per step over
//! `[K, B, H]`, compiled for the CPU's widest vectors by `pulp`'s run-time dispatch, with
//! [`crate::host`]'s branch-free `σ` and `tanh`. The activations the backward pass needs
//! (`i, f, o, g`, `c_t`, `tanh c_t`, `h_t`) are kept from the forward pass: `K·T·B·7H`
//! floats, 3.7 MB at the bench's size. Equal in value and gradient to `nn::Lstm` /
//! `nn::BiLstm` to 1e-5 (tests below, every parameter and the input).
//!
//! [`final_hidden`] returns `None` where this operation does not apply (another backend, a
//! checkpointing autodiff, another float type); the caller keeps the tensor-API pass.

use std::sync::Arc;

use burn::backend::Flex;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::flex::ops::matmul::matmul;
use burn::tensor::{DType, Tensor};

use super::{Ad, AdTensor, tensor, values, vectorised};
use crate::host::{sigmoid, tanh};

/// Sizes of one call: `k` directions, batch `b`, `t` steps, `d` inputs, `h` hidden units.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Dims {
    k: usize,
    b: usize,
    t: usize,
    d: usize,
    h: usize,
}

/// What the backward pass reads, kept by the forward pass. Per step `t`, `[K, B, ·]`.
#[derive(Debug)]
struct Saved {
    dims: Dims,
    reverse: Vec<bool>,
    /// Inputs in each direction's step order, `[K, T·B, d]`.
    xs: FlexTensor,
    /// `[K, d, 4H]`, `[K, H, 4H]`.
    wx: FlexTensor,
    wh: FlexTensor,
    /// Gate activations `i, f, o, g`, `[K, B, 4H]` per step.
    act: Vec<Vec<f32>>,
    /// `c_t` and `tanh c_t`, `[K, B, H]` per step.
    cell: Vec<Vec<f32>>,
    tanh_cell: Vec<Vec<f32>>,
    /// `h_t`, `[K, B, H]` per step (tensors, for the `∂W_h` products).
    hidden: Vec<FlexTensor>,
}

/// The final hidden state `[B, K·H]` of the directions whose stacked weights are `wx`
/// `[K, d, 4H]`, `wh` `[K, H, 4H]` and summed biases `bias` `[K, 4H]`, over `x` `[B, T, d]`;
/// direction `k` runs in reverse when `reverse[k]`. `None` when the tensors are not f32
/// burn-flex tensors (plain, or under the default non-checkpointing autodiff).
pub(crate) fn final_hidden(
    x: &Tensor<3>,
    wx: &Tensor<3>,
    wh: &Tensor<3>,
    bias: &Tensor<2>,
    reverse: &[bool],
) -> Option<Tensor<2>> {
    if [x.dtype(), wx.dtype(), wh.dtype(), bias.dtype()]
        .iter()
        .any(|d| *d != DType::F32)
    {
        return None;
    }
    let ad = (
        x.clone().try_into_primitive::<Ad>(),
        wx.clone().try_into_primitive::<Ad>(),
        wh.clone().try_into_primitive::<Ad>(),
        bias.clone().try_into_primitive::<Ad>(),
    );
    if let (Ok(x), Ok(wx), Ok(wh), Ok(bias)) = ad {
        return Some(Tensor::from_primitive::<Ad>(tracked(
            x, wx, wh, bias, reverse,
        )));
    }
    let plain = (
        x.clone().try_into_primitive::<Flex>(),
        wx.clone().try_into_primitive::<Flex>(),
        wh.clone().try_into_primitive::<Flex>(),
        bias.clone().try_into_primitive::<Flex>(),
    );
    if let (Ok(x), Ok(wx), Ok(wh), Ok(bias)) = plain {
        let (out, _) = forward(&x, wx, wh, &bias, reverse, false);
        return Some(Tensor::from_primitive::<Flex>(out));
    }
    None
}

fn tracked(x: AdTensor, wx: AdTensor, wh: AdTensor, bias: AdTensor, reverse: &[bool]) -> AdTensor {
    let (x, gx) = x.into_parts();
    let (wx, gwx) = wx.into_parts();
    let (wh, gwh) = wh.into_parts();
    let (bias, gb) = bias.into_parts();
    match FusedLstm
        .prepare::<NoCheckpointing>([gx, gwx, gwh, gb])
        .compute_bound()
        .stateful()
    {
        OpsKind::Tracked(prep) => {
            let (out, saved) = forward(&x, wx, wh, &bias, reverse, true);
            prep.finish(Arc::new(saved), out)
        }
        OpsKind::UnTracked(prep) => prep.finish(forward(&x, wx, wh, &bias, reverse, false).0),
    }
}

/// The operation's backward step.
#[derive(Debug)]
struct FusedLstm;

impl Backward<Flex, 4> for FusedLstm {
    type State = Arc<Saved>;

    fn backward(self, ops: Ops<Self::State, 4>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [px, pwx, pwh, pb] = ops.parents;
        let dout = grads.consume::<Flex>(&ops.node);
        let g = backward(
            &ops.state,
            &values(&dout),
            [px.is_some(), pwx.is_some() || pb.is_some(), pwh.is_some()],
        );
        let s = &ops.state.dims;
        let mut put = |id: Option<burn::backend::autodiff::NodeId>,
                       v: Option<Vec<f32>>,
                       shape: Vec<usize>| {
            if let (Some(id), Some(v)) = (id, v) {
                grads.register::<Flex>(id, tensor(v, shape));
            }
        };
        put(px.map(|n| n.id), g.dx, vec![s.b, s.t, s.d]);
        put(pwx.map(|n| n.id), g.dwx, vec![s.k, s.d, 4 * s.h]);
        put(pwh.map(|n| n.id), g.dwh, vec![s.k, s.h, 4 * s.h]);
        put(pb.map(|n| n.id), g.db, vec![s.k, 4 * s.h]);
    }
}

fn forward(
    x: &FlexTensor,
    wx: FlexTensor,
    wh: FlexTensor,
    bias: &FlexTensor,
    reverse: &[bool],
    keep: bool,
) -> (FlexTensor, Saved) {
    let xd = x.layout().shape();
    let wd = wh.layout().shape();
    let dims = Dims {
        k: wd[0],
        b: xd[0],
        t: xd[1],
        d: xd[2],
        h: wd[1],
    };
    let Dims { k, b, t, d, h } = dims;
    let g4 = 4 * h;
    // X_k: row (s·B + n) is x[n, τ_k(s), :]
    let xv = values(x);
    let mut xs = vec![0.0_f32; k * t * b * d];
    for (kk, rev) in reverse.iter().enumerate().take(k) {
        for s in 0..t {
            let tau = if *rev { t - 1 - s } else { s };
            for n in 0..b {
                let dst = ((kk * t + s) * b + n) * d;
                let src = (n * t + tau) * d;
                xs[dst..dst + d].copy_from_slice(&xv[src..src + d]);
            }
        }
    }
    let xs = tensor(xs, vec![k, t * b, d]);
    let p = matmul(xs.clone(), wx.clone()); // [K, T·B, 4H]
    let pv = values(&p);
    let bv = values(bias);
    let mut saved = Saved {
        dims,
        reverse: reverse.to_vec(),
        xs,
        wx,
        wh,
        act: Vec::new(),
        cell: Vec::new(),
        tanh_cell: Vec::new(),
        hidden: Vec::new(),
    };
    let mut c_prev = vec![0.0_f32; k * b * h];
    let mut h_prev: Option<FlexTensor> = None;
    for s in 0..t {
        let hw = h_prev
            .as_ref()
            .map(|hp| matmul(hp.clone(), saved.wh.clone()));
        let hwv = hw.as_ref().map(values);
        let mut act = vec![0.0_f32; k * b * g4];
        let mut c = vec![0.0_f32; k * b * h];
        let mut tc = vec![0.0_f32; k * b * h];
        let mut hn = vec![0.0_f32; k * b * h];
        vectorised(|| {
            for kk in 0..k {
                let bk = &bv[kk * g4..(kk + 1) * g4];
                for n in 0..b {
                    let row = kk * b + n;
                    let pr = &pv[((kk * t + s) * b + n) * g4..][..g4];
                    let a = &mut act[row * g4..(row + 1) * g4];
                    for j in 0..g4 {
                        a[j] = pr[j] + bk[j];
                    }
                    if let Some(hwv) = &hwv {
                        for (a, w) in a.iter_mut().zip(&hwv[row * g4..(row + 1) * g4]) {
                            *a += w;
                        }
                    }
                    let (ifo, gg) = a.split_at_mut(3 * h);
                    for v in ifo.iter_mut() {
                        *v = sigmoid(*v);
                    }
                    for v in gg.iter_mut() {
                        *v = tanh(*v);
                    }
                    let (i, f, o, g) = (&a[..h], &a[h..2 * h], &a[2 * h..3 * h], &a[3 * h..]);
                    let r = row * h..(row + 1) * h;
                    let (cr, tr, hr, cp) = (
                        &mut c[r.clone()],
                        &mut tc[r.clone()],
                        &mut hn[r.clone()],
                        &c_prev[r],
                    );
                    for j in 0..h {
                        cr[j] = f[j] * cp[j] + i[j] * g[j];
                        tr[j] = tanh(cr[j]);
                        hr[j] = o[j] * tr[j];
                    }
                }
            }
        });
        let hn = tensor(hn, vec![k, b, h]);
        if keep {
            saved.act.push(act);
            saved.cell.push(c.clone());
            saved.tanh_cell.push(tc);
            saved.hidden.push(hn.clone());
        }
        c_prev = c;
        h_prev = Some(hn);
    }
    // [K, B, H] → [B, K·H]
    let mut out = vec![0.0_f32; b * k * h];
    if let Some(hl) = &h_prev {
        let hv = values(hl);
        for kk in 0..k {
            for n in 0..b {
                out[(n * k + kk) * h..][..h].copy_from_slice(&hv[(kk * b + n) * h..][..h]);
            }
        }
    }
    (tensor(out, vec![b, k * h]), saved)
}

/// Gradients of the inputs the backward pass was asked for.
struct Grads {
    dx: Option<Vec<f32>>,
    dwx: Option<Vec<f32>>,
    db: Option<Vec<f32>>,
    dwh: Option<Vec<f32>>,
}

/// `need = [x, (W_x or b), W_h]`.
fn backward(s: &Saved, dout: &[f32], need: [bool; 3]) -> Grads {
    let Dims { k, b, t, d, h } = s.dims;
    let g4 = 4 * h;
    let [need_x, need_wx, need_wh] = need;
    let mut dh = vec![0.0_f32; k * b * h];
    for kk in 0..k {
        for n in 0..b {
            dh[(kk * b + n) * h..][..h].copy_from_slice(&dout[(n * k + kk) * h..][..h]);
        }
    }
    let mut dc = vec![0.0_f32; k * b * h];
    let mut dx = need_x.then(|| vec![0.0_f32; b * t * d]);
    let mut dwx = need_wx.then(|| vec![0.0_f32; k * d * g4]);
    let mut db = need_wx.then(|| vec![0.0_f32; k * g4]);
    let mut dwh = need_wh.then(|| vec![0.0_f32; k * h * g4]);
    let wh_t = s.wh.transpose(1, 2); // [K, 4H, H]
    let wx_t = s.wx.transpose(1, 2); // [K, 4H, d]
    let zeros = vec![0.0_f32; k * b * h];
    for step in (0..t).rev() {
        let act = &s.act[step];
        let tc = &s.tanh_cell[step];
        let cp = if step > 0 { &s.cell[step - 1] } else { &zeros };
        let mut dz = vec![0.0_f32; k * b * g4];
        vectorised(|| {
            for row in 0..k * b {
                let a = &act[row * g4..(row + 1) * g4];
                let (i, f, o, g) = (&a[..h], &a[h..2 * h], &a[2 * h..3 * h], &a[3 * h..]);
                let r = row * h..(row + 1) * h;
                let (dhr, tcr, cpr) = (&dh[r.clone()], &tc[r.clone()], &cp[r.clone()]);
                let dcr = &mut dc[r];
                let z = &mut dz[row * g4..(row + 1) * g4];
                let (zi, rest) = z.split_at_mut(h);
                let (zf, rest) = rest.split_at_mut(h);
                let (zo, zg) = rest.split_at_mut(h);
                for j in 0..h {
                    let dcc = dcr[j] + dhr[j] * o[j] * (1.0 - tcr[j] * tcr[j]);
                    zi[j] = dcc * g[j] * i[j] * (1.0 - i[j]);
                    zf[j] = dcc * cpr[j] * f[j] * (1.0 - f[j]);
                    zo[j] = dhr[j] * tcr[j] * o[j] * (1.0 - o[j]);
                    zg[j] = dcc * i[j] * (1.0 - g[j] * g[j]);
                    dcr[j] = dcc * f[j];
                }
            }
        });
        if let Some(db) = db.as_mut() {
            for kk in 0..k {
                let acc = &mut db[kk * g4..(kk + 1) * g4];
                for n in 0..b {
                    add_row(acc, &dz[(kk * b + n) * g4..][..g4]);
                }
            }
        }
        let dzt = tensor(dz, vec![k, b, g4]);
        if let Some(dwx) = dwx.as_mut() {
            let xt = s.xs.narrow(1, step * b, b).transpose(1, 2); // [K, d, B]
            add_row(dwx, &values(&matmul(xt, dzt.clone())));
        }
        if step > 0 {
            if let Some(dwh) = dwh.as_mut() {
                let hp = s.hidden[step - 1].transpose(1, 2); // [K, H, B]
                add_row(dwh, &values(&matmul(hp, dzt.clone())));
            }
            dh = values(&matmul(dzt.clone(), wh_t.clone())).into_owned();
        }
        if let Some(dx) = dx.as_mut() {
            let dxs = matmul(dzt, wx_t.clone()); // [K, B, d]
            let dxv = values(&dxs);
            for (kk, rev) in s.reverse.iter().enumerate().take(k) {
                let tau = if *rev { t - 1 - step } else { step };
                for n in 0..b {
                    add_row(
                        &mut dx[(n * t + tau) * d..][..d],
                        &dxv[(kk * b + n) * d..][..d],
                    );
                }
            }
        }
    }
    Grads { dx, dwx, db, dwh }
}

fn add_row(acc: &mut [f32], v: &[f32]) {
    for (a, v) in acc.iter_mut().zip(v) {
        *a += v;
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use burn::module::Param;
    use burn::nn::{BiLstm, BiLstmConfig, Lstm, LstmConfig};
    use burn::tensor::{Device, Distribution, Tensor};

    use crate::fused;

    fn max_rel(a: Tensor<3>, b: Tensor<3>) -> f32 {
        let scale = b.clone().abs().max().into_scalar::<f32>().max(1e-3);
        (a - b).abs().max().into_scalar::<f32>() / scale
    }

    /// Every weight and bias of `l`, as `[1, rows, cols]` (biases `[1, 1, n]`).
    fn params(l: &Lstm) -> Vec<Param<Tensor<2>>> {
        fused::gates(l)
            .iter()
            .flat_map(|g| [&g.input_transform, &g.hidden_transform])
            .map(|lin| lin.weight.clone())
            .collect()
    }

    fn biases(l: &Lstm) -> Vec<Param<Tensor<1>>> {
        fused::gates(l)
            .iter()
            .flat_map(|g| [&g.input_transform, &g.hidden_transform])
            .filter_map(|lin| lin.bias.clone())
            .collect()
    }

    fn check_grads(dirs: &[&Lstm], want: &burn::tensor::Gradients, got: &burn::tensor::Gradients) {
        for l in dirs {
            for w in params(l) {
                let (a, b) = (w.grad(want).unwrap(), w.grad(got).unwrap());
                let r = max_rel(a.unsqueeze(), b.unsqueeze());
                assert!(r < 1e-5, "weight gradient differs by {r}");
            }
            for w in biases(l) {
                let (a, b) = (w.grad(want).unwrap(), w.grad(got).unwrap());
                let r = max_rel(a.unsqueeze(), b.unsqueeze());
                assert!(r < 1e-5, "bias gradient differs by {r}");
            }
        }
    }

    #[test]
    fn the_operation_is_taken_on_flex() {
        for dev in [Device::default(), Device::default().autodiff()] {
            let x: Tensor<3> = Tensor::random([2, 3, 2], Distribution::Normal(0.0, 1.0), &dev);
            let l = LstmConfig::new(2, 4, true).init(&dev);
            let g = fused::gates(&l);
            let wx = Tensor::stack::<3>(
                vec![Tensor::cat(
                    g.iter().map(|g| g.input_transform.weight.val()).collect(),
                    1,
                )],
                0,
            );
            let wh = Tensor::stack::<3>(
                vec![Tensor::cat(
                    g.iter().map(|g| g.hidden_transform.weight.val()).collect(),
                    1,
                )],
                0,
            );
            let b = Tensor::zeros([1, 16], &dev);
            assert!(super::final_hidden(&x, &wx, &wh, &b, &[false]).is_some());
        }
    }

    #[test]
    fn bilstm_values_and_gradients_equal_burns() {
        let dev = Device::default().autodiff();
        // batch 9, 6 steps, 4 inputs, 5 hidden: no size a multiple of another
        let x: Tensor<3> =
            Tensor::random([9, 6, 4], Distribution::Normal(0.0, 1.0), &dev).require_grad();
        let bl: BiLstm = BiLstmConfig::new(4, 5, true).init(&dev);
        let want = bl
            .forward(x.clone(), None)
            .1
            .hidden
            .swap_dims(0, 1)
            .reshape([9, 10]);
        let got = fused::final_hidden(&[&bl.forward, &bl.reverse], &[false, true], x.clone());
        let r = max_rel(want.clone().unsqueeze(), got.clone().unsqueeze());
        assert!(r < 1e-5, "values differ by {r}");
        // a loss that weighs every output differently
        let wts: Tensor<2> = Tensor::random([9, 10], Distribution::Normal(0.0, 1.0), &dev);
        let ga = (want * wts.clone()).sum().backward();
        let gb = (got * wts).sum().backward();
        check_grads(&[&bl.forward, &bl.reverse], &ga, &gb);
        let r = max_rel(x.grad(&ga).unwrap(), x.grad(&gb).unwrap());
        assert!(r < 1e-5, "input gradient differs by {r}");
    }

    #[test]
    fn a_reverse_lstm_equals_burns() {
        let dev = Device::default().autodiff();
        let x: Tensor<3> =
            Tensor::random([3, 8, 2], Distribution::Normal(0.0, 2.0), &dev).require_grad();
        let mut l = LstmConfig::new(2, 7, true).init(&dev);
        l.reverse = true;
        let want = l.forward(x.clone(), None).1.hidden;
        let got = fused::final_hidden(&[&l], &[true], x.clone());
        let r = max_rel(want.clone().unsqueeze(), got.clone().unsqueeze());
        assert!(r < 1e-5, "values differ by {r}");
        let ga = want.powi_scalar(2).sum().backward();
        let gb = got.powi_scalar(2).sum().backward();
        check_grads(&[&l], &ga, &gb);
        let r = max_rel(x.grad(&ga).unwrap(), x.grad(&gb).unwrap());
        assert!(r < 1e-5, "input gradient differs by {r}");
    }

    #[test]
    fn equals_the_tensor_operations_path() {
        let dev = Device::default();
        let x: Tensor<3> = Tensor::random([4, 5, 3], Distribution::Normal(0.0, 1.0), &dev);
        let bl = BiLstmConfig::new(3, 6, false).init(&dev);
        let dirs = [&bl.forward, &bl.reverse];
        let a = fused::final_hidden(&dirs, &[false, true], x.clone());
        let b = fused::tensor_ops(&dirs, &[false, true], x);
        assert!(max_rel(a.unsqueeze(), b.unsqueeze()) < 1e-5);
    }
}
