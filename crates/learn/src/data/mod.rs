//! Trajectory datasets for the predictors: reading ([`io`], through the plan crate's reader),
//! the by-trajectory split ([`split`]), windows ([`windows`]) and standardisation
//! ([`standardize`]). Positions are in metres; metrics report millimetres.
//!
//! Protocol (the paper gives none):
//! - split by trajectory id with a seeded hash, 70/10/20 by default ([`split`]); never by row;
//! - a sample is anchored at step `t`: the history `p(t−W+1) … p(t)` (optionally with Gaussian
//!   measurement noise of σ mm) and the clean future `p(t+1) … p(t+H)`;
//! - network inputs per history step: standardised absolute position, offsets from the anchor
//!   and/or standardised differences ([`standardize`]);
//! - targets are `d_h = p(t+h) − p(t)` (default) or `p(t+h)` ([`TargetKind`]), standardised
//!   per horizon and axis. All statistics are fitted on train windows only and stored with the
//!   model ([`Standardizer`]).

pub mod io;
pub mod split;
pub mod standardize;
pub mod windows;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

pub use io::{load_dataset, parse_csv};
pub use split::{Part, Split, SplitConfig, split_by_trajectory};
pub use standardize::{InputKind, Standardizer, input_width};
pub use windows::{TargetKind, ViaRule, WindowSet, evenly_spaced};

/// One trajectory: sample times (s) and end-effector positions (m).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// `traj_id` in the file.
    pub id: i64,
    /// Sample times, s.
    pub t: Vec<f64>,
    /// Positions `[x, y, z]`, m.
    pub p: Vec<[f64; 3]>,
}

/// A set of trajectories.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Dataset {
    /// Trajectories in file order of first appearance.
    pub trajectories: Vec<Trajectory>,
}

impl Dataset {
    /// Control period estimated as the median sample spacing, s (0.05 for the plan crate).
    #[must_use]
    pub fn median_dt(&self) -> Option<f64> {
        let mut d: Vec<f64> = self
            .trajectories
            .iter()
            .flat_map(|tr| tr.t.windows(2).map(|w| w[1] - w[0]))
            .filter(|v| v.is_finite() && *v > 0.0)
            .collect();
        if d.is_empty() {
            return None;
        }
        d.sort_by(f64::total_cmp);
        Some(d[d.len() / 2])
    }

    /// Total number of rows.
    #[must_use]
    pub fn rows(&self) -> usize {
        self.trajectories.iter().map(|t| t.p.len()).sum()
    }

    /// The first `n` trajectories (all of them when there are fewer), for a quicker run.
    ///
    /// # Errors
    /// [`Error::InvalidConfig`] for `n < 10`: fewer cannot fill a 70/10/20 split by trajectory.
    pub fn truncated(mut self, n: usize) -> Result<Self> {
        if n < 10 {
            return Err(Error::InvalidConfig {
                field: "trajectories",
                value: n.to_string(),
                expected: "at least 10, for a 70/10/20 split by trajectory",
            });
        }
        self.trajectories.truncate(n);
        Ok(self)
    }
}

/// Windowing and target options.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DataConfig {
    /// History length `W`, samples (default 10).
    pub window: usize,
    /// Horizons `1…H` control periods (default 10 = 0.5 s at 0.05 s).
    pub horizon: usize,
    /// Target kind (default displacement).
    pub target: TargetKind,
    /// Std of Gaussian noise added to observed history positions, mm (default 0).
    pub noise_mm: f64,
    /// Anchor stride for training windows, samples (default 1; val/test always use 1).
    pub train_stride: usize,
    /// Split fractions and seed.
    pub split: SplitConfig,
    /// Near-via rule for the error split.
    pub via: ViaRule,
    /// Seed of the measurement noise (default 7).
    pub noise_seed: u64,
    /// Feed standardised absolute positions besides the relative features (default true).
    pub absolute_inputs: bool,
    /// Relative input features (default both offsets and differences, see
    /// [`InputKind`]).
    #[serde(default = "legacy_offsets")]
    pub inputs: InputKind,
}

/// Model files written before `inputs` existed used offsets.
fn legacy_offsets() -> InputKind {
    InputKind::Offsets
}

impl Default for DataConfig {
    fn default() -> Self {
        Self {
            window: 10,
            horizon: 10,
            target: TargetKind::Displacement,
            noise_mm: 0.0,
            train_stride: 1,
            split: SplitConfig::default(),
            via: ViaRule::default(),
            noise_seed: 7,
            absolute_inputs: true,
            inputs: InputKind::default(),
        }
    }
}

impl DataConfig {
    /// Input features per history step ([`standardize`]).
    #[must_use]
    pub fn d_input(&self) -> usize {
        input_width(self.inputs, self.absolute_inputs)
    }

    /// Range checks: `W ≥ 3` (the constant-acceleration baseline needs 3), `H ≥ 1`,
    /// stride ≥ 1, noise ≥ 0.
    pub fn validate(&self) -> Result<()> {
        let bad = |field, value: String, expected| Error::InvalidConfig {
            field,
            value,
            expected,
        };
        if self.window < 3 {
            return Err(bad("window", self.window.to_string(), ">= 3"));
        }
        if self.horizon == 0 {
            return Err(bad("horizon", "0".into(), ">= 1"));
        }
        if self.train_stride == 0 {
            return Err(bad("train_stride", "0".into(), ">= 1"));
        }
        if !(self.noise_mm >= 0.0 && self.noise_mm.is_finite()) {
            return Err(bad("noise_mm", self.noise_mm.to_string(), ">= 0"));
        }
        Ok(())
    }
}

/// A dataset prepared for one experiment: split, fitted statistics and windows.
#[derive(Clone, Debug)]
pub struct Prepared {
    /// The options used.
    pub config: DataConfig,
    /// Control period, s.
    pub dt: f64,
    /// Trajectory split.
    pub split: Split,
    /// `traj_id`s of the training trajectories.
    pub train_ids: Vec<i64>,
    /// Statistics fitted on `train`.
    pub standardizer: Standardizer,
    /// Training windows (stride `train_stride`).
    pub train: WindowSet,
    /// Validation windows (stride 1).
    pub val: WindowSet,
    /// Test windows (stride 1).
    pub test: WindowSet,
}

/// Split, window and standardise `ds`.
pub fn prepare(ds: &Dataset, cfg: &DataConfig) -> Result<Prepared> {
    cfg.validate()?;
    io::check(ds)?;
    let split = split_by_trajectory(ds, &cfg.split)?;
    let dt = ds
        .median_dt()
        .ok_or_else(|| Error::Dataset("cannot estimate the sample period".into()))?;
    let train = WindowSet::build(ds, &split.train, cfg, cfg.train_stride, cfg.noise_seed)?;
    let val = WindowSet::build(ds, &split.val, cfg, 1, cfg.noise_seed.wrapping_add(1))?;
    let test = WindowSet::build(ds, &split.test, cfg, 1, cfg.noise_seed.wrapping_add(2))?;
    if val.is_empty() || test.is_empty() {
        return Err(Error::Dataset(
            "validation or test part has no windows".into(),
        ));
    }
    let standardizer = Standardizer::fit(&train, cfg.target, cfg.absolute_inputs, cfg.inputs)?;
    let train_ids = split.train.iter().map(|&i| ds.trajectories[i].id).collect();
    Ok(Prepared {
        config: cfg.clone(),
        dt,
        split,
        train_ids,
        standardizer,
        train,
        val,
        test,
    })
}

/// Synthetic smooth trajectories for tests and demos: `n` trajectories of `len` samples at
/// `dt`, each 3 cubic Hermite segments through random vias in a 0.5 m cube, at rest at both
/// ends and with random non-zero via velocities; seeded.
#[must_use]
pub fn synthetic(n: usize, len: usize, dt: f64, seed: u64) -> Dataset {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut trajectories = Vec::with_capacity(n);
    for id in 0..n {
        let segs = 3usize;
        let pts: Vec<[f64; 3]> = (0..=segs)
            .map(|_| [0, 1, 2].map(|_| rng.random_range(-0.25..0.25) + 0.8))
            .collect();
        // Via velocities: small, zero at the ends.
        let vel: Vec<[f64; 3]> = (0..=segs)
            .map(|k| {
                if k == 0 || k == segs {
                    [0.0; 3]
                } else {
                    [0, 1, 2].map(|_| rng.random_range(-0.1..0.1))
                }
            })
            .collect();
        let total = (len - 1) as f64 * dt;
        let seg_t = total / segs as f64;
        let mut t = Vec::with_capacity(len);
        let mut p = Vec::with_capacity(len);
        for k in 0..len {
            let tk = k as f64 * dt;
            let s = ((tk / seg_t).floor() as usize).min(segs - 1);
            let tau = (tk - s as f64 * seg_t) / seg_t;
            let q = [0, 1, 2].map(|a| {
                // Cubic Hermite on the segment (C¹ across vias).
                let (p0, p1) = (pts[s][a], pts[s + 1][a]);
                let (m0, m1) = (vel[s][a] * seg_t, vel[s + 1][a] * seg_t);
                let (t2, t3) = (tau * tau, tau * tau * tau);
                (2.0 * t3 - 3.0 * t2 + 1.0) * p0
                    + (t3 - 2.0 * t2 + tau) * m0
                    + (-2.0 * t3 + 3.0 * t2) * p1
                    + (t3 - t2) * m1
            });
            t.push(tk);
            p.push(q);
        }
        trajectories.push(Trajectory {
            id: id as i64,
            t,
            p,
        });
    }
    Dataset { trajectories }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_never_cross_split_and_standardise_on_train() {
        let ds = synthetic(30, 60, 0.05, 3);
        let cfg = DataConfig::default();
        let p = prepare(&ds, &cfg).unwrap();
        for (set, part) in [(&p.train, &p.split.train), (&p.test, &p.split.test)] {
            assert!(set.traj.iter().all(|t| part.contains(t)));
        }
        // 60 samples, W=10, H=10 → 41 windows per trajectory.
        assert_eq!(p.test.len(), 41 * p.split.test.len());
        let z = p.standardizer.targets(&p.train);
        let n = z.len() as f64;
        let mean: f64 = z.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
        let var: f64 = z.iter().map(|&v| f64::from(v).powi(2)).sum::<f64>() / n;
        assert!(
            mean.abs() < 1e-4 && (var - 1.0).abs() < 1e-3,
            "{mean} {var}"
        );
        // Round trip standardised ↔ position.
        let i = 5;
        let a = p.test.anchor(i);
        let f = p.test.future_of(i)[3];
        let back = p
            .standardizer
            .to_position(p.standardizer.to_standard(f, 3, a), 3, a);
        for ax in 0..3 {
            assert!((back[ax] - f[ax]).abs() < 1e-12);
        }
    }
}
