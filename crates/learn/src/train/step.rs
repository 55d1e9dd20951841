//! The loss of one optimiser step and its gradient: `L = mean (ŷ − y)² + L_KAN` over the batch,
//! the batch optionally split over data-parallel replicas (module doc of [`super`]).

use burn::module::Module;
use burn::optim::GradientsParams;
use burn::tensor::Device;

use super::TrainConfig;
use super::batches::HostSet;
use crate::error::{Error, Result};
use crate::models::Predictor;

/// One single-threaded rayon pool per replica; none for one replica (it runs on the caller's
/// pool).
///
/// # Errors
/// When a pool cannot be built.
pub fn replica_pools(replicas: usize) -> Result<Vec<rayon::ThreadPool>> {
    vservo_train::replica_pools(replicas, "learn").map_err(|e| Error::InvalidConfig {
        field: "replicas",
        value: format!("{replicas} ({e})"),
        expected: "a thread pool per replica",
    })
}

/// One step's training MSE and the gradient of its loss (MSE plus the KAN regularisation),
/// the windows `idx` split over `pools` ([`TrainConfig::replicas`]); no pools: the whole
/// batch on the calling thread.
pub fn step_grads(
    model: &Predictor,
    set: &HostSet,
    idx: &[usize],
    cfg: &TrainConfig,
    pools: &[rayon::ThreadPool],
    device: &Device,
) -> (f64, GradientsParams) {
    let replica = |model: &Predictor, idx: &[usize], weight: f32| {
        let (x, y) = set.batch(idx, device);
        let mse = (model.forward(x) - y).powi_scalar(2).mean();
        let loss = match model.regularization_loss(cfg.kan_lambda_act, cfg.kan_lambda_ent) {
            Some(r) => mse.clone() + r,
            None => mse.clone(),
        };
        let loss = if weight == 1.0 {
            loss
        } else {
            loss.mul_scalar(weight)
        };
        let grads = GradientsParams::from_grads(loss.backward(), model);
        (
            f64::from(mse.into_scalar::<f32>()) * f64::from(weight),
            grads,
        )
    };
    if pools.len() <= 1 || idx.len() < 2 {
        return replica(model, idx, 1.0);
    }
    let per = idx.len().div_ceil(pools.len());
    let n = idx.len() as f32;
    let parts: Vec<(f64, GradientsParams)> = std::thread::scope(|scope| {
        let handles: Vec<_> = pools
            .iter()
            .zip(idx.chunks(per))
            .map(|(pool, sub)| {
                let replica = &replica;
                scope.spawn(move || {
                    pool.install(|| {
                        // fresh autodiff leaves: each replica records its own graph
                        let m = model.clone().fork(device);
                        replica(&m, sub, sub.len() as f32 / n)
                    })
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
            .collect()
    });
    let mut mse = 0.0;
    let mut acc = GradientsParams::new();
    for (m, g) in parts {
        mse += m;
        vservo_train::accumulate(model, &mut acc, g);
    }
    (mse, acc)
}
