//! Test-set evaluation of trained models and baselines: per-horizon metrics, parameter
//! count, training time, inference latency, and one predicted-vs-true series for plots.

use std::time::Instant;

use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use crate::baselines::Baseline;
use crate::data::{Dataset, Prepared, WindowSet, prepare};
use crate::error::{Error, Result};
use crate::metrics::{HorizonMetrics, horizon_metrics};
use crate::train::{HostSet, TrainedModel, predict_positions};

/// Predicted and true positions along one test trajectory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Series {
    /// Trajectory index in the dataset.
    pub traj: usize,
    /// Its `traj_id`.
    pub traj_id: i64,
    /// Anchor times `t`, s (`[N]`).
    pub t: Vec<f64>,
    /// Observed position at the anchor, m (`[N]`).
    pub anchor: Vec<[f64; 3]>,
    /// True `p(t+h)`, m, indexed `[h−1][N]`.
    pub truth: Vec<Vec<[f64; 3]>>,
    /// Predicted `p̂(t+h)`, m, indexed `[h−1][N]`.
    pub pred: Vec<Vec<[f64; 3]>>,
}

/// Result of evaluating one predictor on the test windows.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    /// `"bilstm-kan"`, `"kalman-ca"`, …
    pub name: String,
    /// Whether this is a classical baseline.
    pub baseline: bool,
    /// Trainable parameters (0 for hold/const-*, state size for Kalman, weights for ridge).
    pub params: usize,
    /// Training time, s (0 for baselines' closed forms; fit time for Kalman/ridge is not
    /// separated).
    pub train_seconds: f64,
    /// Mean latency of one window at batch size 1, µs.
    pub latency_us: f64,
    /// Mean time per window at batch size 1024, µs.
    pub throughput_us: f64,
    /// Per-horizon test metrics.
    pub metrics: Vec<HorizonMetrics>,
    /// One test trajectory, for predicted-vs-true plots.
    pub series: Option<Series>,
}

fn series(
    ws: &WindowSet,
    pred: &[[f64; 3]],
    ds_ids: &dyn Fn(usize) -> i64,
    dt: f64,
) -> Option<Series> {
    let traj = *ws.traj.first()?;
    let idx: Vec<usize> = (0..ws.len()).filter(|&i| ws.traj[i] == traj).collect();
    let h = ws.horizon;
    Some(Series {
        traj,
        traj_id: ds_ids(traj),
        t: idx.iter().map(|&i| ws.step[i] as f64 * dt).collect(),
        anchor: idx.iter().map(|&i| ws.anchor(i)).collect(),
        truth: (0..h)
            .map(|k| idx.iter().map(|&i| ws.future[i * h + k]).collect())
            .collect(),
        pred: (0..h)
            .map(|k| idx.iter().map(|&i| pred[i * h + k]).collect())
            .collect(),
    })
}

const LATENCY_WINDOWS: usize = 64;

/// Evaluate a trained model on `prep.test`.
pub fn evaluate_model(
    tm: &TrainedModel,
    prep: &Prepared,
    ids: &dyn Fn(usize) -> i64,
    device: &Device,
) -> Result<EvalReport> {
    let ws = &prep.test;
    let st = &tm.standardizer;
    let t0 = Instant::now();
    let pred = predict_positions(&tm.model, ws, st, device, 1024)?;
    let throughput_us = t0.elapsed().as_secs_f64() * 1e6 / ws.len().max(1) as f64;
    let hs = HostSet::new(ws, st);
    let n = ws.len().min(LATENCY_WINDOWS);
    // Warm-up, then time single-window calls including the host→device copy and readback.
    let (x, _) = hs.batch(&[0], device);
    let _ = crate::kan::to_f64(tm.model.forward(x).into_data())?;
    let t1 = Instant::now();
    for i in 0..n {
        let (x, _) = hs.batch(&[i], device);
        let _ = crate::kan::to_f64(tm.model.forward(x).into_data())?;
    }
    let latency_us = t1.elapsed().as_secs_f64() * 1e6 / n.max(1) as f64;
    Ok(EvalReport {
        name: tm.model_config.name(),
        baseline: false,
        params: tm.params,
        train_seconds: tm.train_seconds,
        latency_us,
        throughput_us,
        metrics: horizon_metrics(&pred, ws, st),
        series: series(ws, &pred, ids, prep.dt),
    })
}

/// Evaluate a fitted baseline on `prep.test`.
#[must_use]
pub fn evaluate_baseline(b: &Baseline, prep: &Prepared, ids: &dyn Fn(usize) -> i64) -> EvalReport {
    let ws = &prep.test;
    let t0 = Instant::now();
    let pred = b.predict_set(ws, prep.dt);
    let per = t0.elapsed().as_secs_f64() * 1e6 / ws.len().max(1) as f64;
    let params = match b {
        Baseline::Ridge { weights, .. } => weights.len(),
        Baseline::Kalman { .. } => 2,
        _ => 0,
    };
    EvalReport {
        name: b.name().to_owned(),
        baseline: true,
        params,
        train_seconds: 0.0,
        latency_us: per,
        throughput_us: per,
        metrics: horizon_metrics(&pred, ws, &prep.standardizer),
        series: series(ws, &pred, ids, prep.dt),
    }
}

/// Re-prepare `ds` with a saved model's data options and check that it is the dataset the
/// model was trained on (same split and train statistics), so test numbers are honest.
pub fn prepare_for(tm: &TrainedModel, ds: &Dataset) -> Result<Prepared> {
    let p = prepare(ds, &tm.data_config)?;
    if p.split != tm.split {
        return Err(Error::Dataset(
            "trajectory split differs from the one the model was trained with (other dataset?)"
                .into(),
        ));
    }
    if p.standardizer != tm.standardizer {
        return Err(Error::Dataset(
            "training statistics differ from the model's (other dataset?)".into(),
        ));
    }
    Ok(p)
}

/// Load-free convenience for the CLI: prepare `ds` for `tm` and evaluate on its test part.
pub fn eval_on_dataset(tm: &TrainedModel, ds: &Dataset, device: &Device) -> Result<EvalReport> {
    let p = prepare_for(tm, ds)?;
    evaluate_model(
        tm,
        &p,
        &|i| ds.trajectories.get(i).map_or(-1, |t| t.id),
        device,
    )
}
