//! Windows: a sample anchored at step `t` is the observed history `p(t−W+1) … p(t)`
//! (optionally with Gaussian measurement noise of σ mm, seeded per trajectory) and the clean
//! future `p(t+1) … p(t+H)`, with a near-via flag per future step for the error split.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{DataConfig, Dataset, Trajectory};
use crate::error::{Error, Result};

/// What the network predicts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TargetKind {
    /// `p(t+h) − p(t)` (default).
    #[default]
    Displacement,
    /// `p(t+h)` (paper-faithful).
    Absolute,
}

/// How "near a via point" is decided for the via/segment error split. The dataset has no
/// via flag, so the default is a kinematic rule.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ViaRule {
    /// A step is near a via if it lies within `radius` steps of an interior local minimum of
    /// the Cartesian speed `|p(k+1) − p(k−1)|/(2Δt)` that is below `rel_speed` × the
    /// trajectory's peak speed (3-5-3 segments slow down at the via points).
    SpeedMinimum {
        /// Half-width of the "near" zone, steps (default 3 = 0.15 s).
        radius: usize,
        /// Speed threshold relative to the peak, in (0, 1] (default 0.6).
        rel_speed: f64,
    },
    /// Known via steps per trajectory id (e.g. recorded by the planner), with a radius.
    Steps {
        /// `(traj_id, via step indices)`.
        vias: Vec<(i64, Vec<usize>)>,
        /// Half-width, steps.
        radius: usize,
    },
}

impl Default for ViaRule {
    fn default() -> Self {
        Self::SpeedMinimum {
            radius: 3,
            rel_speed: 0.6,
        }
    }
}

impl ViaRule {
    /// Per-step "near via" flags of one trajectory.
    #[must_use]
    pub fn flags(&self, tr: &Trajectory) -> Vec<bool> {
        let n = tr.p.len();
        let mut near = vec![false; n];
        let mark = |near: &mut Vec<bool>, k: usize, r: usize| {
            for f in near
                .iter_mut()
                .take((k + r + 1).min(n))
                .skip(k.saturating_sub(r))
            {
                *f = true;
            }
        };
        match self {
            Self::SpeedMinimum { radius, rel_speed } => {
                if n < 3 {
                    return near;
                }
                let speed: Vec<f64> = (1..n - 1).map(|k| dist(tr.p[k + 1], tr.p[k - 1])).collect();
                let peak = speed.iter().copied().fold(0.0, f64::max);
                for j in 1..speed.len().saturating_sub(1) {
                    if speed[j] <= speed[j - 1]
                        && speed[j] < speed[j + 1]
                        && speed[j] < rel_speed * peak
                    {
                        mark(&mut near, j + 1, *radius);
                    }
                }
            }
            Self::Steps { vias, radius } => {
                if let Some((_, steps)) = vias.iter().find(|(id, _)| *id == tr.id) {
                    for &k in steps {
                        mark(&mut near, k, *radius);
                    }
                }
            }
        }
        near
    }
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Windows of one split part. Flat row-major arrays; `N` windows.
#[derive(Clone, Debug, Default)]
pub struct WindowSet {
    /// `W`.
    pub window: usize,
    /// `H`.
    pub horizon: usize,
    /// Observed (possibly noisy) history, `[N][W]` positions, m; the last one is the anchor.
    pub hist: Vec<[f64; 3]>,
    /// Clean future positions, `[N][H]`, m.
    pub future: Vec<[f64; 3]>,
    /// Near-via flag of each future step, `[N][H]`.
    pub near_via: Vec<bool>,
    /// Trajectory index (into the dataset) of each window, `[N]`.
    pub traj: Vec<usize>,
    /// Anchor step `t` of each window, `[N]`.
    pub step: Vec<usize>,
}

/// At most `max` indices of `0..n`, evenly spaced (all of them when `max` is `None` or ≥ `n`).
#[must_use]
pub fn evenly_spaced(n: usize, max: Option<usize>) -> Vec<usize> {
    match max {
        Some(m) if m < n => (0..m).map(|i| i * n / m.max(1)).collect(),
        _ => (0..n).collect(),
    }
}

impl WindowSet {
    /// The windows at `idx`, in that order.
    #[must_use]
    pub fn subset(&self, idx: &[usize]) -> WindowSet {
        let mut out = WindowSet {
            window: self.window,
            horizon: self.horizon,
            ..WindowSet::default()
        };
        for &i in idx {
            out.hist.extend_from_slice(self.history(i));
            out.future.extend_from_slice(self.future_of(i));
            out.near_via
                .extend_from_slice(&self.near_via[i * self.horizon..(i + 1) * self.horizon]);
            out.traj.push(self.traj[i]);
            out.step.push(self.step[i]);
        }
        out
    }

    /// Number of windows `N`.
    #[must_use]
    pub fn len(&self) -> usize {
        self.traj.len()
    }

    /// Whether there are no windows.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.traj.is_empty()
    }

    /// History of window `i`, `[W]`.
    #[must_use]
    pub fn history(&self, i: usize) -> &[[f64; 3]] {
        &self.hist[i * self.window..(i + 1) * self.window]
    }

    /// Anchor `p(t)` of window `i` (observed).
    #[must_use]
    pub fn anchor(&self, i: usize) -> [f64; 3] {
        self.hist[(i + 1) * self.window - 1]
    }

    /// Clean future of window `i`, `[H]`.
    #[must_use]
    pub fn future_of(&self, i: usize) -> &[[f64; 3]] {
        &self.future[i * self.horizon..(i + 1) * self.horizon]
    }

    /// Cut windows from the listed trajectories with anchor stride `stride`.
    pub fn build(
        ds: &Dataset,
        trajs: &[usize],
        cfg: &DataConfig,
        stride: usize,
        noise_seed: u64,
    ) -> Result<Self> {
        let (w, h) = (cfg.window, cfg.horizon);
        let mut out = Self {
            window: w,
            horizon: h,
            ..Self::default()
        };
        let sigma = cfg.noise_mm * 1e-3;
        for &ti in trajs {
            let tr = ds.trajectories.get(ti).ok_or_else(|| {
                Error::Dataset(format!(
                    "trajectory index {ti} out of range {}",
                    ds.trajectories.len()
                ))
            })?;
            let n = tr.p.len();
            if n < w + h {
                continue;
            }
            let mut rng = ChaCha8Rng::seed_from_u64(
                noise_seed ^ (tr.id as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
            );
            let observed: Vec<[f64; 3]> = if sigma > 0.0 {
                tr.p.iter()
                    .map(|p| p.map(|v| v + sigma * gaussian(&mut rng)))
                    .collect()
            } else {
                tr.p.clone()
            };
            let flags = cfg.via.flags(tr);
            let mut t = w - 1;
            while t + h < n {
                out.hist.extend_from_slice(&observed[t + 1 - w..=t]);
                out.future.extend_from_slice(&tr.p[t + 1..=t + h]);
                out.near_via.extend_from_slice(&flags[t + 1..=t + h]);
                out.traj.push(ti);
                out.step.push(t);
                t += stride;
            }
        }
        Ok(out)
    }

    /// Target of window `i`, horizon `k` (0-based), in metres.
    #[must_use]
    pub fn raw_target(&self, i: usize, k: usize, kind: TargetKind) -> [f64; 3] {
        let f = self.future[i * self.horizon + k];
        match kind {
            TargetKind::Absolute => f,
            TargetKind::Displacement => {
                let a = self.anchor(i);
                [f[0] - a[0], f[1] - a[1], f[2] - a[2]]
            }
        }
    }
}

pub(crate) fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    // Box–Muller.
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::synthetic;

    #[test]
    fn noise_touches_history_only() {
        let ds = synthetic(5, 40, 0.05, 1);
        let cfg = DataConfig {
            noise_mm: 1.0,
            ..DataConfig::default()
        };
        let w = WindowSet::build(&ds, &[0], &cfg, 1, 3).unwrap();
        let clean = &ds.trajectories[0].p;
        assert_eq!(w.future_of(0), &clean[10..20]);
        let d = w.anchor(0)[0] - clean[9][0];
        assert!(d != 0.0 && d.abs() < 0.006);
    }

    /// A straight line along x whose step lengths `u_k` (`p(k+1) = p(k) + u_k`) are 1 except
    /// at three dips, so the central speed `u_(k−1) + u_k` (peak 2) has interior minima at
    /// steps 2 (0.2), 10 (1.4) and 40 (0.4): with the threshold 0.6 × 2 = 1.2 the minima at 2
    /// and 40 are vias and the shallow one at 10 is not.
    fn dipped_line() -> Trajectory {
        let n = 61;
        let mut u = vec![1.0; n - 1];
        for (k, v) in [
            (1, 0.1),
            (2, 0.1),
            (9, 0.7),
            (10, 0.7),
            (39, 0.2),
            (40, 0.2),
        ] {
            u[k] = v;
        }
        let mut p = vec![[0.0; 3]];
        for v in &u {
            let last = p[p.len() - 1];
            p.push([last[0] + v, 0.0, 0.0]);
        }
        Trajectory {
            id: 7,
            t: (0..n).map(|k| k as f64 * 0.05).collect(),
            p,
        }
    }

    fn flagged(flags: &[bool]) -> Vec<usize> {
        flags
            .iter()
            .enumerate()
            .filter_map(|(k, &f)| f.then_some(k))
            .collect()
    }

    #[test]
    fn via_rule_finds_speed_minima() {
        let tr = dipped_line();
        let flags = ViaRule::default().flags(&tr);
        assert_eq!(flags.len(), 61);
        // Radius 3 around steps 2 (cut at step 0) and 40; nothing around the shallow 10.
        let want: Vec<usize> = (0..=5).chain(37..=43).collect();
        assert_eq!(flagged(&flags), want);
        // A looser threshold takes the shallow minimum too (1.4 < 0.8 × 2), radius 1.
        let loose = ViaRule::SpeedMinimum {
            radius: 1,
            rel_speed: 0.8,
        }
        .flags(&tr);
        assert_eq!(flagged(&loose), [1, 2, 3, 9, 10, 11, 39, 40, 41]);
        // Known steps: 40 ± 2 of trajectory 0, nothing for a trajectory not listed.
        let ds = synthetic(1, 121, 0.05, 2);
        let rule = ViaRule::Steps {
            vias: vec![(0, vec![40])],
            radius: 2,
        };
        assert_eq!(
            flagged(&rule.flags(&ds.trajectories[0])),
            [38, 39, 40, 41, 42]
        );
        assert!(flagged(&rule.flags(&tr)).is_empty());
    }
}
