//! Operations of our own in burn's autodiff graph on the burn-flex CPU backend, each with
//! its backward pass written out: the fused (Bi)LSTM ([`lstm`]), the KAN layers' B-spline
//! bases ([`bspline`]), the transformer's multi-head attention ([`attention`]) and GELU
//! ([`gelu`]).
//!
//! Why: through burn's tensor API these are tens to hundreds of small operations per
//! training step, each with an allocation, a graph node and a backward closure, and that
//! bookkeeping, not arithmetic, was where burn spent its BiLSTM-KAN training step (2-3× PyTorch's).
//! burn 0.22 lets a crate register an operation on the primitive tensors
//! (`burn::backend::autodiff::ops::Backward`); no crate provides these. Each entry point
//! returns `None` where it does not apply (another backend, a checkpointing autodiff, a
//! float type other than f32), and the caller keeps its tensor-API path, which the tests use
//! as the reference.

pub(crate) mod attention;
pub(crate) mod bspline;
pub(crate) mod gelu;
pub(crate) mod lstm;

use std::borrow::Cow;

use burn::backend::autodiff::checkpoint::strategy::NoCheckpointing;
use burn::backend::flex::FlexTensor;
use burn::backend::{Autodiff, Flex};
use burn::tensor::TensorData;

/// The autodiff backend these operations register on (`Device::default().autodiff()`).
type Ad = Autodiff<Flex, NoCheckpointing>;
type AdTensor = <Ad as burn::backend::BackendTypes>::FloatTensorPrimitive;

fn tensor(v: Vec<f32>, shape: Vec<usize>) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(v, shape))
}

/// The values of an f32 tensor in row-major order (a copy only for a strided view).
fn values(t: &FlexTensor) -> Cow<'_, [f32]> {
    match t.as_slice::<f32>() {
        Some(s) => Cow::Borrowed(s),
        None => {
            let n = t.layout().num_elements();
            Cow::Owned(t.to_contiguous().storage::<f32>()[..n].to_vec())
        }
    }
}

/// An element-wise loop compiled for the CPU's widest vectors: [`vectorised`] calls
/// [`Kernel::run`] inside `pulp`'s run-time dispatch, where (every `run` is
/// `#[inline(always)]`) it is inlined into a function built with AVX2 + FMA and
/// auto-vectorised. A closure would not do: it stays a function of its own, compiled for the
/// SSE2 baseline.
trait Kernel {
    fn run(self);
}

fn vectorised<K: Kernel>(k: K) {
    struct Op<K>(K);
    impl<K: Kernel> pulp::WithSimd for Op<K> {
        type Output = ();
        #[inline(always)]
        fn with_simd<S: pulp::Simd>(self, _: S) {
            self.0.run();
        }
    }
    pulp::Arch::new().dispatch(Op(k));
}
