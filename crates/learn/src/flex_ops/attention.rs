//! Scaled dot-product attention of every head as one operation, with its backward pass
//! written out ([`crate::transformer::attention`]).
//!
//! Queries `q` `[B, Tq, D]`, keys `k` and values `v` `[B, Tk, D]`, `D = n_heads · d_k`; head
//! `h` uses the columns `h·d_k .. (h+1)·d_k` (the layout burn's `MultiHeadAttention` reshapes
//! to `[B, n_heads, T, d_k]`). With `s = 1/√d_k`, per batch row and head:
//!
//! ```text
//! S = s · Q Kᵀ            [Tq, Tk]
//! P = softmax_rows(S)     (max subtracted)
//! O = P V                 [Tq, d_k]
//! ```
//!
//! and backward, given `dO`:
//!
//! ```text
//! dV = Pᵀ dO,   dP = dO Vᵀ,   dS = P ⊙ (dP − rowsum(P ⊙ dP)),   dQ = s · dS K,   dK = s · dSᵀ Q
//! ```
//!
//! Through burn's tensor API this is two batched matmuls of `B · n_heads` tiny matrices
//! (10 × 16 here, a gemm call each), a softmax and two swaps forward, and twice that backward;
//! here it is one pass over the batch (rows split over the rayon pool), `P` kept from the
//! forward pass. Equal to the tensor path in value and every gradient to 1e-5 (tests in
//! [`crate::transformer`]).

use std::sync::Arc;

use burn::backend::Flex;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::tensor::{DType, Tensor};
use rayon::prelude::*;

use super::{Ad, AdTensor, Kernel, tensor, values, vectorised};

/// Sizes of one call.
#[derive(Clone, Copy, Debug)]
struct Dims {
    b: usize,
    tq: usize,
    tk: usize,
    d: usize,
    heads: usize,
}

impl Dims {
    fn dk(self) -> usize {
        self.d / self.heads
    }

    /// Batch rows per parallel task: whole rows, at least ~16k multiply-adds each.
    fn rows_per_task(self) -> usize {
        let per_row = (self.tq * self.tk * self.d).max(1);
        (16_384 / per_row).clamp(1, self.b.max(1))
    }
}

/// What the backward pass needs.
#[derive(Debug)]
struct Saved {
    dims: Dims,
    q: FlexTensor,
    k: FlexTensor,
    v: FlexTensor,
    /// softmax weights `[B, heads, Tq, Tk]`
    p: Vec<f32>,
}

/// `softmax(s·Q Kᵀ) V` per head, `[B, Tq, D]`; `None` when the tensors are not f32 burn-flex
/// tensors (plain, or under the default non-checkpointing autodiff) or the shapes disagree.
pub(crate) fn attention(
    q: &Tensor<3>,
    k: &Tensor<3>,
    v: &Tensor<3>,
    heads: usize,
) -> Option<Tensor<3>> {
    if [q.dtype(), k.dtype(), v.dtype()]
        .iter()
        .any(|d| *d != DType::F32)
    {
        return None;
    }
    let ([b, tq, d], [bk, tk, dk], [bv, tv, dv]) = (q.dims(), k.dims(), v.dims());
    if heads == 0 || d % heads != 0 || (bk, dk) != (b, d) || (bv, tv, dv) != (b, tk, d) {
        return None;
    }
    let dims = Dims {
        b,
        tq,
        tk,
        d,
        heads,
    };
    let ad = (
        q.clone().try_into_primitive::<Ad>(),
        k.clone().try_into_primitive::<Ad>(),
        v.clone().try_into_primitive::<Ad>(),
    );
    if let (Ok(q), Ok(k), Ok(v)) = ad {
        return Some(Tensor::from_primitive::<Ad>(tracked(dims, q, k, v)));
    }
    let plain = (
        q.clone().try_into_primitive::<Flex>(),
        k.clone().try_into_primitive::<Flex>(),
        v.clone().try_into_primitive::<Flex>(),
    );
    if let (Ok(q), Ok(k), Ok(v)) = plain {
        let (out, _) = forward(dims, &values(&q), &values(&k), &values(&v));
        return Some(Tensor::from_primitive::<Flex>(out));
    }
    None
}

fn tracked(dims: Dims, q: AdTensor, k: AdTensor, v: AdTensor) -> AdTensor {
    let (q, gq) = q.into_parts();
    let (k, gk) = k.into_parts();
    let (v, gv) = v.into_parts();
    match Attention
        .prepare::<NoCheckpointing>([gq, gk, gv])
        .compute_bound()
        .stateful()
    {
        OpsKind::Tracked(prep) => {
            let (out, p) = forward(dims, &values(&q), &values(&k), &values(&v));
            prep.finish(Arc::new(Saved { dims, q, k, v, p }), out)
        }
        OpsKind::UnTracked(prep) => {
            prep.finish(forward(dims, &values(&q), &values(&k), &values(&v)).0)
        }
    }
}

/// The output `[B, Tq, D]` and the weights `P` `[B, heads, Tq, Tk]`.
fn forward(dims: Dims, q: &[f32], k: &[f32], v: &[f32]) -> (FlexTensor, Vec<f32>) {
    let Dims {
        b,
        tq,
        tk,
        d,
        heads,
    } = dims;
    let mut out = vec![0.0_f32; b * tq * d];
    let mut p = vec![0.0_f32; b * heads * tq * tk];
    let rows = dims.rows_per_task();
    out.par_chunks_mut(rows * tq * d)
        .zip(p.par_chunks_mut(rows * heads * tq * tk))
        .enumerate()
        .for_each(|(task, (out, p))| {
            let r0 = task * rows;
            let n = out.len() / (tq * d);
            vectorised(Forward {
                dims,
                q: &q[r0 * tq * d..][..n * tq * d],
                k: &k[r0 * tk * d..][..n * tk * d],
                v: &v[r0 * tk * d..][..n * tk * d],
                out,
                p,
            });
        });
    (tensor(out, vec![b, tq, d]), p)
}

/// Forward over a run of whole batch rows (slices start at the first row).
struct Forward<'a> {
    dims: Dims,
    q: &'a [f32],
    k: &'a [f32],
    v: &'a [f32],
    out: &'a mut [f32],
    p: &'a mut [f32],
}

impl Kernel for Forward<'_> {
    #[inline(always)]
    fn run(self) {
        let Self {
            dims,
            q,
            k,
            v,
            out,
            p,
        } = self;
        let Dims {
            tq, tk, d, heads, ..
        } = dims;
        let dk = dims.dk();
        #[allow(clippy::cast_precision_loss)] // a head width
        let scale = (dk as f32).sqrt().recip();
        let n = out.len() / (tq * d);
        for r in 0..n {
            let (qr, kr, vr) = (
                &q[r * tq * d..][..tq * d],
                &k[r * tk * d..][..tk * d],
                &v[r * tk * d..][..tk * d],
            );
            for h in 0..heads {
                let c = h * dk;
                for i in 0..tq {
                    let qi = &qr[i * d + c..][..dk];
                    let pi = &mut p[((r * heads + h) * tq + i) * tk..][..tk];
                    let mut max = f32::NEG_INFINITY;
                    for (j, pij) in pi.iter_mut().enumerate() {
                        let kj = &kr[j * d + c..][..dk];
                        let s = scale * qi.iter().zip(kj).map(|(a, b)| a * b).sum::<f32>();
                        *pij = s;
                        max = max.max(s);
                    }
                    let mut sum = 0.0_f32;
                    for pij in pi.iter_mut() {
                        *pij = (*pij - max).exp();
                        sum += *pij;
                    }
                    let inv = sum.recip();
                    let oi = &mut out[(r * tq + i) * d + c..][..dk];
                    for (j, pij) in pi.iter_mut().enumerate() {
                        *pij *= inv;
                        let vj = &vr[j * d + c..][..dk];
                        for (o, &x) in oi.iter_mut().zip(vj) {
                            *o += *pij * x;
                        }
                    }
                }
            }
        }
    }
}

/// The operation's backward step.
#[derive(Debug)]
struct Attention;

impl Backward<Flex, 3> for Attention {
    type State = Arc<Saved>;

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [pq, pk, pv] = ops.parents;
        let dout = grads.consume::<Flex>(&ops.node);
        let s = &*ops.state;
        let (dq, dk, dv) = backward(s, &values(&dout));
        let Dims { b, tq, tk, d, .. } = s.dims;
        if let Some(node) = pq {
            grads.register::<Flex>(node.id, tensor(dq, vec![b, tq, d]));
        }
        if let Some(node) = pk {
            grads.register::<Flex>(node.id, tensor(dk, vec![b, tk, d]));
        }
        if let Some(node) = pv {
            grads.register::<Flex>(node.id, tensor(dv, vec![b, tk, d]));
        }
    }
}

/// `(dQ, dK, dV)`.
fn backward(s: &Saved, dout: &[f32]) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let Dims {
        b,
        tq,
        tk,
        d,
        heads,
    } = s.dims;
    let mut dq = vec![0.0_f32; b * tq * d];
    let mut dk = vec![0.0_f32; b * tk * d];
    let mut dv = vec![0.0_f32; b * tk * d];
    let rows = s.dims.rows_per_task();
    let (q, k, v) = (values(&s.q), values(&s.k), values(&s.v));
    dq.par_chunks_mut(rows * tq * d)
        .zip(dk.par_chunks_mut(rows * tk * d))
        .zip(dv.par_chunks_mut(rows * tk * d))
        .enumerate()
        .for_each(|(task, ((dq, dk), dv))| {
            let r0 = task * rows;
            let n = dq.len() / (tq * d);
            vectorised(BackwardPass {
                dims: s.dims,
                q: &q[r0 * tq * d..][..n * tq * d],
                k: &k[r0 * tk * d..][..n * tk * d],
                v: &v[r0 * tk * d..][..n * tk * d],
                p: &s.p[r0 * heads * tq * tk..][..n * heads * tq * tk],
                dout: &dout[r0 * tq * d..][..n * tq * d],
                dq,
                dk,
                dv,
            });
        });
    (dq, dk, dv)
}

/// Backward over a run of whole batch rows (slices start at the first row).
struct BackwardPass<'a> {
    dims: Dims,
    q: &'a [f32],
    k: &'a [f32],
    v: &'a [f32],
    p: &'a [f32],
    dout: &'a [f32],
    dq: &'a mut [f32],
    dk: &'a mut [f32],
    dv: &'a mut [f32],
}

impl Kernel for BackwardPass<'_> {
    #[inline(always)]
    fn run(self) {
        let Self {
            dims,
            q,
            k,
            v,
            p,
            dout,
            dq,
            dk,
            dv,
        } = self;
        let Dims {
            tq, tk, d, heads, ..
        } = dims;
        let dkw = dims.dk();
        #[allow(clippy::cast_precision_loss)] // a head width
        let scale = (dkw as f32).sqrt().recip();
        let n = dq.len() / (tq * d);
        let mut ds = vec![0.0_f32; tk];
        for r in 0..n {
            let (qr, kr, vr, gr) = (
                &q[r * tq * d..][..tq * d],
                &k[r * tk * d..][..tk * d],
                &v[r * tk * d..][..tk * d],
                &dout[r * tq * d..][..tq * d],
            );
            let dqr = &mut dq[r * tq * d..][..tq * d];
            let dkr = &mut dk[r * tk * d..][..tk * d];
            let dvr = &mut dv[r * tk * d..][..tk * d];
            for h in 0..heads {
                let c = h * dkw;
                for i in 0..tq {
                    let pi = &p[((r * heads + h) * tq + i) * tk..][..tk];
                    let gi = &gr[i * d + c..][..dkw];
                    // dP_ij = dO_i · V_j, and rowsum(P ⊙ dP)
                    let mut dot = 0.0_f32;
                    for (j, dsj) in ds.iter_mut().enumerate() {
                        let vj = &vr[j * d + c..][..dkw];
                        let dp = gi.iter().zip(vj).map(|(a, b)| a * b).sum::<f32>();
                        *dsj = dp;
                        dot += pi[j] * dp;
                    }
                    let qi = &qr[i * d + c..][..dkw];
                    let dqi = &mut dqr[i * d + c..][..dkw];
                    for j in 0..tk {
                        let dsj = scale * pi[j] * (ds[j] - dot);
                        let kj = &kr[j * d + c..][..dkw];
                        for (o, &x) in dqi.iter_mut().zip(kj) {
                            *o += dsj * x;
                        }
                        let dkj = &mut dkr[j * d + c..][..dkw];
                        for (o, &x) in dkj.iter_mut().zip(qi) {
                            *o += dsj * x;
                        }
                        let dvj = &mut dvr[j * d + c..][..dkw];
                        for (o, &x) in dvj.iter_mut().zip(gi) {
                            *o += pi[j] * x;
                        }
                    }
                }
            }
        }
    }
}
