//! Network inputs and targets in standardised units, with every statistic fitted on training
//! windows only and stored with the model.
//!
//! Inputs per history step `k` of a window anchored at `p(t)` ([`InputKind`]), in this order:
//! - when `absolute_inputs` is on: the standardised position `(p_k − μ_p)/σ_p` (3);
//! - offsets (`Offsets`, `Both`): `(p_k − p(t))/σ_rel` (3);
//! - differences (`Differences`, `Both`): backward differences `Δp_k = p_k − p_{k−1}`,
//!   `Δ²p_k`, `Δ³p_k` (velocity, acceleration and jerk times `Δt`, `Δt²`, `Δt³`), each divided
//!   by its own per-axis σ, zero where the window has too few earlier samples (9).
//!
//! A single pooled σ for offsets leaves the velocity the history carries at ~0.2 input units
//! and the acceleration at ~0.01; differences standardised separately put each at unit scale.
//!
//! Targets are `d_h = p(t+h) − p(t)` (displacement, default) or `p(t+h)`, standardised per
//! horizon and axis: `(d_h − μ_h)/σ_h`.

use serde::{Deserialize, Serialize};

use super::{TargetKind, WindowSet};
use crate::error::{Error, Result};

/// Which relative features a history step carries (module doc).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InputKind {
    /// Offsets from the anchor (3 features).
    Offsets,
    /// First, second and third differences (9 features).
    Differences,
    /// Both (12 features; default).
    #[default]
    Both,
}

impl InputKind {
    /// Relative features per step.
    #[must_use]
    pub fn width(self) -> usize {
        match self {
            Self::Offsets => 3,
            Self::Differences => 9,
            Self::Both => 12,
        }
    }

    /// Name on the CLI and in tables.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Offsets => "offsets",
            Self::Differences => "differences",
            Self::Both => "both",
        }
    }
}

/// Input features per step for these options.
#[must_use]
pub fn input_width(inputs: InputKind, absolute_inputs: bool) -> usize {
    inputs.width() + if absolute_inputs { 3 } else { 0 }
}

/// Per-axis standardisation fitted on training windows.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Standardizer {
    /// Position mean μ_p, m.
    pub pos_mean: [f64; 3],
    /// Position std σ_p, m.
    pub pos_std: [f64; 3],
    /// Std of history offsets from the anchor σ_rel, m.
    pub rel_std: [f64; 3],
    /// Std of the first, second and third differences `[order−1][axis]`, m.
    #[serde(default = "unit_diff_std")]
    pub diff_std: [[f64; 3]; 3],
    /// Target mean per horizon μ_h, m (`[H][3]`).
    pub target_mean: Vec<[f64; 3]>,
    /// Target std per horizon σ_h, m (`[H][3]`).
    pub target_std: Vec<[f64; 3]>,
    /// Target kind the target statistics refer to.
    pub target: TargetKind,
    /// Whether inputs include absolute positions.
    pub absolute_inputs: bool,
    /// Relative input features.
    #[serde(default = "offsets")]
    pub inputs: InputKind,
}

fn unit_diff_std() -> [[f64; 3]; 3] {
    [[1.0; 3]; 3]
}

fn offsets() -> InputKind {
    InputKind::Offsets
}

pub(crate) fn mean_std(vals: impl Iterator<Item = [f64; 3]>) -> ([f64; 3], [f64; 3]) {
    let mut n = 0.0;
    let mut s = [0.0; 3];
    let mut s2 = [0.0; 3];
    for v in vals {
        n += 1.0;
        for a in 0..3 {
            s[a] += v[a];
            s2[a] += v[a] * v[a];
        }
    }
    let n = f64::max(n, 1.0);
    let mean = s.map(|v| v / n);
    let std = [0, 1, 2].map(|a| {
        let var = (s2[a] / n - mean[a] * mean[a]).max(0.0);
        // Floor keeps a constant axis from dividing by zero (1 nm).
        var.sqrt().max(1e-9)
    });
    (mean, std)
}

/// Backward differences of orders 1…3 of `hist` at each step, `[W][order][axis]`; `None`
/// where the window lacks earlier samples.
fn differences(hist: &[[f64; 3]]) -> Vec<[Option<[f64; 3]>; 3]> {
    let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let mut out = Vec::with_capacity(hist.len());
    for k in 0..hist.len() {
        let d1 = |k: usize| sub(hist[k], hist[k - 1]);
        let d2 = |k: usize| sub(d1(k), d1(k - 1));
        let d3 = |k: usize| sub(d2(k), d2(k - 1));
        out.push([
            (k >= 1).then(|| d1(k)),
            (k >= 2).then(|| d2(k)),
            (k >= 3).then(|| d3(k)),
        ]);
    }
    out
}

impl Standardizer {
    /// Fit on training windows.
    pub fn fit(
        train: &WindowSet,
        kind: TargetKind,
        absolute_inputs: bool,
        inputs: InputKind,
    ) -> Result<Self> {
        if train.is_empty() {
            return Err(Error::Dataset(
                "no training windows (trajectories shorter than W + H?)".into(),
            ));
        }
        let (pos_mean, pos_std) = mean_std(train.hist.iter().copied());
        let (_, rel_std) = mean_std((0..train.len()).flat_map(|i| {
            let a = train.anchor(i);
            train
                .history(i)
                .iter()
                .map(move |p| [p[0] - a[0], p[1] - a[1], p[2] - a[2]])
        }));
        let diffs: Vec<_> = (0..train.len())
            .flat_map(|i| differences(train.history(i)))
            .collect();
        // Differences are centred at zero by symmetry of motion: use the RMS, not the std.
        let diff_std = [0, 1, 2].map(|o| {
            let (m, s) = mean_std(diffs.iter().filter_map(|d| d[o]));
            [0, 1, 2].map(|a| (s[a] * s[a] + m[a] * m[a]).sqrt().max(1e-9))
        });
        let mut target_mean = Vec::with_capacity(train.horizon);
        let mut target_std = Vec::with_capacity(train.horizon);
        for k in 0..train.horizon {
            let (m, s) = mean_std((0..train.len()).map(|i| train.raw_target(i, k, kind)));
            target_mean.push(m);
            target_std.push(s);
        }
        Ok(Self {
            pos_mean,
            pos_std,
            rel_std,
            diff_std,
            target_mean,
            target_std,
            target: kind,
            absolute_inputs,
            inputs,
        })
    }

    /// Input features per step.
    #[must_use]
    pub fn d_input(&self) -> usize {
        input_width(self.inputs, self.absolute_inputs)
    }

    /// Network inputs of one history `[W]` (m), appended to `out` (`W · d_input` values).
    pub fn push_inputs(&self, hist: &[[f64; 3]], out: &mut Vec<f32>) {
        let a = hist[hist.len() - 1];
        let diffs = differences(hist);
        for (p, d) in hist.iter().zip(&diffs) {
            if self.absolute_inputs {
                out.extend(
                    [0, 1, 2].map(|ax| ((p[ax] - self.pos_mean[ax]) / self.pos_std[ax]) as f32),
                );
            }
            if self.inputs != InputKind::Differences {
                out.extend([0, 1, 2].map(|ax| ((p[ax] - a[ax]) / self.rel_std[ax]) as f32));
            }
            if self.inputs != InputKind::Offsets {
                for (o, v) in d.iter().enumerate() {
                    let v = v.unwrap_or([0.0; 3]);
                    out.extend([0, 1, 2].map(|ax| (v[ax] / self.diff_std[o][ax]) as f32));
                }
            }
        }
    }

    /// Network inputs for all windows: `[N, W, d_input]` flattened.
    #[must_use]
    pub fn inputs(&self, ws: &WindowSet) -> Vec<f32> {
        let mut out = Vec::with_capacity(ws.len() * ws.window * self.d_input());
        for i in 0..ws.len() {
            self.push_inputs(ws.history(i), &mut out);
        }
        out
    }

    /// Standardised targets: `[N, H, 3]` flattened.
    #[must_use]
    pub fn targets(&self, ws: &WindowSet) -> Vec<f32> {
        let mut out = Vec::with_capacity(ws.len() * ws.horizon * 3);
        for i in 0..ws.len() {
            for k in 0..ws.horizon {
                let r = ws.raw_target(i, k, self.target);
                let z =
                    [0, 1, 2].map(|ax| (r[ax] - self.target_mean[k][ax]) / self.target_std[k][ax]);
                out.extend(z.map(|v| v as f32));
            }
        }
        out
    }

    /// Standardised target value → absolute position (m) for window anchor `anchor`.
    #[must_use]
    pub fn to_position(&self, z: [f64; 3], k: usize, anchor: [f64; 3]) -> [f64; 3] {
        let v = [0, 1, 2].map(|a| z[a] * self.target_std[k][a] + self.target_mean[k][a]);
        match self.target {
            TargetKind::Absolute => v,
            TargetKind::Displacement => [anchor[0] + v[0], anchor[1] + v[1], anchor[2] + v[2]],
        }
    }

    /// Absolute position (m) → standardised target units.
    #[must_use]
    pub fn to_standard(&self, p: [f64; 3], k: usize, anchor: [f64; 3]) -> [f64; 3] {
        let r = match self.target {
            TargetKind::Absolute => p,
            TargetKind::Displacement => [p[0] - anchor[0], p[1] - anchor[1], p[2] - anchor[2]],
        };
        [0, 1, 2].map(|a| (r[a] - self.target_mean[k][a]) / self.target_std[k][a])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::{DataConfig, prepare, synthetic};

    #[test]
    fn differences_are_unit_scale_and_widths_add_up() {
        let ds = synthetic(20, 80, 0.05, 4);
        for inputs in [InputKind::Offsets, InputKind::Differences, InputKind::Both] {
            for absolute_inputs in [false, true] {
                let cfg = DataConfig {
                    inputs,
                    absolute_inputs,
                    ..DataConfig::default()
                };
                let p = prepare(&ds, &cfg).unwrap();
                let d = p.standardizer.d_input();
                assert_eq!(d, cfg.d_input());
                let x = p.standardizer.inputs(&p.train);
                assert_eq!(x.len(), p.train.len() * 10 * d);
                if inputs == InputKind::Differences && !absolute_inputs {
                    // First differences (velocity) over all steps that have one: RMS 1.
                    let n = p.train.len();
                    let ms = (0..n)
                        .flat_map(|i| (1..10).map(move |k| (i * 10 + k) * d))
                        .map(|o| f64::from(x[o]).powi(2))
                        .sum::<f64>()
                        / (n * 9) as f64;
                    assert!((ms - 1.0).abs() < 1e-3, "{ms}");
                    // First step has no earlier sample: zero.
                    assert_eq!(x[0], 0.0);
                }
            }
        }
    }
}
