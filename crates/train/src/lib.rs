//! # vservo-train
//!
//! The training toolkit both burn crates use (`vservo-learn`'s predictors, `vservo-detect`'s
//! DETR), written once; neither of them knows the other.
//!
//! - **Data parallelism**: burn-flex's kernels leave the second core idle much of a step, so a
//!   batch is split over `R` single-threaded rayon pools ([`replica_pools`]), each replica
//!   forking the model (its own autodiff graph) and returning its gradients, which
//!   [`accumulate`] sums parameter by parameter into one set.
//! - **Clipping by one global norm**: [`grad_norm`] is `‖g‖₂` over every tensor of several
//!   gradient groups together (`√Σ‖gᵢ‖²`, PyTorch's `clip_grad_norm_`, not burn's per-tensor
//!   clipping), and [`scale`] multiplies a group by `min(1, c/‖g‖)`.
//! - **Exact resume**: the optimizer's state is keyed by parameter ids, which a fresh module
//!   draws anew; [`param_ids`] lists a module's float parameter ids in visiting order, and
//!   [`SetIds`] gives a fresh module the ids a checkpoint recorded.

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::optim::GradientsParams;
use burn::tensor::Tensor;

/// One single-threaded rayon pool per replica, named `{name}-replica-{i}`; none for one
/// replica (it runs on the caller's pool).
///
/// # Errors
/// When the system cannot start a pool's thread.
pub fn replica_pools(
    replicas: usize,
    name: &str,
) -> Result<Vec<rayon::ThreadPool>, rayon::ThreadPoolBuildError> {
    if replicas <= 1 {
        return Ok(Vec::new());
    }
    (0..replicas)
        .map(|i| {
            let name = format!("{name}-replica-{i}");
            rayon::ThreadPoolBuilder::new()
                .num_threads(1)
                .thread_name(move |_| name.clone())
                .build()
        })
        .collect()
}

/// Adds `from`'s gradient of every parameter of `model` to `into`'s (a parameter `into` has
/// no gradient for takes `from`'s).
pub fn accumulate<M: Module>(model: &M, into: &mut GradientsParams, from: GradientsParams) {
    model.visit(&mut Accumulate { into, from });
}

struct Accumulate<'a> {
    into: &'a mut GradientsParams,
    from: GradientsParams,
}

impl ModuleVisitor for Accumulate<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.from.remove::<D>(param.id) {
            let sum = match self.into.remove::<D>(param.id) {
                Some(a) => a + g,
                None => g,
            };
            self.into.register(param.id, sum);
        }
    }
}

/// `‖g‖₂` over the gradients of `model`'s parameters in all `groups` together.
pub fn grad_norm<M: Module>(model: &M, groups: &[&GradientsParams]) -> f64 {
    let mut sum = 0.0;
    for grads in groups {
        let mut v = SqNorm { grads, sum: 0.0 };
        model.visit(&mut v);
        sum += v.sum;
    }
    sum.sqrt()
}

struct SqNorm<'a> {
    grads: &'a GradientsParams,
    sum: f64,
}

impl ModuleVisitor for SqNorm<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.get::<D>(param.id) {
            self.sum += f64::from(g.powi_scalar(2).sum().into_scalar::<f32>());
        }
    }
}

/// Multiplies the gradients of `model`'s parameters in `grads` by `factor`.
pub fn scale<M: Module>(model: &M, grads: &mut GradientsParams, factor: f32) {
    model.visit(&mut Scale { grads, factor });
}

struct Scale<'a> {
    grads: &'a mut GradientsParams,
    factor: f32,
}

impl ModuleVisitor for Scale<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.remove::<D>(param.id) {
            self.grads.register(param.id, g.mul_scalar(self.factor));
        }
    }
}

/// The ids of `model`'s float parameters, in visiting order.
pub fn param_ids<M: Module>(model: &M) -> Vec<ParamId> {
    let mut ids = ParamIds(Vec::new());
    model.visit(&mut ids);
    ids.0
}

struct ParamIds(Vec<ParamId>);

impl ModuleVisitor for ParamIds {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.0.push(param.id);
    }
}

/// Gives the float parameters of a module the ids it yields, in visiting order
/// (`module.map(&mut SetIds(ids.iter()))`); parameters past its end keep theirs.
pub struct SetIds<'a>(pub std::slice::Iter<'a, u64>);

impl ModuleMapper for SetIds<'_> {
    fn map_float<const D: usize>(&mut self, mut param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        if let Some(&id) = self.0.next() {
            param.id = ParamId::from(id);
        }
        param
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::{Linear, LinearConfig};
    use burn::tensor::Device;

    fn linear() -> (Linear, Device) {
        let dev = Device::default().autodiff();
        (LinearConfig::new(3, 2).init(&dev), dev)
    }

    fn grads_of(l: &Linear, dev: &Device, k: f32) -> GradientsParams {
        let x = Tensor::<2>::ones([1, 3], dev).mul_scalar(k);
        GradientsParams::from_grads(l.forward(x).sum().backward(), l)
    }

    #[test]
    fn accumulated_gradients_are_the_sum_and_the_norm_is_global() {
        let (l, dev) = linear();
        let (a, b) = (grads_of(&l, &dev, 1.0), grads_of(&l, &dev, 2.0));
        // d(sum(Wx + b))/dW = x for each output: ones (k = 1) and twos (k = 2); db = 1
        let na = grad_norm(&l, &[&a]);
        assert!((na - (6.0f64 + 2.0).sqrt()).abs() < 1e-6, "{na}");
        let nb = grad_norm(&l, &[&b]);
        assert!((nb - (24.0f64 + 2.0).sqrt()).abs() < 1e-6, "{nb}");
        // two groups together: √(‖a‖² + ‖b‖²)
        let both = grad_norm(&l, &[&a, &b]);
        assert!((both - (na * na + nb * nb).sqrt()).abs() < 1e-6);
        let mut sum = GradientsParams::new();
        accumulate(&l, &mut sum, a);
        accumulate(&l, &mut sum, b);
        // W: 3s, b: 2s
        let n = grad_norm(&l, &[&sum]);
        assert!((n - (6.0f64 * 9.0 + 2.0 * 4.0).sqrt()).abs() < 1e-5, "{n}");
        scale(&l, &mut sum, 0.5);
        let half = grad_norm(&l, &[&sum]);
        assert!((half - n / 2.0).abs() < 1e-5, "{half}");
    }

    #[test]
    fn ids_round_trip_onto_a_fresh_module() {
        let (a, _) = linear();
        let (b, _) = linear();
        let ids: Vec<u64> = param_ids(&a).iter().map(|i| i.val()).collect();
        assert_eq!(ids.len(), 2);
        assert_ne!(param_ids(&b), param_ids(&a));
        let b = b.map(&mut SetIds(ids.iter()));
        assert_eq!(param_ids(&b), param_ids(&a));
    }

    #[test]
    fn one_replica_needs_no_pool() {
        assert!(replica_pools(1, "t").unwrap().is_empty());
        let p = replica_pools(2, "t").unwrap();
        assert_eq!(p.len(), 2);
        assert_eq!(p[0].current_num_threads(), 1);
    }
}
