//! The fused (Bi)LSTM of [`crate::fused`] as **one** operation of burn's autodiff graph on the
//! burn-flex CPU backend, with its backward pass (back-propagation through time) written out.
//!
//! Why by hand: see [`super`]; PyTorch's CPU LSTM is likewise one operator with a
//! handwritten backward.
//!
//! Rows are batch samples, gates are stacked `[i, f, o, g]` along the columns, `K`
//! directions (`k = 0` forward; a reverse direction reads `x` at `τ_k(t) = T − 1 − t`):
//!
//! ```text
//! forward, per direction k, from h₋₁ = c₋₁ = 0:
//!     P_k = X_k W_x,k + b_k                       every step's input projection at once
//!     z_t = P_k[t] + h_{t−1} W_h,k                one [B, H]·[H, 4H] product per step
//!     i, f, o = σ(z_{i,f,o}),  g = tanh(z_g)
//!     c_t = f ⊙ c_{t−1} + i ⊙ g,   h_t = o ⊙ tanh(c_t)          output h_{T−1}: [B, K·H]
//! backward, from ∂h = ∂L/∂h_{T−1}, ∂c = 0, for t = T − 1 … 0:
//!     ∂c += ∂h ⊙ o ⊙ (1 − tanh² c_t)
//!     ∂z_o = ∂h ⊙ tanh c_t ⊙ o(1 − o)       ∂z_i = ∂c ⊙ g ⊙ i(1 − i)
//!     ∂z_g = ∂c ⊙ i ⊙ (1 − g²)              ∂z_f = ∂c ⊙ c_{t−1} ⊙ f(1 − f)
//!     ∂c ← ∂c ⊙ f,   ∂h ← ∂z_t W_hᵀ                        the one product per step
//! then, over all T·B rows of ∂Z = [∂z_0; …; ∂z_{T−1}] at once:
//!     ∂W_h = H_prevᵀ ∂Z_{1…},  ∂W_x = Xᵀ ∂Z,  ∂b = Σ_rows ∂Z,  ∂X = ∂Z W_xᵀ
//! ```
//!
//! The products are burn-flex's own (the `gemm` crate). Each direction's batch is cut into
//! blocks of [`ROWS_PER_TASK`] rows (a row's recurrence never reads another's), one rayon task
//! per block and direction: one wake-up per pass, where letting flex spread each small
//! per-step product over the pool would cost one per product. The element-wise work is one
//! pass per step over `[B, H]`, compiled for AVX2 + FMA inside `pulp`'s run-time dispatch
//! ([`super::Kernel`]), with [`crate::kernels`]' branch-free `σ` and `tanh`. The activations the backward pass needs
//! (`i, f, o, g`, `c_t`, `tanh c_t`, `h_t`) are kept from the forward pass: `K·T·B·7H`
//! floats, 3.7 MB at the bench's size. Equal in value and gradient to `nn::Lstm` /
//! `nn::BiLstm` to 1e-5 (tests below, every parameter and the input).
//!
//! [`final_hidden`] returns `None` where this operation does not apply (another backend, a
//! checkpointing autodiff, another float type); the caller keeps the tensor-API pass.

use std::ops::Range;
use std::sync::Arc;

use burn::backend::Flex;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::flex::ops::matmul::matmul;
use burn::tensor::{DType, Tensor};

use rayon::prelude::*;

use super::{Ad, AdTensor, Kernel, tensor, values, vectorised};
use crate::kernels::{axpy, sigmoid, tanh};

/// Sizes of one call: `k` directions, batch `b`, `t` steps, `d` inputs, `h` hidden units.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Dims {
    k: usize,
    b: usize,
    t: usize,
    d: usize,
    h: usize,
}

/// What the backward pass of one direction reads, kept by its forward pass; per step `t`,
/// rows are the batch.
#[derive(Debug)]
struct Direction {
    /// Which direction (`k`) and which batch rows this task ran.
    kk: usize,
    rows: Range<usize>,
    reverse: bool,
    /// Inputs in this direction's step order, `[1, T·B, d]`.
    xs: FlexTensor,
    /// `[1, d, 4H]`, `[1, H, 4H]`.
    wx: FlexTensor,
    wh: FlexTensor,
    /// Gate activations `i, f, o, g`, `[B, 4H]` per step.
    act: Vec<Vec<f32>>,
    /// `c_t` and `tanh c_t`, `[B, H]` per step.
    cell: Vec<Vec<f32>>,
    tanh_cell: Vec<Vec<f32>>,
    /// `h_0 … h_{T−2}` stacked, `[1, (T − 1)·B, H]`: the left factor of `∂W_h`'s one product.
    hidden: Option<FlexTensor>,
}

#[derive(Debug)]
struct Saved {
    dims: Dims,
    dirs: Vec<Direction>,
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

/// Every direction and row block ([`tasks`]) as one rayon task; the final states gathered into
/// `[B, K·H]`.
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
    let xv = values(x);
    let bv = values(bias);
    let one = |(kk, rows): (usize, Range<usize>)| {
        // rows of x [B, T, d] are contiguous
        let xr = &xv[rows.start * t * d..rows.end * t * d];
        forward_direction(
            Dims {
                b: rows.len(),
                ..dims
            },
            (kk, rows.clone()),
            xr,
            &bv[kk * 4 * h..(kk + 1) * 4 * h],
            wx.narrow(0, kk, 1),
            wh.narrow(0, kk, 1),
            reverse[kk],
            keep,
        )
    };
    let per: Vec<(Vec<f32>, Direction)> = tasks(k, b).into_par_iter().map(one).collect();
    // [K][B, H] → [B, K·H]
    let mut out = vec![0.0_f32; b * k * h];
    for (hl, dir) in &per {
        for (i, n) in dir.rows.clone().enumerate() {
            out[(n * k + dir.kk) * h..][..h].copy_from_slice(&hl[i * h..(i + 1) * h]);
        }
    }
    let dirs = per.into_iter().map(|(_, d)| d).collect();
    (tensor(out, vec![b, k * h]), Saved { dims, dirs })
}

/// Batch rows per task: the recurrence of one row never reads another, so each direction's
/// batch is cut into blocks of this many rows, one task each, and the tasks share the pool
/// (one `rayon` task per block and pass, where burn-flex would spread every small per-step
/// product over the pool and pay a wake-up for each). A fixed size, not the thread count, so
/// the arithmetic, and the rounding, is the same on every machine.
const ROWS_PER_TASK: usize = 128;

/// `(direction, rows)` of every task, directions outer.
fn tasks(k: usize, b: usize) -> Vec<(usize, Range<usize>)> {
    let blocks = b.div_ceil(ROWS_PER_TASK).max(1);
    let size = b.div_ceil(blocks);
    (0..k)
        .flat_map(|kk| (0..blocks).map(move |i| (kk, i * size..((i + 1) * size).min(b))))
        .filter(|(_, r)| !r.is_empty() || b == 0)
        .collect()
}

/// One task's pass (direction `kk`, batch `rows`, as [`tasks`] cuts them) over the rows of
/// `xv`; returns the final `h` `[B, H]`.
#[allow(clippy::too_many_arguments)]
fn forward_direction(
    dims: Dims,
    (kk, rows): (usize, Range<usize>),
    xv: &[f32],
    bias: &[f32],
    wx: FlexTensor,
    wh: FlexTensor,
    reverse: bool,
    keep: bool,
) -> (Vec<f32>, Direction) {
    let Dims { b, t, d, h, .. } = dims;
    let g4 = 4 * h;
    // X: row (s·B + n) is x[n, τ(s), :]
    let mut xs = vec![0.0_f32; t * b * d];
    for s in 0..t {
        let tau = if reverse { t - 1 - s } else { s };
        for n in 0..b {
            let src = (n * t + tau) * d;
            xs[(s * b + n) * d..][..d].copy_from_slice(&xv[src..src + d]);
        }
    }
    let xs = tensor(xs, vec![1, t * b, d]);
    let p = matmul(xs.clone(), wx.clone()); // [1, T·B, 4H]
    let pv = values(&p);
    debug_assert_eq!(rows.len(), b);
    let mut dir = Direction {
        kk,
        rows,
        reverse,
        xs,
        wx,
        wh,
        act: Vec::new(),
        cell: Vec::new(),
        tanh_cell: Vec::new(),
        hidden: None,
    };
    let mut hidden = Vec::with_capacity(if keep { t.saturating_sub(1) * b * h } else { 0 });
    let mut c_prev = vec![0.0_f32; b * h];
    let mut h_prev: Option<FlexTensor> = None;
    for s in 0..t {
        let hw = h_prev.as_ref().map(|hp| matmul(hp.clone(), dir.wh.clone()));
        let mut act = vec![0.0_f32; b * g4];
        let mut c = vec![0.0_f32; b * h];
        let mut tc = vec![0.0_f32; b * h];
        let mut hn = vec![0.0_f32; b * h];
        vectorised(CellForward {
            h,
            p: &pv[s * b * g4..(s + 1) * b * g4],
            hw: hw.as_ref().map(values).as_deref(),
            bias,
            c_prev: &c_prev,
            act: &mut act,
            c: &mut c,
            tanh_c: &mut tc,
            h_out: &mut hn,
        });
        if keep {
            if s + 1 < t {
                hidden.extend_from_slice(&hn);
            }
            dir.act.push(act);
            dir.cell.push(c.clone());
            dir.tanh_cell.push(tc);
        }
        let hn = tensor(hn, vec![1, b, h]);
        c_prev = c;
        h_prev = Some(hn);
    }
    if keep {
        dir.hidden = Some(tensor(hidden, vec![1, t.saturating_sub(1) * b, h]));
    }
    let last = h_prev.map_or_else(|| vec![0.0; b * h], |hl| values(&hl).into_owned());
    (last, dir)
}

/// One step's gates and cell update over the batch rows.
struct CellForward<'a> {
    h: usize,
    /// `x_t W_x`, `[B, 4H]`; `h_{t−1} W_h` (none at the first step); `b`, `[4H]`
    p: &'a [f32],
    hw: Option<&'a [f32]>,
    bias: &'a [f32],
    c_prev: &'a [f32],
    act: &'a mut [f32],
    c: &'a mut [f32],
    tanh_c: &'a mut [f32],
    h_out: &'a mut [f32],
}

impl Kernel for CellForward<'_> {
    #[inline(always)]
    fn run(self) {
        let h = self.h;
        let g4 = 4 * h;
        let rows = self.c.len() / h;
        for n in 0..rows {
            let a = &mut self.act[n * g4..(n + 1) * g4];
            for ((a, p), b) in a.iter_mut().zip(&self.p[n * g4..]).zip(self.bias) {
                *a = p + b;
            }
            if let Some(hw) = self.hw {
                for (a, w) in a.iter_mut().zip(&hw[n * g4..]) {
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
            let (i, rest) = a.split_at(h);
            let (f, rest) = rest.split_at(h);
            let (o, g) = rest.split_at(h);
            let r = n * h..(n + 1) * h;
            // every slice cut to exactly h, so the loop has no bounds checks and vectorises
            let (i, f, o, g) = (&i[..h], &f[..h], &o[..h], &g[..h]);
            let cp = &self.c_prev[r.clone()][..h];
            let c = &mut self.c[r.clone()][..h];
            let tc = &mut self.tanh_c[r.clone()][..h];
            let ho = &mut self.h_out[r][..h];
            // few slices per loop: LLVM vectorises a loop only when it can rule out
            // overlap between its slices with a handful of run-time checks
            for j in 0..h {
                c[j] = f[j] * cp[j] + i[j] * g[j];
            }
            for j in 0..h {
                tc[j] = tanh(c[j]);
            }
            for j in 0..h {
                ho[j] = o[j] * tc[j];
            }
        }
    }
}

/// Gradients of the inputs the backward pass was asked for.
struct Grads {
    dx: Option<Vec<f32>>,
    dwx: Option<Vec<f32>>,
    db: Option<Vec<f32>>,
    dwh: Option<Vec<f32>>,
}

/// One direction's share: `∂X` in `x`'s layout `[B, T, d]`, `∂W_x` `[d, 4H]`, `∂b` `[4H]`,
/// `∂W_h` `[H, 4H]`.
type DirectionGrads = (
    Option<Vec<f32>>,
    Option<Vec<f32>>,
    Option<Vec<f32>>,
    Option<Vec<f32>>,
);

/// `need = [x, (W_x or b), W_h]`.
fn backward(s: &Saved, dout: &[f32], need: [bool; 3]) -> Grads {
    let Dims { k, b, t, d, h } = s.dims;
    let g4 = 4 * h;
    let per: Vec<DirectionGrads> = s
        .dirs
        .par_iter()
        .map(|dir| {
            let rows = dir.rows.clone();
            let mut dh = vec![0.0_f32; rows.len() * h];
            for (i, n) in rows.clone().enumerate() {
                dh[i * h..(i + 1) * h].copy_from_slice(&dout[(n * k + dir.kk) * h..][..h]);
            }
            backward_direction(
                Dims {
                    b: rows.len(),
                    ..s.dims
                },
                dir,
                dh,
                need,
            )
        })
        .collect();
    let [need_x, need_wx, need_wh] = need;
    let mut g = Grads {
        dx: need_x.then(|| vec![0.0_f32; b * t * d]),
        // the directions stack on the leading axis of W_x, b and W_h; a direction's row
        // blocks add up
        dwx: need_wx.then(|| vec![0.0_f32; k * d * g4]),
        db: need_wx.then(|| vec![0.0_f32; k * g4]),
        dwh: need_wh.then(|| vec![0.0_f32; k * h * g4]),
    };
    let add = |acc: &mut Option<Vec<f32>>, part: Option<Vec<f32>>, kk: usize| {
        if let (Some(acc), Some(p)) = (acc.as_mut(), part) {
            let n = p.len();
            add_row(&mut acc[kk * n..(kk + 1) * n], &p);
        }
    };
    for (dir, (dx, dwx, db, dwh)) in s.dirs.iter().zip(per) {
        if let (Some(acc), Some(dx)) = (g.dx.as_mut(), dx) {
            // rows of x [B, T, d] are contiguous
            add_row(&mut acc[dir.rows.start * t * d..dir.rows.end * t * d], &dx);
        }
        add(&mut g.dwx, dwx, dir.kk);
        add(&mut g.db, db, dir.kk);
        add(&mut g.dwh, dwh, dir.kk);
    }
    g
}

fn backward_direction(
    dims: Dims,
    s: &Direction,
    mut dh: Vec<f32>,
    need: [bool; 3],
) -> DirectionGrads {
    let Dims { b, t, d, h, .. } = dims;
    let g4 = 4 * h;
    let [need_x, need_wx, need_wh] = need;
    let mut dc = vec![0.0_f32; b * h];
    // ∂z of every step, rows (s·B + n) in step order like `xs`: the weight gradients and ∂X
    // are then one product each over all T·B rows, after the recurrence
    let mut dz = vec![0.0_f32; t * b * g4];
    let wh_t = s.wh.transpose(1, 2); // [1, 4H, H]
    let zeros = vec![0.0_f32; b * h];
    for step in (0..t).rev() {
        let rows = step * b * g4..(step + 1) * b * g4;
        vectorised(CellBackward {
            h,
            act: &s.act[step],
            tanh_c: &s.tanh_cell[step],
            c_prev: if step > 0 { &s.cell[step - 1] } else { &zeros },
            dh: &dh,
            dc: &mut dc,
            dz: &mut dz[rows.clone()],
        });
        if step > 0 {
            let dzt = tensor(dz[rows].to_vec(), vec![1, b, g4]);
            dh = values(&matmul(dzt, wh_t.clone())).into_owned();
        }
    }
    let db = need_wx.then(|| {
        let mut db = vec![0.0_f32; g4];
        for row in dz.chunks_exact(g4) {
            add_row(&mut db, row);
        }
        db
    });
    let dz = tensor(dz, vec![1, t * b, g4]);
    let dwh = need_wh.then(|| match &s.hidden {
        // Σ_{t ≥ 1} h_{t−1}ᵀ ∂z_t as one [H, (T − 1)·B] · [(T − 1)·B, 4H] product, on a view
        // of ∂Z's rows from step 1 (no copy)
        Some(hp) if t > 1 => {
            let dz_rest = dz.narrow(1, b, (t - 1) * b);
            values(&matmul(hp.transpose(1, 2), dz_rest)).into_owned()
        }
        _ => vec![0.0_f32; h * g4],
    });
    let dwx = need_wx.then(|| {
        let xt = s.xs.transpose(1, 2); // [1, d, T·B]
        values(&matmul(xt, dz.clone())).into_owned()
    });
    let dx = need_x.then(|| {
        let dxs = matmul(dz, s.wx.transpose(1, 2)); // [1, T·B, d]
        let dxv = values(&dxs);
        let mut dx = vec![0.0_f32; b * t * d];
        for step in 0..t {
            let tau = if s.reverse { t - 1 - step } else { step };
            for n in 0..b {
                dx[(n * t + tau) * d..][..d].copy_from_slice(&dxv[(step * b + n) * d..][..d]);
            }
        }
        dx
    });
    (dx, dwx, db, dwh)
}

/// One step of back-propagation through the cell (module doc), over the batch rows.
struct CellBackward<'a> {
    h: usize,
    act: &'a [f32],
    tanh_c: &'a [f32],
    c_prev: &'a [f32],
    dh: &'a [f32],
    /// `∂c` in (from step t + 1), out (to step t − 1)
    dc: &'a mut [f32],
    dz: &'a mut [f32],
}

impl Kernel for CellBackward<'_> {
    #[inline(always)]
    fn run(self) {
        let h = self.h;
        let g4 = 4 * h;
        let rows = self.dc.len() / h;
        for n in 0..rows {
            let a = &self.act[n * g4..(n + 1) * g4];
            let (i, rest) = a.split_at(h);
            let (f, rest) = rest.split_at(h);
            let (o, g) = rest.split_at(h);
            let r = n * h..(n + 1) * h;
            let (dh, tc, cp) = (
                &self.dh[r.clone()],
                &self.tanh_c[r.clone()],
                &self.c_prev[r.clone()],
            );
            let dc = &mut self.dc[r][..h];
            let z = &mut self.dz[n * g4..(n + 1) * g4];
            let (zi, rest) = z.split_at_mut(h);
            let (zf, rest) = rest.split_at_mut(h);
            let (zo, zg) = rest.split_at_mut(h);
            // every slice cut to exactly h, so the loop has no bounds checks and vectorises
            let (i, f, o, g) = (&i[..h], &f[..h], &o[..h], &g[..h]);
            let (dh, tc, cp) = (&dh[..h], &tc[..h], &cp[..h]);
            let (zi, zf, zo, zg) = (&mut zi[..h], &mut zf[..h], &mut zo[..h], &mut zg[..h]);
            // few slices per loop (see CellForward)
            for j in 0..h {
                dc[j] += dh[j] * o[j] * (1.0 - tc[j] * tc[j]);
            }
            for j in 0..h {
                zo[j] = dh[j] * tc[j] * o[j] * (1.0 - o[j]);
            }
            for j in 0..h {
                zi[j] = dc[j] * g[j] * i[j] * (1.0 - i[j]);
            }
            for j in 0..h {
                zg[j] = dc[j] * i[j] * (1.0 - g[j] * g[j]);
            }
            for j in 0..h {
                zf[j] = dc[j] * cp[j] * f[j] * (1.0 - f[j]);
            }
            for j in 0..h {
                dc[j] *= f[j];
            }
        }
    }
}

/// `acc += v` (exact: host's `y += a·x` with `a = 1`).
#[inline]
fn add_row(acc: &mut [f32], v: &[f32]) {
    axpy(acc, 1.0, v);
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use burn::module::Param;
    use burn::nn::{BiLstm, BiLstmConfig, Lstm, LstmConfig};
    use burn::tensor::{Device, Distribution, Tensor};

    use crate::fused;
    use crate::testing::max_rel;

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
                let r = max_rel(a, b);
                assert!(r < 1e-5, "weight gradient differs by {r}");
            }
            for w in biases(l) {
                let (a, b) = (w.grad(want).unwrap(), w.grad(got).unwrap());
                let r = max_rel(a, b);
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
        // batch 9 (one row block) and 300 (three blocks of 100), 6 steps, 4 inputs, 5 hidden:
        // no size a multiple of another
        for b in [9, 300] {
            let x: Tensor<3> =
                Tensor::random([b, 6, 4], Distribution::Normal(0.0, 1.0), &dev).require_grad();
            let bl: BiLstm = BiLstmConfig::new(4, 5, true).init(&dev);
            let want = bl
                .forward(x.clone(), None)
                .1
                .hidden
                .swap_dims(0, 1)
                .reshape([b, 10]);
            let got = fused::final_hidden(&[&bl.forward, &bl.reverse], &[false, true], x.clone());
            let r = max_rel(want.clone(), got.clone());
            assert!(r < 1e-5, "batch {b}: values differ by {r}");
            // a loss that weighs every output differently
            let wts: Tensor<2> = Tensor::random([b, 10], Distribution::Normal(0.0, 1.0), &dev);
            let ga = (want * wts.clone()).sum().backward();
            let gb = (got * wts).sum().backward();
            check_grads(&[&bl.forward, &bl.reverse], &ga, &gb);
            let r = max_rel(x.grad(&ga).unwrap(), x.grad(&gb).unwrap());
            assert!(r < 1e-5, "batch {b}: input gradient differs by {r}");
        }
    }

    #[test]
    fn row_blocks_cover_the_batch_once_per_direction() {
        assert_eq!(super::tasks(1, 9), vec![(0, 0..9)]);
        assert_eq!(super::tasks(1, 256), vec![(0, 0..128), (0, 128..256)]);
        assert_eq!(
            super::tasks(2, 300),
            vec![
                (0, 0..100),
                (0, 100..200),
                (0, 200..300),
                (1, 0..100),
                (1, 100..200),
                (1, 200..300)
            ]
        );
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
        let r = max_rel(want.clone(), got.clone());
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
        assert!(max_rel(a, b) < 1e-5);
    }
}
