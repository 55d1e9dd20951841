//! Motion prediction for vservo (Hao et al., Electronics 2024, 13, 3487, §3.4 and §4.4).
//!
//! Predicts the end-effector positions `p(t+1) … p(t+H)` (m) from the last `W` observed
//! positions, with eight networks ({LSTM, BiLSTM, TCN, Transformer} encoders × {MLP, KAN}
//! heads) and five classical baselines, under a protocol the paper leaves out: split by
//! trajectory, train-only standardisation, displacement targets, per-horizon metrics in mm
//! and R² on displacements (R² on positions cannot rank anything: "no motion" scores ≈ 0.97).
//!
//! burn 0.22 without a backend parameter: functions take `&Device`; the CLI picks it once
//! (see [`default_device`]) and [`train::train`] enables autodiff itself. Backends are Cargo
//! features: `flex` (default, pure-Rust CPU), `ndarray`, `wgpu`.
//!
//! # Use
//!
//! ```text
//! let ds    = data::load_dataset(path)?;                       // CSV or Parquet (plan crate)
//! let (tm, ev) = folder::train_folder(&ds, &DataConfig::default(),
//!                    &ModelConfig::from_name("bilstm-kan+ridge")?, &TrainConfig::default(),
//!                    dir, &device, &mut |_| ControlFlow::Continue(()))?;
//! let tm    = train::load_model(dir, &device)?;                 // model.safetensors + model.json
//! let next  = tm.predict(&last_w_positions)?;                   // p(t+1) … p(t+H), m
//! let ev    = eval::eval_on_dataset(&tm, &ds, &device)?;        // with the five baselines
//! let r     = bench::bench(&ds, &BenchConfig::quick(), &device, &mut hook)?;
//! ```
//!
//! Trained models are safetensors weights beside a JSON config ([`train::save_model`]);
//! training checkpoints use a checksummed container ([`store`]).

pub mod baselines;
pub mod bench;
pub mod data;
pub mod error;
pub mod eval;
pub mod figures;
#[cfg(feature = "flex")]
mod flex_ops;
pub mod folder;
pub mod fused;
pub mod host;
pub mod kan;
mod kernels;
pub mod metrics;
pub mod models;
pub mod store;
pub mod tcn;
#[cfg(test)]
mod testing;
pub mod train;
pub mod transformer;

pub use error::{Error, Result};

/// The device of the enabled backend features, in burn's order (wgpu before flex before
/// ndarray; the `BURN_DEVICE` environment variable overrides).
#[must_use]
pub fn default_device() -> burn::tensor::Device {
    burn::tensor::Device::default()
}
