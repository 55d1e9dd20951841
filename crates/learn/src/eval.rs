//! Test-set evaluation of trained models and baselines: per-horizon metrics, parameter
//! count, training time, inference latency, and one predicted-vs-true series for plots.

use std::time::Instant;

use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use std::collections::{BTreeMap, HashMap};

use crate::baselines::{Baseline, fit_baselines};
use crate::data::io::check;
use crate::data::{Dataset, Prepared, Split, Standardizer, WindowSet, split_by_trajectory};
use crate::error::{Error, Result};
use crate::metrics::{HorizonMetrics, horizon_metrics};
use crate::train::TrainedModel;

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
    _device: &Device,
) -> Result<EvalReport> {
    let ws = &prep.test;
    let st = &tm.standardizer;
    let t0 = Instant::now();
    let pred = tm.predict_windows(ws)?;
    let throughput_us = t0.elapsed().as_secs_f64() * 1e6 / ws.len().max(1) as f64;
    let n = ws.len().min(LATENCY_WINDOWS);
    // Warm-up, then time the public single-window call (features, forward, readback).
    if !ws.is_empty() {
        let _ = tm.predict(ws.history(0))?;
    }
    let t1 = Instant::now();
    for i in 0..n {
        let _ = tm.predict(ws.history(i))?;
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

/// Prepares `ds` for a saved model: its training trajectories (by `traj_id`, all of which
/// `ds` must contain), its standardiser, and as test part every trajectory of `ds` that the
/// model's seeded hash split assigns to test ([`crate::data::split`]), so a model trained on
/// the first N trajectories of a file evaluates on any file that contains them.
pub fn prepare_for(tm: &TrainedModel, ds: &Dataset) -> Result<Prepared> {
    check(ds)?;
    let cfg = &tm.data_config;
    cfg.validate()?;
    let dt = ds
        .median_dt()
        .ok_or_else(|| Error::Dataset("cannot estimate the sample period".into()))?;
    if (dt - tm.dt).abs() > 1e-6 * tm.dt {
        return Err(Error::Dataset(format!(
            "rows are {dt} s apart; the model was trained on {} s",
            tm.dt
        )));
    }
    let index: HashMap<i64, usize> = ds
        .trajectories
        .iter()
        .enumerate()
        .map(|(i, t)| (t.id, i))
        .collect();
    let mut train = Vec::with_capacity(tm.train_ids.len());
    for id in &tm.train_ids {
        match index.get(id) {
            Some(&i) => train.push(i),
            None => {
                return Err(Error::Dataset(format!(
                    "the dataset lacks trajectory {id}, one the model was trained on (another \
                     dataset?)"
                )));
            }
        }
    }
    let hashed = split_by_trajectory(ds, &cfg.split)?;
    let split = Split {
        train,
        val: hashed.val,
        test: hashed.test,
    };
    let train_ws = WindowSet::build(ds, &split.train, cfg, cfg.train_stride, cfg.noise_seed)?;
    let val = WindowSet::build(ds, &split.val, cfg, 1, cfg.noise_seed.wrapping_add(1))?;
    let test = WindowSet::build(ds, &split.test, cfg, 1, cfg.noise_seed.wrapping_add(2))?;
    if train_ws.is_empty() || val.is_empty() || test.is_empty() {
        return Err(Error::Dataset(
            "train, validation or test part has no windows".into(),
        ));
    }
    // Same ids are not enough: the training windows must give the model's statistics back.
    let refit = Standardizer::fit(&train_ws, cfg.target, cfg.absolute_inputs, cfg.inputs)?;
    let close = |a: &[f64; 3], b: &[f64; 3]| {
        (0..3).all(|i| (a[i] - b[i]).abs() <= 1e-9 * (1.0 + a[i].abs().max(b[i].abs())))
    };
    let st = &tm.standardizer;
    if !close(&refit.pos_mean, &st.pos_mean)
        || !close(&refit.pos_std, &st.pos_std)
        || refit
            .target_std
            .iter()
            .zip(&st.target_std)
            .any(|(a, b)| !close(a, b))
    {
        return Err(Error::Dataset(
            "the training trajectories' statistics differ from the model's (another dataset \
             with the same trajectory ids?)"
                .into(),
        ));
    }
    Ok(Prepared {
        config: cfg.clone(),
        dt,
        train_ids: tm.train_ids.clone(),
        split,
        standardizer: tm.standardizer.clone(),
        train: train_ws,
        val,
        test,
    })
}

/// A model's test evaluation beside the five baselines fitted on the model's own training
/// trajectories and scored on the same test windows.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelEval {
    /// The model.
    pub model: EvalReport,
    /// hold, const-vel, const-acc, kalman-ca, ridge.
    pub baselines: Vec<EvalReport>,
}

/// The one-object summary `vservo learn eval --json` prints.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalSummary {
    /// Model name.
    pub model: String,
    /// Horizons `1…H`.
    pub horizons: Vec<usize>,
    /// Test RMSE per horizon, mm.
    pub rmse_mm: Vec<f64>,
    /// Baseline test RMSE per horizon, mm, by name.
    pub baselines: BTreeMap<String, Vec<f64>>,
}

impl ModelEval {
    /// The summary (RMSE per horizon, mm).
    #[must_use]
    pub fn summary(&self) -> EvalSummary {
        let rmse = |r: &EvalReport| r.metrics.iter().map(|m| m.rmse_mm).collect();
        EvalSummary {
            model: self.model.name.clone(),
            horizons: self.model.metrics.iter().map(|m| m.h).collect(),
            rmse_mm: rmse(&self.model),
            baselines: self
                .baselines
                .iter()
                .map(|b| (b.name.clone(), rmse(b)))
                .collect(),
        }
    }
}

/// Evaluates a saved model on `ds` ([`prepare_for`]) with the baselines beside it.
pub fn eval_on_dataset(tm: &TrainedModel, ds: &Dataset, device: &Device) -> Result<ModelEval> {
    let p = prepare_for(tm, ds)?;
    let ids = |i: usize| ds.trajectories.get(i).map_or(-1, |t| t.id);
    let model = evaluate_model(tm, &p, &ids, device)?;
    let baselines = fit_baselines(&p.train, &p.val, p.dt)?
        .iter()
        .map(|b| evaluate_baseline(b, &p, &ids))
        .collect();
    Ok(ModelEval { model, baselines })
}
