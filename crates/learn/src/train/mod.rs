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
use burn::optim::{AdamWConfig, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::baselines::{Baseline, fit_ridge};
use crate::data::{DataConfig, Prepared, Split, Standardizer, WindowSet, evenly_spaced};
use crate::error::{Error, Result};
use crate::host::HostPredictor;
use crate::metrics::{HorizonMetrics, horizon_metrics, mean_over};
use crate::models::{ModelConfig, Predictor};

mod batches;
mod checkpoint;
mod saved;
mod step;

pub(crate) use batches::predict_with_base;
pub use batches::{HostSet, predict_positions};
pub use saved::{
    CONFIG_FILE, MODEL_FORMAT, WEIGHTS_FILE, checksum, load_model, safetensors_bytes, save_model,
};
pub use step::{replica_pools, step_grads};

use checkpoint::{State, data_fingerprint};
use saved::{load_model_bytes, record_bytes};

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

/// Train `model_cfg` on `prep`. `device` is the plain device (autodiff is enabled here).
/// The hook sees every batch and epoch; `ControlFlow::Break(())` stops after the current
/// batch and returns the best model so far with [`StopReason::Interrupted`]. A non-finite
/// loss is [`Error::Diverged`].
///
/// The stages: [`check_fits`], the run's data ([`Run::new`]), a seeded initialisation
/// ([`seeded_init`]), a resume where a checkpoint exists ([`Run::resume`]), then epochs
/// ([`Run::epoch`]: batches, validation, bookkeeping and checkpoint) until the budget, early
/// stopping or the hook ends it, and the best epoch's model ([`Run::finish`]).
pub fn train(
    prep: &Prepared,
    model_cfg: &ModelConfig,
    cfg: &TrainConfig,
    device: &Device,
    hook: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
) -> Result<TrainedModel> {
    cfg.validate()?;
    model_cfg.validate()?;
    check_fits(prep, model_cfg)?;
    let mut run = Run::new(prep, model_cfg, cfg, device)?;
    let mut model = seeded_init(model_cfg, cfg, &run.ad)?;
    let params = model.trainable_params();
    let mut stop = StopReason::Completed;
    if let Some(path) = cfg
        .checkpoint
        .as_deref()
        .filter(|p| cfg.resume && p.exists())
    {
        (model, stop) = run.resume(path, model, hook)?;
    }
    let steps_at_start = run.state.steps;
    if run.train_set.n == 0 {
        return Err(Error::Dataset("no training windows".into()));
    }
    while stop == StopReason::Completed && run.state.epoch < cfg.epochs {
        (model, stop) = run.epoch(model, hook)?;
    }
    run.finish(model, stop, steps_at_start, params)
}

/// The model's window, horizon and input width must be the data's.
fn check_fits(prep: &Prepared, model_cfg: &ModelConfig) -> Result<()> {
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
    Ok(())
}

/// The model's initial weights from `cfg.seed`. The device's generator is shared: seeding
/// and drawing the initial weights under one lock keeps a run's initialisation its own when
/// several train at once (bench jobs).
fn seeded_init(model_cfg: &ModelConfig, cfg: &TrainConfig, ad: &Device) -> Result<Predictor> {
    static INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _guard = INIT
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    ad.seed(cfg.seed);
    let m = model_cfg.init(ad)?;
    // burn draws a parameter's initial values lazily, at its first use: draw them all now,
    // while the lock is held
    struct Draw;
    impl burn::module::ModuleVisitor for Draw {
        fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
            let _ = param.val();
        }
    }
    burn::module::Module::visit(&m, &mut Draw);
    Ok(m)
}

/// A run's data, budget, optimizer and counters: everything but the model, which each stage
/// takes and returns by value (so that the optimiser updates parameters no one else holds,
/// in place).
struct Run<'a> {
    prep: &'a Prepared,
    model_cfg: &'a ModelConfig,
    cfg: &'a TrainConfig,
    device: &'a Device,
    ad: Device,
    base: Option<Baseline>,
    train_set: HostSet,
    val_ws: WindowSet,
    prep_fp: serde_json::Value,
    pools: Vec<rayon::ThreadPool>,
    optim: ModuleOptimizer,
    state: State,
    /// Windows per epoch, batches per epoch and the step budget `T`.
    per_epoch: usize,
    batches: usize,
    total: usize,
}

impl<'a> Run<'a> {
    fn new(
        prep: &'a Prepared,
        model_cfg: &'a ModelConfig,
        cfg: &'a TrainConfig,
        device: &'a Device,
    ) -> Result<Self> {
        let base = if model_cfg.ridge_residual {
            Some(fit_ridge(&prep.train, &prep.val, prep.dt)?)
        } else {
            None
        };
        let train_set = HostSet::new(&prep.train, &prep.standardizer, base.as_ref(), prep.dt);
        let n = train_set.n;
        let per_epoch = cfg.max_train_windows.map_or(n, |m| m.min(n));
        let batches = per_epoch.div_ceil(cfg.batch_size);
        Ok(Self {
            prep,
            model_cfg,
            cfg,
            device,
            ad: device.clone().autodiff(),
            base,
            train_set,
            val_ws: prep
                .val
                .subset(&evenly_spaced(prep.val.len(), cfg.max_val_windows)),
            prep_fp: data_fingerprint(prep),
            pools: replica_pools(cfg.replicas)?,
            optim: AdamWConfig::new()
                .with_weight_decay(cfg.weight_decay as f32)
                .with_grad_clipping(
                    cfg.grad_clip_norm
                        .map(|c| GradientClippingConfig::Norm(c as f32)),
                )
                .init(),
            state: State::new(),
            per_epoch,
            batches,
            total: cfg.total_steps(batches),
        })
    }

    /// Continues the checkpoint at `path`; the stop reason if there is nothing left to do
    /// (patience used up) or the hook stops at once.
    fn resume(
        &mut self,
        path: &Path,
        model: Predictor,
        hook: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
    ) -> Result<(Predictor, StopReason)> {
        let optim = std::mem::replace(&mut self.optim, AdamWConfig::new().init());
        let (model, optim, state) =
            checkpoint::resume(path, model, optim, self.model_cfg, &self.prep_fp, self.cfg)?;
        self.optim = optim;
        self.state = state;
        let mut stop = StopReason::Completed;
        if self.state.bad_epochs >= self.cfg.patience {
            stop = StopReason::EarlyStopped;
        }
        if hook(&Progress::Resumed {
            epochs_done: self.state.epoch,
        })
        .is_break()
        {
            stop = StopReason::Interrupted;
        }
        Ok((model, stop))
    }

    /// One epoch: the KAN grid update when due, the batches, validation, the best model and
    /// the checkpoint; the stop reason it ends with.
    fn epoch(
        &mut self,
        model: Predictor,
        hook: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
    ) -> Result<(Predictor, StopReason)> {
        if self.state.steps >= self.total {
            return Ok((model, StopReason::StepBudget));
        }
        let epoch = self.state.epoch;
        let t0 = Instant::now();
        let lr0 = self.cfg.lr_at(self.state.steps, self.total);
        let model = self.update_grid(model, epoch)?;
        let (model, mean) = self.train_batches(model, epoch, hook)?;
        let Some(train_mse) = mean else {
            return Ok((model, StopReason::Interrupted));
        };
        let valid = model.valid();
        let vm = evaluate_metrics(
            &valid,
            &self.val_ws,
            &self.prep.standardizer,
            self.base.as_ref(),
            self.prep.dt,
            self.device,
        )?;
        let stats = EpochStats {
            epoch,
            lr: lr0,
            steps: self.state.steps,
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
                batch: self.batches,
                loss: stats.val_mse,
            });
        }
        self.keep(&valid, stats.clone())?;
        if let Some(path) = &self.cfg.checkpoint {
            checkpoint::write(
                path,
                &model,
                &self.optim,
                self.model_cfg,
                &self.prep_fp,
                self.cfg,
                &self.state,
            )?;
        }
        let mut stop = StopReason::Completed;
        if self.state.bad_epochs >= self.cfg.patience {
            stop = StopReason::EarlyStopped;
        }
        if hook(&Progress::Epoch(stats)).is_break() {
            stop = StopReason::Interrupted;
        }
        Ok((model, stop))
    }

    /// The KAN grid refit on 1024 evenly spaced training windows, every `grid_update_every`
    /// epochs after the first and before `grid_update_until`.
    fn update_grid(&self, model: Predictor, epoch: usize) -> Result<Predictor> {
        let cfg = self.cfg;
        if self.model_cfg.head == crate::models::HeadKind::Kan
            && cfg.grid_update_every > 0
            && epoch.is_multiple_of(cfg.grid_update_every)
            && epoch < cfg.grid_update_until
            && epoch > 0
        {
            let idx: Vec<usize> = evenly_spaced(self.train_set.n, Some(1024));
            let (x, _) = self.train_set.batch(&idx, &self.ad);
            return model.update_grid(x, 0.01);
        }
        Ok(model)
    }

    /// The epoch's batches (a permutation seeded by `(seed, epoch)`, `per_epoch` windows);
    /// the mean training MSE, `None` when the hook stopped the run.
    fn train_batches(
        &mut self,
        mut model: Predictor,
        epoch: usize,
        hook: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
    ) -> Result<(Predictor, Option<f64>)> {
        let cfg = self.cfg;
        let mut perm: Vec<usize> = (0..self.train_set.n).collect();
        perm.shuffle(&mut ChaCha8Rng::seed_from_u64(
            cfg.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ epoch as u64,
        ));
        perm.truncate(self.per_epoch);
        let (mut sum, mut count) = (0.0, 0usize);
        for (bi, chunk) in perm.chunks(cfg.batch_size).enumerate() {
            if self.state.steps >= self.total {
                break;
            }
            let lr = cfg.lr_at(self.state.steps, self.total);
            let (l, grads) = step_grads(&model, &self.train_set, chunk, cfg, &self.pools, &self.ad);
            if !l.is_finite() {
                return Err(Error::Diverged {
                    epoch,
                    batch: bi,
                    loss: l,
                });
            }
            model = self.optim.step(lr, model, grads);
            self.state.steps += 1;
            sum += l * chunk.len() as f64;
            count += chunk.len();
            if hook(&Progress::Batch {
                epoch,
                epochs: cfg.epochs,
                batch: bi,
                batches: self.batches,
                loss: sum / count as f64,
            })
            .is_break()
            {
                return Ok((model, None));
            }
        }
        Ok((model, Some(sum / count.max(1) as f64)))
    }

    /// Early stopping's bookkeeping: the epoch's model kept if it is the best so far, the
    /// history and the counters advanced.
    fn keep(&mut self, valid: &Predictor, stats: EpochStats) -> Result<()> {
        let st = &mut self.state;
        st.seconds += stats.seconds;
        if stats.val_mse < st.best_val || st.best.is_empty() {
            st.best_val = stats.val_mse;
            st.best_epoch = stats.epoch;
            st.bad_epochs = 0;
            st.best = record_bytes(valid)?;
        } else {
            st.bad_epochs += 1;
        }
        st.history.push(stats);
        st.epoch += 1;
        Ok(())
    }

    /// The trained model: the best epoch's parameters (the last ones if no epoch ran).
    fn finish(
        self,
        model: Predictor,
        stop: StopReason,
        steps_at_start: usize,
        params: usize,
    ) -> Result<TrainedModel> {
        let best = if self.state.best.is_empty() {
            model.valid()
        } else {
            load_model_bytes(
                self.model_cfg.init(self.device)?,
                &self.state.best,
                self.cfg
                    .checkpoint
                    .as_deref()
                    .unwrap_or(Path::new("<memory>")),
            )?
        };
        let prep = self.prep;
        Ok(TrainedModel {
            model_config: self.model_cfg.clone(),
            data_config: prep.config.clone(),
            train_config: self.cfg.clone(),
            standardizer: prep.standardizer.clone(),
            split: prep.split.clone(),
            train_ids: prep.train_ids.clone(),
            dt: prep.dt,
            base: self.base,
            model: best,
            history: self.state.history,
            best_epoch: self.state.best_epoch,
            stop,
            train_seconds: self.state.seconds,
            steps_trained: self.state.steps - steps_at_start,
            params,
            device: self.device.clone(),
            host: OnceLock::new(),
        })
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::models::{EncoderKind, HeadKind};
    use burn::optim::GradientsParams;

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
