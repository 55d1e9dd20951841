//! Training loop: AdamW, cosine schedule, early stopping, gradient clipping, seeded,
//! checkpoint/resume.
//!
//! Loss: `L = mean_{b,h,a} (ŷ − y)² + L_KAN` in standardised target units, where `L_KAN` is
//! the efficient-kan regulariser (off by default). Learning rate per epoch `e` of `E`:
//! `η_e = η_min + (η₀ − η_min)(1 + cos(π e/E))/2`. AdamW with weight decay 0 is Adam.
//! Gradients are clipped per parameter tensor by L2 norm (burn's `GradientClipping::Norm`).
//! Batches are drawn from a permutation seeded by `(seed, epoch)`, so a resumed run draws the
//! same batches as an uninterrupted one. Early stopping keeps the parameters of the epoch with
//! the lowest validation MSE and stops after `patience` epochs without improvement.
//!
//! Checkpoints ([`TrainConfig::checkpoint`]) are written atomically after every epoch
//! ([`crate::store`]): model, optimizer state, best model, history and the configs. A resume
//! refuses a checkpoint written for another model, training config or data preparation.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::grad_clipping::GradientClippingConfig;
use burn::module::Module;
use burn::optim::{AdamWConfig, GradientsParams};
use burn::store::ModuleRecord;
use burn::tensor::{Bytes, Device, Tensor, TensorData};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use serde_json::json;

use crate::data::{DataConfig, Prepared, Split, Standardizer, WindowSet, evenly_spaced};
use crate::error::{Error, Result};
use crate::metrics::{HorizonMetrics, horizon_metrics, mean_over};
use crate::models::{ModelConfig, Predictor};
use crate::store;

/// Training options. All fields have working defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TrainConfig {
    /// Maximum epochs (default 100).
    pub epochs: usize,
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
    /// Early-stopping patience, epochs (default 15).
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
    /// At most this many training windows, evenly subsampled (default none).
    pub max_train_windows: Option<usize>,
    /// Validation windows per epoch, evenly subsampled (default 20 000).
    pub max_val_windows: Option<usize>,
    /// Checkpoint file written after every epoch (default none).
    pub checkpoint: Option<PathBuf>,
    /// Resume from `checkpoint` when it exists (default true).
    pub resume: bool,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            epochs: 100,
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
        if self.batch_size == 0 {
            return bad("batch_size", "0".into(), ">= 1");
        }
        if !(self.lr > 0.0 && self.lr.is_finite()) {
            return bad("lr", self.lr.to_string(), "> 0");
        }
        if !(self.min_lr >= 0.0 && self.min_lr <= self.lr) {
            return bad("min_lr", self.min_lr.to_string(), "in [0, lr]");
        }
        if self.weight_decay < 0.0 || self.kan_lambda_act < 0.0 || self.kan_lambda_ent < 0.0 {
            return bad("weight_decay/kan_lambda", "< 0".into(), ">= 0");
        }
        Ok(())
    }

    /// Learning rate of epoch `e` (0-based).
    #[must_use]
    pub fn lr_at(&self, epoch: usize) -> f64 {
        let x = epoch as f64 / self.epochs as f64;
        self.min_lr + (self.lr - self.min_lr) * 0.5 * (1.0 + (std::f64::consts::PI * x).cos())
    }

    /// The fields a resumed run must share with the checkpoint (paths and the resume flag
    /// excluded).
    fn fingerprint(&self) -> serde_json::Value {
        let mut c = self.clone();
        c.checkpoint = None;
        c.resume = true;
        serde_json::to_value(c).unwrap_or_default()
    }
}

/// One epoch of history.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpochStats {
    /// Epoch (0-based).
    pub epoch: usize,
    /// Learning rate used.
    pub lr: f64,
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
    /// Trajectory split.
    pub split: Split,
    /// Control period, s.
    pub dt: f64,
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
    /// Trainable parameters.
    pub params: usize,
}

/// Standardised tensors of a window set, kept on the host.
pub(crate) struct HostSet {
    pub x: Vec<f32>,
    pub y: Vec<f32>,
    pub n: usize,
    pub w: usize,
    pub h: usize,
    pub d: usize,
}

impl HostSet {
    pub(crate) fn new(ws: &WindowSet, st: &Standardizer) -> Self {
        Self {
            x: st.inputs(ws),
            y: st.targets(ws),
            n: ws.len(),
            w: ws.window,
            h: ws.horizon,
            d: st.d_input(),
        }
    }

    pub(crate) fn batch(&self, idx: &[usize], device: &Device) -> (Tensor<3>, Tensor<3>) {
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

/// Predict absolute positions `[N][H]` (m) for all windows of `ws`, in batches.
pub fn predict_positions(
    model: &Predictor,
    ws: &WindowSet,
    st: &Standardizer,
    device: &Device,
    batch: usize,
) -> Result<Vec<[f64; 3]>> {
    let hs = HostSet::new(ws, st);
    let mut out = Vec::with_capacity(ws.len() * ws.horizon);
    let all: Vec<usize> = (0..ws.len()).collect();
    for chunk in all.chunks(batch.max(1)) {
        let (x, _) = hs.batch(chunk, device);
        let z = crate::kan::to_f64(model.forward(x).into_data())?;
        for (j, &i) in chunk.iter().enumerate() {
            let a = ws.anchor(i);
            for k in 0..ws.horizon {
                let o = (j * ws.horizon + k) * 3;
                out.push(st.to_position([z[o], z[o + 1], z[o + 2]], k, a));
            }
        }
    }
    Ok(out)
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
/// batch and returns the best model so far.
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
    ad.seed(cfg.seed);
    let st = &prep.standardizer;
    let train_idx = evenly_spaced(prep.train.len(), cfg.max_train_windows);
    let train_set = HostSet::new(&prep.train.subset(&train_idx), st);
    let val_ws = prep
        .val
        .subset(&evenly_spaced(prep.val.len(), cfg.max_val_windows));
    let mut model = model_cfg.init(&ad)?;
    let params = model.trainable_params();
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
        state.best_val = num("best_val")?;
        state.best_epoch = num("best_epoch")? as usize;
        state.bad_epochs = num("bad_epochs")? as usize;
        state.seconds = num("seconds")?;
        state.history = serde_json::from_value(h["history"].clone())
            .map_err(|e| err(format!("history: {e}")))?;
        if state.bad_epochs >= cfg.patience.max(1) {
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
    let n = train_set.n;
    if n == 0 {
        return Err(Error::Dataset("no training windows".into()));
    }
    let batches = n.div_ceil(cfg.batch_size);
    while state.epoch < cfg.epochs && stop == StopReason::Completed {
        let epoch = state.epoch;
        let t0 = Instant::now();
        let lr = cfg.lr_at(epoch);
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
        let mut sum = 0.0;
        let mut count = 0usize;
        for (bi, chunk) in perm.chunks(cfg.batch_size).enumerate() {
            let (x, y) = train_set.batch(chunk, &ad);
            let pred = model.forward(x);
            let mse = (pred - y).powi_scalar(2).mean();
            let loss = match model.regularization_loss(cfg.kan_lambda_act, cfg.kan_lambda_ent) {
                Some(r) => mse.clone() + r,
                None => mse.clone(),
            };
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            let l: f64 = mse.into_scalar::<f32>().into();
            if !l.is_finite() {
                return Err(Error::Diverged {
                    epoch,
                    batch: bi,
                    loss: l,
                });
            }
            model = optim.step(lr, model, grads);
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
        let vm = evaluate_metrics(&valid, &val_ws, st, device)?;
        let train_mse = sum / count.max(1) as f64;
        let stats = EpochStats {
            epoch,
            lr,
            train_mse,
            train_r2: 1.0 - train_mse,
            val_mse: mean_over(&vm, |m| m.mse_std),
            val_r2_pos: mean_over(&vm, |m| m.r2_pos),
            val_r2_disp: mean_over(&vm, |m| m.r2_disp),
            val_rmse_last_mm: vm.last().map_or(f64::NAN, |m| m.rmse_mm),
            seconds: t0.elapsed().as_secs_f64(),
        };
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
        if state.bad_epochs >= cfg.patience.max(1) {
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
        dt: prep.dt,
        model: best,
        history: state.history,
        best_epoch: state.best_epoch,
        stop,
        train_seconds: state.seconds,
        params,
    })
}

/// Per-horizon metrics of `model` on `ws`.
pub fn evaluate_metrics(
    model: &Predictor,
    ws: &WindowSet,
    st: &Standardizer,
    device: &Device,
) -> Result<Vec<HorizonMetrics>> {
    let pred = predict_positions(model, ws, st, device, 1024)?;
    Ok(horizon_metrics(&pred, ws, st))
}

/// Write a trained model (best parameters, configs, standardiser, split, history) atomically.
pub fn save_model(tm: &TrainedModel, path: &Path) -> Result<()> {
    let h = json!({
        "kind": "model",
        "model_config": tm.model_config,
        "data_config": tm.data_config,
        "train_config": tm.train_config,
        "standardizer": tm.standardizer,
        "split": tm.split,
        "dt": tm.dt,
        "history": tm.history,
        "best_epoch": tm.best_epoch,
        "stop": tm.stop,
        "train_seconds": tm.train_seconds,
        "params": tm.params,
    });
    store::write(path, &h, &[&record_bytes(&tm.model)?])
}

/// Load a model written by [`save_model`] onto `device`.
pub fn load_model(path: &Path, device: &Device) -> Result<TrainedModel> {
    let (h, blobs) = store::read(path)?;
    let err = |msg: String| Error::Checkpoint {
        path: path.to_path_buf(),
        msg,
    };
    if h["kind"] != "model" || blobs.len() != 1 {
        return Err(err("not a model file (a training checkpoint?)".into()));
    }
    let field = |k: &str| h.get(k).cloned().ok_or_else(|| err(format!("missing {k}")));
    let de = |k: &str| -> Result<serde_json::Value> { field(k) };
    let model_config: ModelConfig = serde_json::from_value(de("model_config")?)
        .map_err(|e| err(format!("model_config: {e}")))?;
    let model = load_model_bytes(model_config.init(device)?, &blobs[0], path)?;
    let parse = |k: &str| de(k);
    Ok(TrainedModel {
        data_config: serde_json::from_value(parse("data_config")?)?,
        train_config: serde_json::from_value(parse("train_config")?)?,
        standardizer: serde_json::from_value(parse("standardizer")?)?,
        split: serde_json::from_value(parse("split")?)?,
        dt: serde_json::from_value(parse("dt")?)?,
        history: serde_json::from_value(parse("history")?)?,
        best_epoch: serde_json::from_value(parse("best_epoch")?)?,
        stop: serde_json::from_value(parse("stop")?)?,
        train_seconds: serde_json::from_value(parse("train_seconds")?)?,
        params: serde_json::from_value(parse("params")?)?,
        model_config,
        model,
    })
}
