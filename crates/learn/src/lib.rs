//! Motion prediction for vservo (Hao et al., Electronics 2024, 13, 3487, §3.4 and §4.4).
//!
//! Predicts the end-effector positions `p(t+1) … p(t+H)` (m) from the last `W` observed
//! positions, with eight networks ({LSTM, BiLSTM, TCN, Transformer} encoders × {MLP, KAN}
//! heads) and five classical baselines, under a protocol the paper leaves out: split by
//! trajectory, train-only standardisation, displacement targets, per-horizon metrics in mm
//! and R² on displacements (R² on positions cannot rank anything: "no motion" scores ≈ 0.97).
//!
//! burn 0.22 without a backend parameter: functions take `&Device`; the CLI picks it once
//! (see [`default_device`]) and the trainer enables autodiff itself.

pub mod baselines;
pub mod data;
pub mod error;
pub mod kan;
pub mod metrics;

pub use error::{Error, Result};

/// The device selected by the enabled backend feature: burn-flex (default), else ndarray,
/// else the first wgpu device.
#[must_use]
pub fn default_device() -> burn::tensor::Device {
    burn::tensor::Device::default()
}
