//! GELU as one operation with its derivative written out:
//!
//! ```text
//! y  = x Φ(x) = ½ x (1 + erf(x/√2))
//! y' = Φ(x) + x φ(x),   φ(x) = e^{−x²/2} / √(2π)
//! ```
//!
//! Why by hand: burn-flex evaluates `erf` (and, in the backward pass, `exp`) with libm, one
//! scalar call per element, and burn's GELU is several tensor operations each way; in an MLP
//! head's training step that was 7 % of the time (perf, lstm-mlp, batch 256). Here it is one
//! vectorised pass each way, with [`crate::kernels`]' branch-free `erf` (Abramowitz & Stegun
//! 7.1.26, |error| ≤ 1.5e-7) and `exp`, the same functions the single-window evaluator uses.
//! Equal to burn's `gelu` in value and input gradient to 1e-6 (tests below).

use std::sync::Arc;

use burn::backend::Flex;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::tensor::{DType, Tensor};

use super::{Ad, Kernel, tensor, values, vectorised};
use crate::kernels::{self, erf, exp};

/// `GELU(x)` element-wise: this operation on burn-flex f32 tensors, burn's `gelu` elsewhere.
pub(crate) fn gelu<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    fused(&x).unwrap_or_else(|| burn::tensor::activation::gelu(x))
}

/// The operation, `None` where it does not apply (another backend or float type).
fn fused<const D: usize>(x: &Tensor<D>) -> Option<Tensor<D>> {
    if x.dtype() == DType::F32 {
        if let Ok(p) = x.clone().try_into_primitive::<Ad>() {
            let (xp, guard) = p.into_parts();
            let out = match GeluOp
                .prepare::<NoCheckpointing>([guard])
                .compute_bound()
                .stateful()
            {
                OpsKind::Tracked(prep) => {
                    let y = forward(&xp);
                    prep.finish(Arc::new(xp), y)
                }
                OpsKind::UnTracked(prep) => prep.finish(forward(&xp)),
            };
            return Some(Tensor::from_primitive::<Ad>(out));
        }
        if let Ok(p) = x.clone().try_into_primitive::<Flex>() {
            return Some(Tensor::from_primitive::<Flex>(forward(&p)));
        }
    }
    None
}

fn forward(x: &FlexTensor) -> FlexTensor {
    let xv = values(x);
    let mut y = vec![0.0_f32; xv.len()];
    vectorised(Forward { x: &xv, y: &mut y });
    tensor(y, x.layout().shape().to_vec())
}

struct Forward<'a> {
    x: &'a [f32],
    y: &'a mut [f32],
}

impl Kernel for Forward<'_> {
    #[inline(always)]
    fn run(self) {
        for (y, &x) in self.y.iter_mut().zip(self.x) {
            *y = kernels::gelu(x);
        }
    }
}

struct BackwardPass<'a> {
    x: &'a [f32],
    dy: &'a [f32],
    dx: &'a mut [f32],
}

impl Kernel for BackwardPass<'_> {
    #[inline(always)]
    fn run(self) {
        // 1/√(2π)
        const INV_SQRT_2PI: f32 = 0.398_942_3;
        for ((dx, &x), &dy) in self.dx.iter_mut().zip(self.x).zip(self.dy) {
            let cdf = 0.5 * (1.0 + erf(x / std::f32::consts::SQRT_2));
            let pdf = INV_SQRT_2PI * exp(-0.5 * x * x);
            *dx = dy * (cdf + x * pdf);
        }
    }
}

#[derive(Debug)]
struct GeluOp;

impl Backward<Flex, 1> for GeluOp {
    type State = Arc<FlexTensor>;

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [parent] = ops.parents;
        let dout = grads.consume::<Flex>(&ops.node);
        if let Some(node) = parent {
            let x = &*ops.state;
            let xv = values(x);
            let mut dx = vec![0.0_f32; xv.len()];
            vectorised(BackwardPass {
                x: &xv,
                dy: &values(&dout),
                dx: &mut dx,
            });
            grads.register::<Flex>(node.id, tensor(dx, x.layout().shape().to_vec()));
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use burn::tensor::{Device, Distribution, Tensor};

    use crate::testing::max_rel;

    #[test]
    fn value_and_input_gradient_equal_burns() {
        let dev = Device::default().autodiff();
        // tails, the kink near 0 and an odd size
        let x: Tensor<3> =
            Tensor::random([3, 37, 5], Distribution::Normal(0.0, 3.0), &dev).require_grad();
        let want = burn::tensor::activation::gelu(x.clone());
        let got = super::fused(&x).unwrap();
        assert!(max_rel(want.clone(), got.clone()) < 1e-6);
        let w: Tensor<3> = Tensor::random([3, 37, 5], Distribution::Normal(0.0, 1.0), &dev);
        let ga = (want * w.clone()).sum().backward();
        let gb = (got * w).sum().backward();
        let r = max_rel(x.grad(&ga).unwrap(), x.grad(&gb).unwrap());
        assert!(r < 1e-6, "input gradient differs by {r}");
    }

    #[test]
    fn plain_tensors_take_it_too() {
        let dev = Device::default();
        let x: Tensor<2> = Tensor::random([4, 9], Distribution::Normal(0.0, 2.0), &dev);
        let got = super::fused(&x).unwrap();
        assert!(max_rel(burn::tensor::activation::gelu(x), got) < 1e-6);
    }
}
