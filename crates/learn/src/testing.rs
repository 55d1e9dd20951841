//! Helpers the unit tests share: comparing two computations of the same tensor, and every
//! parameter's gradient of a module.

use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::{Gradients, Tensor};

/// `max |a − b| / max(max |b|, 10⁻³)`: the largest difference relative to the reference `b`.
pub(crate) fn max_rel<const D: usize>(a: Tensor<D>, b: Tensor<D>) -> f32 {
    let scale = b.clone().abs().max().into_scalar::<f32>().max(1e-3);
    (a - b).abs().max().into_scalar::<f32>() / scale
}

/// The gradient of every float parameter of `m`, flattened, in visiting order.
///
/// # Panics
/// If a parameter has no gradient in `grads`.
pub(crate) fn param_grads<M: Module>(m: &M, grads: &Gradients) -> Vec<Tensor<1>> {
    struct Collect<'a> {
        grads: &'a Gradients,
        out: Vec<Tensor<1>>,
    }
    impl ModuleVisitor for Collect<'_> {
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            #[allow(clippy::expect_used)]
            let g = p
                .val()
                .grad(self.grads)
                .expect("a parameter without gradient");
            let n = g.shape().num_elements();
            self.out.push(g.reshape([n]));
        }
    }
    let mut c = Collect {
        grads,
        out: Vec::new(),
    };
    m.visit(&mut c);
    c.out
}
