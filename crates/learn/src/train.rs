//! Training loop: AdamW, cosine schedule over optimiser steps, early stopping, gradient
//! clipping, seeded, checkpoint/resume.
//!
//! Loss: `L = mean_{b,h,a} (ŷ − y)² + L_KAN` in standardised target units, where `L_KAN` is
//! the efficient-kan regulariser (off by default). The budget is `T = min(epochs · B,
//! max_steps)` optimiser steps (`B` batches per epoch); the learning rate at step `s` is
//! `η_s = η_min + (η₀ − η_min)(1 + cos(π s/T))/2`. AdamW with weight decay 0 is Adam.
//! Gradients are clipped per parameter tensor by L2 norm (burn's `GradientClipping::Norm`).
//!
//! Each epoch sees `max_train_windows` training windows (all of them by default) drawn afresh
//! from a permutation seeded by `(seed, epoch)`, so every window gets its turn and a resumed
//! run draws the same batches as an uninterrupted one. Early stopping keeps the parameters of
//! the epoch with the lowest validation MSE and stops after `patience` epochs without
//! improvement; the validation RMSE at the last horizon (mm) is logged beside it.
//!
//! Data parallelism ([`TrainConfig::replicas`], off by default): a batch of `N` windows is
//! split over `R` threads, each with a single-threaded rayon pool and its own autodiff graph
//! (the model forked per step); replica `r`'s loss is weighted `n_r / N`, so the summed
//! gradient is the whole batch's (no layer mixes windows), up to float rounding.
//!
//! Residual models ([`ModelConfig::ridge_residual`]) fit ridge regression
//! ([`crate::baselines`]) on the same training windows first and learn the correction
//! `y − ŷ_ridge` in standardised units; their prediction is `ŷ_ridge + net(x)`.
//!
//! Checkpoints ([`TrainConfig::checkpoint`]) are written atomically after every epoch
//! ([`crate::store`]): model, optimizer state, best model, history and the configs. A resume
//! refuses a checkpoint written for another model, data preparation or training config, except
//! that `epochs` and `max_steps` may grow (the schedule then stretches over the new budget).
//!
//! Trained models are folders ([`save_model`]): `model.safetensors` (the weights, readable by
//! `safetensors.torch.load_file`; tensor names are burn's module paths, linear weights
//! `[in, out]`) and `model.json` (configs, standardiser, split, ridge base, history and the
//! FNV-1a checksum of the weights file, checked on load).

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Instant;

use burn::grad_clipping::GradientClippingConfig;
use burn::module::Module;
use burn::optim::{AdamWConfig, GradientsParams};
use burn::store::{ModuleRecord, ModuleSnapshot, SafetensorsStore};
use burn::tensor::{Bytes, Device, Tensor, TensorData};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use serde_json::json;

use crate::baselines::{Baseline, fit_ridge};
use crate::data::{DataConfig, Prepared, Split, Standardizer, WindowSet, evenly_spaced};
use crate::error::{Error, Result, io_err};
use crate::host::HostPredictor;
use crate::metrics::{HorizonMetrics, horizon_metrics, mean_over};
use crate::models::{ModelConfig, Predictor};
use crate::store;

/// Training options. All fields have working defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TrainConfig {
    /// Maximum epochs (default 100).
    pub epochs: usize,
    /// Optimiser-step budget; training ends when it is spent (default none: `epochs` decide).
    pub max_steps: Option<usize>,
    /// Batch size (default 256).
    pub batch_size: usize,
    /// Initial learning rate η₀ (default 1e-3).
    pub lr: f64,
    /// Final learning rate of the cosine schedule (default 1e-5).
    pub min_lr: f64,
    /// AdamW decoupled weight decay (default 1e-4; 0 = Adam).
    pub weight_decay: f64,
    /// Per-tensor gradient L2-norm clip (default 1.0; `None` = off).
    pub grad_clip_norm: Option<f64>,
    /// Early-stopping patience, epochs ≥ 1 (default 15).
    pub patience: usize,
    /// Seed of initialisation and batch order (default 0).
    pub seed: u64,
    /// KAN L1 regularisation weight λ_act (default 0).
    pub kan_lambda_act: f64,
    /// KAN entropy regularisation weight λ_ent (default 0).
    pub kan_lambda_ent: f64,
    /// KAN grid update every this many epochs (default 0 = never).
    pub grid_update_every: usize,
    /// No grid updates from this epoch on (default 50).
    pub grid_update_until: usize,
    /// Training windows per epoch, a fresh seeded random subset each epoch (default none: all).
    pub max_train_windows: Option<usize>,
    /// Validation windows per epoch, evenly subsampled (default 20 000).
    pub max_val_windows: Option<usize>,
    /// Checkpoint file written after every epoch (default none).
    pub checkpoint: Option<PathBuf>,
    /// Resume from `checkpoint` when it exists (default true).
    pub resume: bool,
    /// Data-parallel replicas (default 1): each batch is split over this many threads, each
    /// with its own single-threaded rayon pool and autodiff graph, and their gradients summed
    /// with weights `n_r / N`, which is the whole batch's gradient (no layer mixes windows)
    /// up to float rounding. burn-flex spreads a step's many small ops over the rayon pool
    /// poorly, so on 2 cores 2 replicas train faster than 1 replica on 2 threads (the
    /// README's speed table). Not part of a checkpoint's identity: a run may resume with
    /// another count.
    pub replicas: usize,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            epochs: 100,
            max_steps: None,
            batch_size: 256,
            lr: 1e-3,
            min_lr: 1e-5,
            weight_decay: 1e-4,
            grad_clip_norm: Some(1.0),
            patience: 15,
            seed: 0,
            kan_lambda_act: 0.0,
            kan_lambda_ent: 0.0,
            grid_update_every: 0,
            grid_update_until: 50,
            max_train_windows: None,
            max_val_windows: Some(20_000),
            checkpoint: None,
            resume: true,
            replicas: 1,
        }
    }
}

impl TrainConfig {
    /// Range checks.
    pub fn validate(&self) -> Result<()> {
        let bad = |field, value: String, expected| {
            Err(Error::InvalidConfig {
                field,
                value,
                expected,
            })
        };
        if self.epochs == 0 {
            return bad("epochs", "0".into(), ">= 1");
        }
        if self.max_steps == Some(0) {
            return bad("max_steps", "0".into(), ">= 1");
        }
        if self.batch_size == 0 {
            return bad("batch_size", "0".into(), ">= 1");
        }
        if self.replicas == 0 || self.replicas > self.batch_size {
            return bad("replicas", self.replicas.to_string(), "in [1, batch_size]");
        }
        if self.patience == 0 {
            return bad("patience", "0".into(), ">= 1");
        }
        if self.max_train_windows == Some(0) {
            return bad("max_train_windows", "0".into(), ">= 1");
        }
        if !(self.lr > 0.0 && self.lr.is_finite()) {
            return bad("lr", self.lr.to_string(), "> 0");
        }
        if !(self.min_lr >= 0.0 && self.min_lr <= self.lr) {
            return bad("min_lr", self.min_lr.to_string(), "in [0, lr]");
        }
        for (field, v) in [
            ("weight_decay", self.weight_decay),
            ("kan_lambda_act", self.kan_lambda_act),
            ("kan_lambda_ent", self.kan_lambda_ent),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return bad(field, v.to_string(), ">= 0");
            }
        }
        Ok(())
    }

    /// Learning rate at optimiser step `step` of a `total`-step budget (module doc).
    #[must_use]
    pub fn lr_at(&self, step: usize, total: usize) -> f64 {
        let x = step as f64 / total.max(1) as f64;
        self.min_lr + (self.lr - self.min_lr) * 0.5 * (1.0 + (std::f64::consts::PI * x).cos())
    }

    /// The step budget for `batches` batches per epoch.
    #[must_use]
    pub fn total_steps(&self, batches: usize) -> usize {
        let t = self.epochs * batches;
        self.max_steps.map_or(t, |m| m.min(t))
    }

    /// The fields a resumed run must share with the checkpoint (paths, the resume flag and
    /// the budget excluded).
    fn fingerprint(&self) -> serde_json::Value {
        let mut c = self.clone();
        c.checkpoint = None;
        c.resume = true;
        c.epochs = 1;
        c.max_steps = None;
        c.replicas = 1;
        serde_json::to_value(c).unwrap_or_default()
    }
}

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

/// One epoch of history.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpochStats {
    /// Epoch (0-based).
    pub epoch: usize,
    /// Learning rate at the epoch's first step.
    pub lr: f64,
    /// Optimiser steps done by the end of the epoch.
    #[serde(default)]
    pub steps: usize,
    /// Mean training loss (MSE, standardised units, without regularisation).
    pub train_mse: f64,
    /// `1 − train_mse`: R² of the standardised targets (unit variance on train).
    pub train_r2: f64,
    /// Validation MSE, standardised units, mean over horizons.
    pub val_mse: f64,
    /// Validation R² on positions, mean over horizons.
    pub val_r2_pos: f64,
    /// Validation R² on displacements, mean over horizons.
    pub val_r2_disp: f64,
    /// Validation RMSE at the last horizon, mm.
    pub val_rmse_last_mm: f64,
    /// Wall time of the epoch, s.
    pub seconds: f64,
}

/// What [`train`] reports to its hook.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum Progress {
    /// After a batch: running mean loss of the epoch so far.
    Batch {
        /// Epoch (0-based).
        epoch: usize,
        /// Total epochs.
        epochs: usize,
        /// Batch (0-based).
        batch: usize,
        /// Batches per epoch.
        batches: usize,
        /// Running mean training MSE of this epoch.
        loss: f64,
    },
    /// After an epoch (validation done, checkpoint written).
    Epoch(EpochStats),
    /// Training resumed from a checkpoint after `epochs_done` epochs.
    Resumed {
        /// Epochs already in the checkpoint.
        epochs_done: usize,
    },
}

/// Why training stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// All epochs ran.
    Completed,
    /// The optimiser-step budget was spent.
    StepBudget,
    /// Validation did not improve for `patience` epochs.
    EarlyStopped,
    /// The hook returned `ControlFlow::Break`.
    Interrupted,
}

/// A trained model with everything needed to use and describe it.
#[derive(Clone, Debug)]
pub struct TrainedModel {
    /// Model configuration.
    pub model_config: ModelConfig,
    /// Data options it was trained with.
    pub data_config: DataConfig,
    /// Training options.
    pub train_config: TrainConfig,
    /// Standardisation (fitted on train).
    pub standardizer: Standardizer,
    /// Trajectory split (indices into the training dataset).
    pub split: Split,
    /// `traj_id`s of the training trajectories.
    pub train_ids: Vec<i64>,
    /// Control period, s.
    pub dt: f64,
    /// The ridge base of a residual model.
    pub base: Option<Baseline>,
    /// Parameters of the best validation epoch (no autodiff).
    pub model: Predictor,
    /// Per-epoch history.
    pub history: Vec<EpochStats>,
    /// Epoch whose parameters are kept.
    pub best_epoch: usize,
    /// Why training stopped.
    pub stop: StopReason,
    /// Total training wall time (including resumed epochs), s.
    pub train_seconds: f64,
    /// Optimiser steps this call took: 0 when it resumed a checkpoint with nothing left to
    /// do, and for a model read from a folder.
    pub steps_trained: usize,
    /// Trainable parameters.
    pub params: usize,
    /// Device the parameters live on.
    pub device: Device,
    /// The batch-1 evaluator [`TrainedModel::predict`] uses, copied from `model` on first
    /// use (`None` inside: a module [`HostPredictor`] does not implement; the tensor path
    /// is used then).
    host: OnceLock<Option<HostPredictor>>,
}

/// Standardised tensors of a window set, kept on the host: what a training step batches.
#[derive(Debug, Clone)]
pub struct HostSet {
    /// Inputs `[n, w, d]`, row-major.
    pub x: Vec<f32>,
    /// Targets `[n, h, 3]` (residuals of the base prediction when there is one).
    pub y: Vec<f32>,
    /// Windows.
    pub n: usize,
    /// Window length.
    pub w: usize,
    /// Horizons.
    pub h: usize,
    /// Input features per step.
    pub d: usize,
}

/// The base prediction of every window in standardised target units, `[N, H, 3]` flattened.
fn base_standard(base: &Baseline, ws: &WindowSet, st: &Standardizer, dt: f64) -> Vec<f32> {
    let h = ws.horizon;
    let mut out = Vec::with_capacity(ws.len() * h * 3);
    for i in 0..ws.len() {
        let a = ws.anchor(i);
        for (k, p) in base.predict(ws.history(i), h, dt).into_iter().enumerate() {
            out.extend(st.to_standard(p, k, a).map(|v| v as f32));
        }
    }
    out
}

impl HostSet {
    /// Inputs and targets; with a base, targets are the residual `y − ŷ_base`.
    pub(crate) fn new(ws: &WindowSet, st: &Standardizer, base: Option<&Baseline>, dt: f64) -> Self {
        let mut y = st.targets(ws);
        if let Some(b) = base {
            for (t, z) in y.iter_mut().zip(base_standard(b, ws, st, dt)) {
                *t -= z;
            }
        }
        Self {
            x: st.inputs(ws),
            y,
            n: ws.len(),
            w: ws.window,
            h: ws.horizon,
            d: st.d_input(),
        }
    }

    /// The windows `idx` as `([len, w, d], [len, h, 3])` tensors on `device`.
    pub fn batch(&self, idx: &[usize], device: &Device) -> (Tensor<3>, Tensor<3>) {
        let (fx, fy) = (self.w * self.d, self.h * 3);
        let mut x = Vec::with_capacity(idx.len() * fx);
        let mut y = Vec::with_capacity(idx.len() * fy);
        for &i in idx {
            x.extend_from_slice(&self.x[i * fx..(i + 1) * fx]);
            y.extend_from_slice(&self.y[i * fy..(i + 1) * fy]);
        }
        let b = idx.len();
        (
            Tensor::from_data(TensorData::new(x, [b, self.w, self.d]), device),
            Tensor::from_data(TensorData::new(y, [b, self.h, 3]), device),
        )
    }
}

/// The raw network's absolute positions `[N][H]` (m) for all windows of `ws`, in batches,
/// without a residual base: right for pure models only. Prefer [`TrainedModel::predict`]
/// (one history) or [`TrainedModel::predict_windows`], which add the ridge base of `+ridge`
/// models.
pub fn predict_positions(
    model: &Predictor,
    ws: &WindowSet,
    st: &Standardizer,
    device: &Device,
    batch: usize,
) -> Result<Vec<[f64; 3]>> {
    predict_with_base(model, ws, st, None, 0.0, device, batch)
}

/// Absolute positions `[N][H]` (m) for all windows of `ws`, in batches; `base` (with period
/// `dt`) is added back for residual models.
pub(crate) fn predict_with_base(
    model: &Predictor,
    ws: &WindowSet,
    st: &Standardizer,
    base: Option<&Baseline>,
    dt: f64,
    device: &Device,
    batch: usize,
) -> Result<Vec<[f64; 3]>> {
    let hs = HostSet::new(ws, st, None, dt);
    let zb = base.map(|b| base_standard(b, ws, st, dt));
    let mut out = Vec::with_capacity(ws.len() * ws.horizon);
    let all: Vec<usize> = (0..ws.len()).collect();
    for chunk in all.chunks(batch.max(1)) {
        let (x, _) = hs.batch(chunk, device);
        let z = crate::kan::to_f64(model.forward(x).into_data())?;
        for (j, &i) in chunk.iter().enumerate() {
            let a = ws.anchor(i);
            for k in 0..ws.horizon {
                let o = (j * ws.horizon + k) * 3;
                let g = (i * ws.horizon + k) * 3;
                let add = |c: usize| zb.as_ref().map_or(0.0, |v| f64::from(v[g + c]));
                out.push(st.to_position(
                    [z[o] + add(0), z[o + 1] + add(1), z[o + 2] + add(2)],
                    k,
                    a,
                ));
            }
        }
    }
    Ok(out)
}

impl TrainedModel {
    /// History length `W` the model needs, samples.
    #[must_use]
    pub fn window(&self) -> usize {
        self.data_config.window
    }

    /// Horizons `H` it predicts.
    #[must_use]
    pub fn horizon(&self) -> usize {
        self.data_config.horizon
    }

    /// The plain-`f32` single-window evaluator of `model` ([`crate::host`]), built on first
    /// use; `None` when the model holds a module it does not implement. Mutating `model`
    /// afterwards is not seen by it: load or train a new [`TrainedModel`] instead.
    pub fn host(&self) -> Option<&HostPredictor> {
        self.host
            .get_or_init(|| {
                HostPredictor::new(&self.model, self.window(), self.standardizer.d_input()).ok()
            })
            .as_ref()
    }

    /// Predicts every window of `ws`: `[N][H]` absolute positions (m), in batches of 1024.
    pub fn predict_windows(&self, ws: &WindowSet) -> Result<Vec<[f64; 3]>> {
        predict_with_base(
            &self.model,
            ws,
            &self.standardizer,
            self.base.as_ref(),
            self.dt,
            &self.device,
            1024,
        )
    }

    /// Predicts `p(t+1) … p(t+H)` (m, base frame) from the last `W` observed positions
    /// `history = [p(t−W+1), …, p(t)]` (m, oldest first, one control period `dt` apart).
    pub fn predict(&self, history: &[[f64; 3]]) -> Result<Vec<[f64; 3]>> {
        let w = self.window();
        if history.len() != w {
            return Err(Error::Shape {
                what: "history",
                expected: vec![w, 3],
                got: vec![history.len(), 3],
            });
        }
        if let Some(p) = history.iter().find(|p| p.iter().any(|v| !v.is_finite())) {
            return Err(Error::Dataset(format!(
                "non-finite position {p:?} in the history"
            )));
        }
        let st = &self.standardizer;
        let mut x = Vec::with_capacity(w * st.d_input());
        st.push_inputs(history, &mut x);
        let z = match self.host() {
            Some(h) => h.forward(&x)?.into_iter().map(f64::from).collect(),
            None => {
                let x =
                    Tensor::<3>::from_data(TensorData::new(x, [1, w, st.d_input()]), &self.device);
                crate::kan::to_f64(self.model.forward(x).into_data())?
            }
        };
        let a = history[w - 1];
        let base = self
            .base
            .as_ref()
            .map(|b| b.predict(history, self.horizon(), self.dt));
        Ok((0..self.horizon())
            .map(|k| {
                let zb = base
                    .as_ref()
                    .map_or([0.0; 3], |b| st.to_standard(b[k], k, a));
                st.to_position(
                    [0, 1, 2].map(|c| z[3 * k + c] + f64::from(zb[c] as f32)),
                    k,
                    a,
                )
            })
            .collect())
    }
}

fn record_bytes(model: &Predictor) -> Result<Vec<u8>> {
    model
        .clone()
        .into_record()
        .into_bytes()
        .map(|b| b.to_vec())
        .map_err(|e| Error::Checkpoint {
            path: PathBuf::new(),
            msg: format!("cannot serialise model: {e}"),
        })
}

fn load_model_bytes(model: Predictor, bytes: &[u8], path: &Path) -> Result<Predictor> {
    let err = |msg: String| Error::Checkpoint {
        path: path.to_path_buf(),
        msg,
    };
    let rec = ModuleRecord::from_bytes(Bytes::from_bytes_vec(bytes.to_vec()))
        .map_err(|e| err(format!("model record unreadable: {e}")))?;
    model
        .try_load_record(rec)
        .map_err(|e| err(format!("model record does not fit this model: {e}")))
}

struct State {
    epoch: usize,
    steps: usize,
    history: Vec<EpochStats>,
    best_val: f64,
    best_epoch: usize,
    bad_epochs: usize,
    seconds: f64,
    best: Vec<u8>,
}

fn header(
    kind: &str,
    model: &ModelConfig,
    prep_fp: &serde_json::Value,
    train: &TrainConfig,
    st: &State,
) -> serde_json::Value {
    json!({
        "kind": kind,
        "model_config": model,
        "data": prep_fp,
        "train_config": train.fingerprint(),
        "epoch": st.epoch,
        "steps": st.steps,
        "history": st.history,
        "best_val": st.best_val,
        "best_epoch": st.best_epoch,
        "bad_epochs": st.bad_epochs,
        "seconds": st.seconds,
    })
}

fn data_fingerprint(p: &Prepared) -> serde_json::Value {
    json!({
        "config": p.config,
        "split": p.split,
        "standardizer": p.standardizer,
        "n_train": p.train.len(),
        "dt": p.dt,
    })
}

fn first_diff(a: &serde_json::Value, b: &serde_json::Value, path: &str) -> Option<String> {
    match (a, b) {
        (serde_json::Value::Object(x), serde_json::Value::Object(y)) => {
            for (k, v) in x {
                let sub = format!("{path}.{k}");
                match y.get(k) {
                    Some(w) => {
                        if let Some(d) = first_diff(v, w, &sub) {
                            return Some(d);
                        }
                    }
                    None => return Some(format!("{sub} missing")),
                }
            }
            y.keys()
                .find(|k| !x.contains_key(*k))
                .map(|k| format!("{path}.{k} unexpected"))
        }
        _ if a == b => None,
        _ => Some(format!("{path}: checkpoint has {b}, run has {a}")),
    }
}

/// Train `model_cfg` on `prep`. `device` is the plain device (autodiff is enabled here).
/// The hook sees every batch and epoch; `ControlFlow::Break(())` stops after the current
/// batch and returns the best model so far with [`StopReason::Interrupted`]. A non-finite
/// loss is [`Error::Diverged`].
pub fn train(
    prep: &Prepared,
    model_cfg: &ModelConfig,
    cfg: &TrainConfig,
    device: &Device,
    hook: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
) -> Result<TrainedModel> {
    cfg.validate()?;
    model_cfg.validate()?;
    if model_cfg.window != prep.config.window
        || model_cfg.horizon != prep.config.horizon
        || model_cfg.d_input != prep.standardizer.d_input()
    {
        return Err(Error::InvalidConfig {
            field: "model window/horizon/d_input",
            value: format!(
                "{}/{}/{}",
                model_cfg.window, model_cfg.horizon, model_cfg.d_input
            ),
            expected: "equal to the data's (use ModelConfig::for_data)",
        });
    }
    let ad = device.clone().autodiff();
    let st = &prep.standardizer;
    let base = if model_cfg.ridge_residual {
        Some(fit_ridge(&prep.train, &prep.val, prep.dt)?)
    } else {
        None
    };
    let train_set = HostSet::new(&prep.train, st, base.as_ref(), prep.dt);
    let val_ws = prep
        .val
        .subset(&evenly_spaced(prep.val.len(), cfg.max_val_windows));
    // The device's generator is shared: seeding and drawing the initial weights under one
    // lock keeps a run's initialisation its own when several train at once (bench jobs).
    let mut model = {
        static INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());
        let _guard = INIT
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        ad.seed(cfg.seed);
        let m = model_cfg.init(&ad)?;
        // burn draws a parameter's initial values lazily, at its first use: draw them all
        // now, while the lock is held
        struct Draw;
        impl burn::module::ModuleVisitor for Draw {
            fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
                let _ = param.val();
            }
        }
        burn::module::Module::visit(&m, &mut Draw);
        m
    };
    let params = model.trainable_params();
    let pools = replica_pools(cfg.replicas)?;
    let mut optim = AdamWConfig::new()
        .with_weight_decay(cfg.weight_decay as f32)
        .with_grad_clipping(
            cfg.grad_clip_norm
                .map(|c| GradientClippingConfig::Norm(c as f32)),
        )
        .init();
    let prep_fp = data_fingerprint(prep);
    let mut state = State {
        epoch: 0,
        steps: 0,
        history: Vec::new(),
        best_val: f64::INFINITY,
        best_epoch: 0,
        bad_epochs: 0,
        seconds: 0.0,
        best: Vec::new(),
    };
    let mut stop = StopReason::Completed;
    if let Some(path) = cfg
        .checkpoint
        .as_deref()
        .filter(|p| cfg.resume && p.exists())
    {
        let (h, blobs) = store::read(path)?;
        let err = |msg: String| Error::Checkpoint {
            path: path.to_path_buf(),
            msg,
        };
        if h["kind"] != "checkpoint" || blobs.len() != 3 {
            return Err(err("not a training checkpoint".into()));
        }
        let want = json!({
            "model_config": model_cfg,
            "data": prep_fp,
            "train_config": cfg.fingerprint(),
        });
        let got = json!({
            "model_config": h["model_config"],
            "data": h["data"],
            "train_config": h["train_config"],
        });
        if let Some(d) = first_diff(&want, &got, "") {
            return Err(err(format!("written for another run ({d})")));
        }
        model = load_model_bytes(model, &blobs[0], path)?;
        optim = optim
            .from_bytes(Bytes::from_bytes_vec(blobs[1].clone()))
            .map_err(|e| err(format!("optimizer state unreadable: {e}")))?;
        state.best = blobs[2].clone();
        let num = |k: &str| {
            h[k].as_f64()
                .ok_or_else(|| err(format!("header field {k}")))
        };
        state.epoch = num("epoch")? as usize;
        state.steps = num("steps")? as usize;
        state.best_val = num("best_val")?;
        state.best_epoch = num("best_epoch")? as usize;
        state.bad_epochs = num("bad_epochs")? as usize;
        state.seconds = num("seconds")?;
        state.history = serde_json::from_value(h["history"].clone())
            .map_err(|e| err(format!("history: {e}")))?;
        if state.bad_epochs >= cfg.patience {
            stop = StopReason::EarlyStopped;
        }
        if hook(&Progress::Resumed {
            epochs_done: state.epoch,
        })
        .is_break()
        {
            stop = StopReason::Interrupted;
        }
    }
    let steps_at_start = state.steps;
    let n = train_set.n;
    if n == 0 {
        return Err(Error::Dataset("no training windows".into()));
    }
    let per_epoch = cfg.max_train_windows.map_or(n, |m| m.min(n));
    let batches = per_epoch.div_ceil(cfg.batch_size);
    let total = cfg.total_steps(batches);
    while stop == StopReason::Completed {
        if state.epoch >= cfg.epochs {
            break;
        }
        if state.steps >= total {
            stop = StopReason::StepBudget;
            break;
        }
        let epoch = state.epoch;
        let t0 = Instant::now();
        let lr0 = cfg.lr_at(state.steps, total);
        if model_cfg.head == crate::models::HeadKind::Kan
            && cfg.grid_update_every > 0
            && epoch.is_multiple_of(cfg.grid_update_every)
            && epoch < cfg.grid_update_until
            && epoch > 0
        {
            let idx: Vec<usize> = evenly_spaced(n, Some(1024));
            let (x, _) = train_set.batch(&idx, &ad);
            model = model.update_grid(x, 0.01)?;
        }
        let mut perm: Vec<usize> = (0..n).collect();
        perm.shuffle(&mut ChaCha8Rng::seed_from_u64(
            cfg.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ epoch as u64,
        ));
        perm.truncate(per_epoch);
        let mut sum = 0.0;
        let mut count = 0usize;
        for (bi, chunk) in perm.chunks(cfg.batch_size).enumerate() {
            if state.steps >= total {
                break;
            }
            let lr = cfg.lr_at(state.steps, total);
            let (l, grads) = step_grads(&model, &train_set, chunk, cfg, &pools, &ad);
            if !l.is_finite() {
                return Err(Error::Diverged {
                    epoch,
                    batch: bi,
                    loss: l,
                });
            }
            model = optim.step(lr, model, grads);
            state.steps += 1;
            sum += l * chunk.len() as f64;
            count += chunk.len();
            if hook(&Progress::Batch {
                epoch,
                epochs: cfg.epochs,
                batch: bi,
                batches,
                loss: sum / count as f64,
            })
            .is_break()
            {
                stop = StopReason::Interrupted;
                break;
            }
        }
        if stop == StopReason::Interrupted {
            break;
        }
        let valid = model.valid();
        let vm = evaluate_metrics(&valid, &val_ws, st, base.as_ref(), prep.dt, device)?;
        let train_mse = sum / count.max(1) as f64;
        let stats = EpochStats {
            epoch,
            lr: lr0,
            steps: state.steps,
            train_mse,
            train_r2: 1.0 - train_mse,
            val_mse: mean_over(&vm, |m| m.mse_std),
            val_r2_pos: mean_over(&vm, |m| m.r2_pos),
            val_r2_disp: mean_over(&vm, |m| m.r2_disp),
            val_rmse_last_mm: vm.last().map_or(f64::NAN, |m| m.rmse_mm),
            seconds: t0.elapsed().as_secs_f64(),
        };
        if !stats.val_mse.is_finite() {
            return Err(Error::Diverged {
                epoch,
                batch: batches,
                loss: stats.val_mse,
            });
        }
        state.seconds += stats.seconds;
        if stats.val_mse < state.best_val || state.best.is_empty() {
            state.best_val = stats.val_mse;
            state.best_epoch = epoch;
            state.bad_epochs = 0;
            state.best = record_bytes(&valid)?;
        } else {
            state.bad_epochs += 1;
        }
        state.history.push(stats.clone());
        state.epoch += 1;
        if let Some(path) = &cfg.checkpoint {
            let cur = record_bytes(&model)?;
            let opt = optim.into_bytes().map_err(|e| Error::Checkpoint {
                path: path.clone(),
                msg: format!("cannot serialise optimizer: {e}"),
            })?;
            let h = header("checkpoint", model_cfg, &prep_fp, cfg, &state);
            store::write(path, &h, &[&cur, &opt, &state.best])?;
        }
        if state.bad_epochs >= cfg.patience {
            stop = StopReason::EarlyStopped;
        }
        if hook(&Progress::Epoch(stats)).is_break() {
            stop = StopReason::Interrupted;
        }
    }
    let plain = model_cfg.init(device)?;
    let best = if state.best.is_empty() {
        model.valid()
    } else {
        load_model_bytes(
            plain,
            &state.best,
            cfg.checkpoint.as_deref().unwrap_or(Path::new("<memory>")),
        )?
    };
    Ok(TrainedModel {
        model_config: model_cfg.clone(),
        data_config: prep.config.clone(),
        train_config: cfg.clone(),
        standardizer: st.clone(),
        split: prep.split.clone(),
        train_ids: prep.train_ids.clone(),
        dt: prep.dt,
        base,
        model: best,
        history: state.history,
        best_epoch: state.best_epoch,
        stop,
        train_seconds: state.seconds,
        steps_trained: state.steps - steps_at_start,
        params,
        device: device.clone(),
        host: OnceLock::new(),
    })
}

/// Per-horizon metrics of `model` (plus `base` for residual models) on `ws`.
pub fn evaluate_metrics(
    model: &Predictor,
    ws: &WindowSet,
    st: &Standardizer,
    base: Option<&Baseline>,
    dt: f64,
    device: &Device,
) -> Result<Vec<HorizonMetrics>> {
    let pred = predict_with_base(model, ws, st, base, dt, device, 1024)?;
    Ok(horizon_metrics(&pred, ws, st))
}

/// Format tag of `model.json`.
pub const MODEL_FORMAT: &str = "vservo-learn model v2";

/// The weights file of a model folder.
pub const WEIGHTS_FILE: &str = "model.safetensors";

/// The config file of a model folder.
pub const CONFIG_FILE: &str = "model.json";

/// FNV-1a (64-bit) of `bytes`, as 16 hex digits.
#[must_use]
pub fn checksum(bytes: &[u8]) -> String {
    format!("{:016x}", store::fnv1a(bytes))
}

/// The weights as safetensors bytes (tensor names are module paths).
pub fn safetensors_bytes(model: &Predictor) -> Result<Vec<u8>> {
    let mut st = SafetensorsStore::from_bytes(None).metadata("producer", "vservo-learn");
    let err = |e: burn::store::SafetensorsStoreError| Error::Checkpoint {
        path: PathBuf::from(WEIGHTS_FILE),
        msg: format!("cannot serialise weights: {e}"),
    };
    model.save_into(&mut st).map_err(err)?;
    st.get_bytes().map_err(err)
}

/// Writes a trained model folder `dir` ([`WEIGHTS_FILE`] + [`CONFIG_FILE`], module doc), each
/// file atomically; the weights first, so a crash between the two leaves a checksum mismatch,
/// never a silently wrong model.
pub fn save_model(tm: &TrainedModel, dir: &Path) -> Result<()> {
    let weights = safetensors_bytes(&tm.model)?;
    let h = json!({
        "format": MODEL_FORMAT,
        "name": tm.model_config.name(),
        "weights": WEIGHTS_FILE,
        "weights_fnv1a64": checksum(&weights),
        "model_config": tm.model_config,
        "data_config": tm.data_config,
        "train_config": tm.train_config,
        "standardizer": tm.standardizer,
        "split": tm.split,
        "train_ids": tm.train_ids,
        "dt": tm.dt,
        "base": tm.base,
        "history": tm.history,
        "best_epoch": tm.best_epoch,
        "stop": tm.stop,
        "train_seconds": tm.train_seconds,
        "params": tm.params,
    });
    vservo_io::write_atomic(&dir.join(WEIGHTS_FILE), &weights)?;
    vservo_io::write_atomic(
        &dir.join(CONFIG_FILE),
        serde_json::to_string_pretty(&h)?.as_bytes(),
    )?;
    Ok(())
}

/// Loads a model folder written by [`save_model`] onto `device` (a path to its
/// `model.json` works too). A corrupt or swapped weights file fails the checksum; weights
/// of another architecture fail with the first tensor that does not fit.
pub fn load_model(path: &Path, device: &Device) -> Result<TrainedModel> {
    if !path.exists() {
        return Err(io_err(path)(std::io::Error::from(
            std::io::ErrorKind::NotFound,
        )));
    }
    let dir = if path.is_dir() {
        path
    } else {
        path.parent().unwrap_or(Path::new("."))
    };
    let cfg_path = dir.join(CONFIG_FILE);
    let legacy = dir.join("model.vsm");
    if !cfg_path.exists() && legacy.is_file() {
        return load_legacy(&legacy, device);
    }
    let err = |p: &Path, msg: String| Error::Checkpoint {
        path: p.to_path_buf(),
        msg,
    };
    let text = std::fs::read_to_string(&cfg_path).map_err(io_err(&cfg_path))?;
    let h: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| err(&cfg_path, format!("not valid JSON: {e}")))?;
    if h["format"] != MODEL_FORMAT {
        return Err(err(
            &cfg_path,
            format!("format {} is not `{MODEL_FORMAT}`", h["format"]),
        ));
    }
    let field = |k: &str| {
        h.get(k)
            .cloned()
            .ok_or_else(|| err(&cfg_path, format!("missing field `{k}`")))
    };
    let de = |k: &str| -> Result<serde_json::Value> { field(k) };
    macro_rules! get {
        ($k:expr) => {
            serde_json::from_value(de($k)?).map_err(|e| err(&cfg_path, format!("{}: {e}", $k)))?
        };
    }
    let model_config = stored_model_config(&de("model_config")?).map_err(|e| err(&cfg_path, e))?;
    let wpath = dir.join(WEIGHTS_FILE);
    let weights = std::fs::read(&wpath).map_err(io_err(&wpath))?;
    let want: String = get!("weights_fnv1a64");
    if checksum(&weights) != want {
        return Err(err(
            &wpath,
            format!(
                "checksum {} differs from {want} in {CONFIG_FILE}: the weights are corrupt or \
                 belong to another model",
                checksum(&weights)
            ),
        ));
    }
    let mut model = model_config.init(device)?;
    let mut st = SafetensorsStore::from_bytes(Some(weights));
    let applied = model.load_from(&mut st).map_err(|e| {
        err(
            &wpath,
            format!("weights do not fit {}: {e}", model_config.name()),
        )
    })?;
    if !applied.errors.is_empty() || !applied.missing.is_empty() || !applied.unused.is_empty() {
        return Err(err(
            &wpath,
            format!(
                "weights do not fit {}: errors {:?}, missing {:?}, unused {:?}",
                model_config.name(),
                applied.errors,
                applied.missing,
                applied.unused
            ),
        ));
    }
    Ok(TrainedModel {
        data_config: get!("data_config"),
        train_config: get!("train_config"),
        standardizer: get!("standardizer"),
        split: get!("split"),
        train_ids: get!("train_ids"),
        dt: get!("dt"),
        base: get!("base"),
        history: get!("history"),
        best_epoch: get!("best_epoch"),
        stop: get!("stop"),
        train_seconds: get!("train_seconds"),
        steps_trained: 0,
        params: get!("params"),
        model_config,
        model,
        device: device.clone(),
        host: OnceLock::new(),
    })
}

/// A stored model configuration; fields added to [`ModelConfig`] since the file was written
/// take their defaults (burn's `Config` derive does not apply `#[config(default)]` on
/// deserialisation).
fn stored_model_config(v: &serde_json::Value) -> std::result::Result<ModelConfig, String> {
    let Some(stored) = v.as_object() else {
        return Err("model_config: not an object".into());
    };
    let defaults = ModelConfig::new(
        crate::models::EncoderKind::Lstm,
        crate::models::HeadKind::Mlp,
    );
    let mut full = serde_json::to_value(defaults).map_err(|e| format!("model_config: {e}"))?;
    if let Some(obj) = full.as_object_mut() {
        for (k, x) in stored {
            obj.insert(k.clone(), x.clone());
        }
    }
    serde_json::from_value(full).map_err(|e| format!("model_config: {e}"))
}

/// A model file of the earlier `.vsm` container (burn record + JSON header; offsets inputs,
/// index split): loads for prediction; it has no training ids, so evaluating it on a dataset
/// asks for a retrained folder.
fn load_legacy(path: &Path, device: &Device) -> Result<TrainedModel> {
    let (h, blobs) = store::read(path)?;
    let err = |msg: String| Error::Checkpoint {
        path: path.to_path_buf(),
        msg,
    };
    if h["kind"] != "model" || blobs.len() != 1 {
        return Err(err("not a model file (a training checkpoint?)".into()));
    }
    macro_rules! get {
        ($k:expr) => {
            serde_json::from_value(h.get($k).cloned().unwrap_or_default())
                .map_err(|e| err(format!("{}: {e}", $k)))?
        };
    }
    let model_config = stored_model_config(&h["model_config"]).map_err(err)?;
    let model = load_model_bytes(model_config.init(device)?, &blobs[0], path)?;
    Ok(TrainedModel {
        data_config: get!("data_config"),
        train_config: get!("train_config"),
        standardizer: get!("standardizer"),
        split: get!("split"),
        train_ids: Vec::new(),
        dt: get!("dt"),
        base: None,
        history: get!("history"),
        best_epoch: get!("best_epoch"),
        stop: get!("stop"),
        train_seconds: get!("train_seconds"),
        steps_trained: 0,
        params: get!("params"),
        model_config,
        model,
        device: device.clone(),
        host: OnceLock::new(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::models::{EncoderKind, HeadKind};

    /// `max |a − b| / max |b|` over every parameter gradient of `model`.
    fn grads_rel(model: &Predictor, a: &GradientsParams, b: &GradientsParams) -> f32 {
        struct Cmp<'a> {
            a: &'a GradientsParams,
            b: &'a GradientsParams,
            diff: f32,
            scale: f32,
        }
        impl burn::module::ModuleVisitor for Cmp<'_> {
            fn visit_float<const D: usize>(&mut self, p: &burn::module::Param<Tensor<D>>) {
                let (Some(x), Some(y)) = (self.a.get::<D>(p.id), self.b.get::<D>(p.id)) else {
                    assert!(
                        self.a.get::<D>(p.id).is_none() && self.b.get::<D>(p.id).is_none(),
                        "a gradient in one set only"
                    );
                    return;
                };
                self.diff = self
                    .diff
                    .max((x - y.clone()).abs().max().into_scalar::<f32>());
                self.scale = self.scale.max(y.abs().max().into_scalar::<f32>());
            }
        }
        let mut c = Cmp {
            a,
            b,
            diff: 0.0,
            scale: 0.0,
        };
        model.visit(&mut c);
        assert!(c.scale > 0.0, "no gradients");
        c.diff / c.scale
    }

    #[test]
    fn replicas_give_the_whole_batch_gradient() {
        let ad = Device::default().autodiff();
        let cfg = TrainConfig {
            kan_lambda_act: 1e-3,
            kan_lambda_ent: 1e-3,
            ..TrainConfig::default()
        };
        let pools = replica_pools(2).unwrap();
        for (enc, head) in [
            (EncoderKind::BiLstm, HeadKind::Kan),
            (EncoderKind::Tcn, HeadKind::Mlp),
            (EncoderKind::Transformer, HeadKind::Mlp),
        ] {
            let mcfg = ModelConfig::new(enc, head).with_window(6).with_hidden(16);
            let model = mcfg.init(&ad).unwrap();
            // 13 windows: uneven halves (7 + 6) test the n_r / N weights
            let (n, w, h, d) = (13, mcfg.window, mcfg.horizon, 6);
            let set = HostSet {
                x: (0..n * w * d)
                    .map(|i| ((i * 7919) % 97) as f32 / 48.0 - 1.0)
                    .collect(),
                y: (0..n * h * 3)
                    .map(|i| ((i * 104_729) % 89) as f32 / 44.0 - 1.0)
                    .collect(),
                n,
                w,
                h,
                d,
            };
            let idx: Vec<usize> = (0..n).rev().collect();
            let (l1, g1) = step_grads(&model, &set, &idx, &cfg, &[], &ad);
            let (l2, g2) = step_grads(&model, &set, &idx, &cfg, &pools, &ad);
            assert!(
                (l1 - l2).abs() <= 1e-5 * l1,
                "{}: mse {l1} vs {l2}",
                mcfg.name()
            );
            let rel = grads_rel(&model, &g2, &g1);
            assert!(rel < 1e-4, "{}: gradients differ by {rel}", mcfg.name());
        }
    }
}
