//! The KAN layers' B-spline bases ([`crate::kan::KanLinear::b_splines`]) as one operation,
//! with the derivative with respect to the input written out.
//!
//! For an input `x` with knots `t_0 < … < t_{n−1}` and degree `k` (`spline_order`), the
//! Cox–de Boor recursion
//!
//! ```text
//! B_{c,0}(x) = [t_c ≤ x < t_{c+1}]
//! B_{c,p}(x) = (x − t_c)/(t_{c+p} − t_c) · B_{c,p−1}(x) + (t_{c+p+1} − x)/(t_{c+p+1} − t_{c+1}) · B_{c+1,p−1}(x)
//! ```
//!
//! gives the `C = n − k − 1` bases; the backward pass uses the derivative identity
//!
//! ```text
//! B'_{c,k}(x) = k · ( B_{c,k−1}(x)/(t_{c+k} − t_c) − B_{c+1,k−1}(x)/(t_{c+k+1} − t_{c+1}) )
//! ```
//!
//! (de Boor, *A Practical Guide to Splines*, ch. X), which is what autodiff through the
//! recursion computes, with the degree-`k − 1` bases recomputed from the kept input. The
//! knots are constants (the grid is not trained; a grid that requires a gradient is left to
//! the tensor path). Through burn's tensor API the recursion is ~40 operations on
//! `[B, in, n]` tensors per layer; here it is one pass per input over the batch, vectorised.
//! Equal to the tensor path in value and input gradient to 1e-5 (tests below).

use std::sync::Arc;

use burn::backend::Flex;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::tensor::{DType, Tensor};

use super::{Ad, Kernel, tensor, values, vectorised};

/// Knots of every input and the reciprocal spans the recursion divides by.
#[derive(Debug)]
struct Knots {
    n_in: usize,
    /// knots per input
    n: usize,
    degree: usize,
    /// `[in, n]`
    t: Vec<f32>,
}

impl Knots {
    /// Number of bases per input, `C = n − k − 1`.
    fn count(&self) -> usize {
        self.n - self.degree - 1
    }

    /// Degree-`p` bases of input `i` at `x` (one value per batch row), `[n − 1 − p, B]`
    /// row-major, written into `basis` (length ≥ `(n − 1)·B`).
    #[inline(always)]
    fn bases(&self, i: usize, x: &[f32], p: usize, basis: &mut [f32]) {
        let t = &self.t[i * self.n..(i + 1) * self.n];
        let b = x.len();
        for c in 0..self.n - 1 {
            let (lo, hi) = (t[c], t[c + 1]);
            for (v, &xv) in basis[c * b..(c + 1) * b].iter_mut().zip(x) {
                *v = f32::from(u8::from(lo <= xv && xv < hi));
            }
        }
        for q in 1..=p {
            for c in 0..self.n - 1 - q {
                let (tc, tr) = (t[c], t[c + q + 1]);
                let il = (t[c + q] - tc).recip();
                let ir = (tr - t[c + 1]).recip();
                let (cur, next) = basis[c * b..(c + 2) * b].split_at_mut(b);
                for ((v, nx), &xv) in cur.iter_mut().zip(next.iter()).zip(x) {
                    *v = (xv - tc) * il * *v + (tr - xv) * ir * *nx;
                }
            }
        }
    }
}

/// `x` `[B, in]` → bases `[B, in, C]` on the knots `grid` `[in, n]` of degree `degree`;
/// `None` where the operation does not apply (see the module doc).
pub(crate) fn bases(x: &Tensor<2>, grid: &Tensor<2>, degree: usize) -> Option<Tensor<3>> {
    if x.dtype() != DType::F32 || grid.is_require_grad() {
        return None;
    }
    let [n_in, n] = grid.dims();
    if n < degree + 2 || x.dims()[1] != n_in {
        return None;
    }
    let knots = Knots {
        n_in,
        n,
        degree,
        t: grid.clone().into_data().try_into_vec::<f32>().ok()?,
    };
    if let Ok(x) = x.clone().try_into_primitive::<Ad>() {
        let (xp, guard) = x.into_parts();
        let out = match BasesOp
            .prepare::<NoCheckpointing>([guard])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let out = forward(&knots, &values(&xp));
                prep.finish(Arc::new((knots, xp)), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(forward(&knots, &values(&xp))),
        };
        return Some(Tensor::from_primitive::<Ad>(out));
    }
    let x = x.clone().try_into_primitive::<Flex>().ok()?;
    Some(Tensor::from_primitive::<Flex>(forward(&knots, &values(&x))))
}

fn forward(k: &Knots, x: &[f32]) -> FlexTensor {
    let b = x.len() / k.n_in;
    let mut out = vec![0.0_f32; b * k.n_in * k.count()];
    vectorised(Forward {
        k,
        x,
        out: &mut out,
    });
    tensor(out, vec![b, k.n_in, k.count()])
}

struct Forward<'a> {
    k: &'a Knots,
    x: &'a [f32],
    out: &'a mut [f32],
}

impl Kernel for Forward<'_> {
    #[inline(always)]
    fn run(self) {
        let Self { k, x, out } = self;
        let b = x.len() / k.n_in;
        let c = k.count();
        let mut col = vec![0.0_f32; b];
        let mut basis = vec![0.0_f32; (k.n - 1) * b];
        for i in 0..k.n_in {
            for (r, v) in col.iter_mut().enumerate() {
                *v = x[r * k.n_in + i];
            }
            k.bases(i, &col, k.degree, &mut basis);
            for r in 0..b {
                let dst = &mut out[(r * k.n_in + i) * c..][..c];
                for (j, v) in dst.iter_mut().enumerate() {
                    *v = basis[j * b + r];
                }
            }
        }
    }
}

/// `∂L/∂x[r, i] = Σ_c ∂L/∂B[r, i, c] · B'_c(x[r, i])`.
fn backward(k: &Knots, x: &[f32], dout: &[f32]) -> Vec<f32> {
    let mut dx = vec![0.0_f32; x.len()];
    if k.degree > 0 {
        vectorised(BackwardPass {
            k,
            x,
            dout,
            dx: &mut dx,
        });
    }
    dx
}

struct BackwardPass<'a> {
    k: &'a Knots,
    x: &'a [f32],
    dout: &'a [f32],
    dx: &'a mut [f32],
}

impl Kernel for BackwardPass<'_> {
    #[inline(always)]
    fn run(self) {
        let Self { k, x, dout, dx } = self;
        let b = x.len() / k.n_in;
        let c = k.count();
        let p = k.degree;
        let mut col = vec![0.0_f32; b];
        let mut basis = vec![0.0_f32; (k.n - 1) * b];
        let mut acc = vec![0.0_f32; b];
        #[allow(clippy::cast_precision_loss)] // the degree is a small integer
        let pf = p as f32;
        for i in 0..k.n_in {
            for (r, v) in col.iter_mut().enumerate() {
                *v = x[r * k.n_in + i];
            }
            k.bases(i, &col, p - 1, &mut basis);
            let t = &k.t[i * k.n..(i + 1) * k.n];
            acc.fill(0.0);
            for j in 0..c {
                let il = pf * (t[j + p] - t[j]).recip();
                let ir = pf * (t[j + p + 1] - t[j + 1]).recip();
                let (lo, hi) = (&basis[j * b..(j + 1) * b], &basis[(j + 1) * b..(j + 2) * b]);
                for r in 0..b {
                    acc[r] += dout[(r * k.n_in + i) * c + j] * (lo[r] * il - hi[r] * ir);
                }
            }
            for (r, a) in acc.iter().enumerate() {
                dx[r * k.n_in + i] = *a;
            }
        }
    }
}

#[derive(Debug)]
struct BasesOp;

impl Backward<Flex, 1> for BasesOp {
    type State = Arc<(Knots, FlexTensor)>;

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [parent] = ops.parents;
        let dout = grads.consume::<Flex>(&ops.node);
        if let Some(node) = parent {
            let (knots, x) = &*ops.state;
            let shape = x.layout().shape().to_vec();
            let dx = backward(knots, &values(x), &values(&dout));
            grads.register::<Flex>(node.id, tensor(dx, shape));
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use burn::tensor::{Device, Distribution, Tensor};

    use crate::kan::KanLinearConfig;
    use crate::testing::max_rel;

    #[test]
    fn bases_and_input_gradient_equal_the_tensor_path() {
        let dev = Device::default().autodiff();
        for (grid, order) in [(5, 3), (3, 1), (7, 2), (4, 0)] {
            let layer = KanLinearConfig::new(6, 4)
                .with_grid_size(grid)
                .with_spline_order(order)
                .init(&dev);
            // inside, on and outside the grid [-1, 1]
            let x: Tensor<2> =
                Tensor::random([37, 6], Distribution::Normal(0.0, 1.2), &dev).require_grad();
            let want = layer.b_splines_tensor_ops(x.clone());
            let got = super::bases(&x, &layer.grid.val(), order).unwrap();
            assert!(
                max_rel(want.clone(), got.clone()) < 1e-5,
                "grid {grid} order {order}"
            );
            if order == 0 {
                continue; // piecewise constant: no gradient on either path
            }
            let w: Tensor<3> = Tensor::random(want.dims(), Distribution::Normal(0.0, 1.0), &dev);
            let ga = (want * w.clone()).sum().backward();
            let gb = (got * w).sum().backward();
            let r = max_rel(x.grad(&ga).unwrap(), x.grad(&gb).unwrap());
            assert!(
                r < 1e-5,
                "grid {grid} order {order}: input gradient differs by {r}"
            );
        }
    }

    #[test]
    fn plain_tensors_take_it_too() {
        let dev = Device::default();
        let layer = KanLinearConfig::new(3, 2).init(&dev);
        let x: Tensor<2> = Tensor::random([5, 3], Distribution::Normal(0.0, 1.0), &dev);
        let got = super::bases(&x, &layer.grid.val(), layer.spline_order).unwrap();
        assert!(max_rel(layer.b_splines_tensor_ops(x), got) < 1e-5);
    }
}
