//! Classical predictors every table carries. No burn: plain f64 on the observed history.
//!
//! With history `p(t−W+1) … p(t)` and period `Δt`, horizon `h` (`τ = hΔt`):
//! - hold: `p̂ = p(t)`;
//! - constant velocity: `v = (p(t) − p(t−1))/Δt`, `p̂ = p(t) + vτ`;
//! - constant acceleration: `v = (3p(t) − 4p(t−1) + p(t−2))/(2Δt)`,
//!   `a = (p(t) − 2p(t−1) + p(t−2))/Δt²`, `p̂ = p(t) + vτ + aτ²/2`;
//! - Kalman: per axis, state `[p, v, a]`, white-jerk process noise of spectral density `q`
//!   (m²/s⁵), measurement noise `r` (m²); filtered over the window from a diffuse prior, then
//!   propagated `h` steps. `(q, r)` are chosen on training windows by grid search;
//! - ridge: `d̂ = A · [p(t−j) − p(t)]_{j=1…W−1} + b`, one linear map to all horizons and axes,
//!   `λ` chosen on validation windows.

use nalgebra::{DMatrix, Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::data::{WindowSet, evenly_spaced};
use crate::error::{Error, Result};

/// A fitted classical predictor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Baseline {
    /// Last position.
    Hold,
    /// Constant velocity.
    ConstVel,
    /// Constant acceleration.
    ConstAcc,
    /// Constant-acceleration Kalman filter.
    Kalman {
        /// Jerk spectral density, m²/s⁵.
        q: f64,
        /// Measurement variance, m².
        r: f64,
    },
    /// Ridge regression on the last `W` positions.
    Ridge {
        /// Regularisation weight chosen on validation.
        lambda: f64,
        /// Weights `[(3(W−1) + 1) × 3H]`, row-major, last row the bias.
        weights: Vec<f64>,
        /// Feature count `3(W−1)`.
        n_features: usize,
    },
}

impl Baseline {
    /// Short name for tables.
    #[must_use]
    pub fn name(&self) -> &'static str {
        match self {
            Self::Hold => "hold",
            Self::ConstVel => "const-vel",
            Self::ConstAcc => "const-acc",
            Self::Kalman { .. } => "kalman-ca",
            Self::Ridge { .. } => "ridge",
        }
    }

    /// Predict the absolute positions `[H]` (m) from a history `[W]` (m).
    #[must_use]
    pub fn predict(&self, hist: &[[f64; 3]], horizon: usize, dt: f64) -> Vec<[f64; 3]> {
        let w = hist.len();
        let p0 = hist[w - 1];
        let p1 = hist[w.saturating_sub(2)];
        let p2 = hist[w.saturating_sub(3)];
        let extrap = |v: [f64; 3], a: [f64; 3]| {
            (1..=horizon)
                .map(|h| {
                    let tau = h as f64 * dt;
                    [0, 1, 2].map(|i| p0[i] + v[i] * tau + 0.5 * a[i] * tau * tau)
                })
                .collect()
        };
        match self {
            Self::Hold => vec![p0; horizon],
            Self::ConstVel => extrap([0, 1, 2].map(|i| (p0[i] - p1[i]) / dt), [0.0; 3]),
            Self::ConstAcc => extrap(
                [0, 1, 2].map(|i| (3.0 * p0[i] - 4.0 * p1[i] + p2[i]) / (2.0 * dt)),
                [0, 1, 2].map(|i| (p0[i] - 2.0 * p1[i] + p2[i]) / (dt * dt)),
            ),
            Self::Kalman { q, r } => kalman_predict(hist, horizon, dt, *q, *r),
            Self::Ridge {
                weights,
                n_features,
                ..
            } => {
                let x = ridge_features(hist);
                let out = 3 * horizon;
                let mut d = vec![0.0; out];
                for (j, dj) in d.iter_mut().enumerate() {
                    let mut s = weights[n_features * out + j];
                    for (f, xf) in x.iter().enumerate() {
                        s += weights[f * out + j] * xf;
                    }
                    *dj = s;
                }
                (0..horizon)
                    .map(|h| [0, 1, 2].map(|i| p0[i] + d[3 * h + i]))
                    .collect()
            }
        }
    }

    /// Predict for every window of `ws`: `[N][H]` positions, m.
    #[must_use]
    pub fn predict_set(&self, ws: &WindowSet, dt: f64) -> Vec<[f64; 3]> {
        (0..ws.len())
            .flat_map(|i| self.predict(ws.history(i), ws.horizon, dt))
            .collect()
    }
}

fn kalman_predict(hist: &[[f64; 3]], horizon: usize, dt: f64, q: f64, r: f64) -> Vec<[f64; 3]> {
    let f = Matrix3::new(1.0, dt, 0.5 * dt * dt, 0.0, 1.0, dt, 0.0, 0.0, 1.0);
    let (d2, d3, d4, d5) = (dt * dt, dt.powi(3), dt.powi(4), dt.powi(5));
    // Discretised white-jerk noise.
    let qm = Matrix3::new(
        d5 / 20.0,
        d4 / 8.0,
        d3 / 6.0,
        d4 / 8.0,
        d3 / 3.0,
        d2 / 2.0,
        d3 / 6.0,
        d2 / 2.0,
        dt,
    ) * q;
    let mut out = vec![[0.0; 3]; horizon];
    for ax in 0..3 {
        let mut x = Vector3::new(hist[0][ax], 0.0, 0.0);
        let mut p = Matrix3::from_diagonal(&Vector3::new(r.max(1e-12), 1.0, 10.0));
        for z in hist.iter().skip(1) {
            x = f * x;
            p = f * p * f.transpose() + qm;
            let s = p[(0, 0)] + r;
            let k = p.column(0) / s;
            let innov = z[ax] - x[0];
            x += k * innov;
            p -= k * p.row(0);
        }
        for o in out.iter_mut() {
            x = f * x;
            o[ax] = x[0];
        }
    }
    out
}

fn ridge_features(hist: &[[f64; 3]]) -> Vec<f64> {
    let a = hist[hist.len() - 1];
    hist[..hist.len() - 1]
        .iter()
        .flat_map(|p| [p[0] - a[0], p[1] - a[1], p[2] - a[2]])
        .collect()
}

/// Mean squared position error over all windows, horizons and axes, m².
#[must_use]
pub fn mse_m2(pred: &[[f64; 3]], ws: &WindowSet) -> f64 {
    let n = (pred.len() * 3).max(1) as f64;
    pred.iter()
        .zip(&ws.future)
        .map(|(a, b)| (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>())
        .sum::<f64>()
        / n
}

/// Fit the five baselines: Kalman `(q, r)` by grid search on (at most 4000) training windows,
/// ridge weights on training windows with `λ` picked on validation windows.
pub fn fit_baselines(train: &WindowSet, val: &WindowSet, dt: f64) -> Result<Vec<Baseline>> {
    if train.is_empty() || val.is_empty() {
        return Err(Error::Dataset(
            "baselines need train and validation windows".into(),
        ));
    }
    let tr = train.subset(&evenly_spaced(train.len(), Some(4000)));
    let mut best = (f64::INFINITY, Baseline::Hold);
    for qe in -2..=8 {
        for re in [-12, -10, -9, -8, -7, -6, -5] {
            let b = Baseline::Kalman {
                q: 10f64.powi(qe),
                r: 10f64.powi(re),
            };
            let m = mse_m2(&b.predict_set(&tr, dt), &tr);
            if m < best.0 {
                best = (m, b);
            }
        }
    }
    let kalman = best.1;
    let ridge = fit_ridge(train, val, dt)?;
    Ok(vec![
        Baseline::Hold,
        Baseline::ConstVel,
        Baseline::ConstAcc,
        kalman,
        ridge,
    ])
}

/// Ridge weights fitted on `train`, `λ` picked on `val` (module doc).
pub fn fit_ridge(train: &WindowSet, val: &WindowSet, dt: f64) -> Result<Baseline> {
    let nf = 3 * (train.window - 1);
    let d = nf + 1;
    let out = 3 * train.horizon;
    let mut xtx = DMatrix::<f64>::zeros(d, d);
    let mut xty = DMatrix::<f64>::zeros(d, out);
    let mut scale = 0.0;
    for i in 0..train.len() {
        let mut x = ridge_features(train.history(i));
        x.push(1.0);
        let a = train.anchor(i);
        let y: Vec<f64> = train
            .future_of(i)
            .iter()
            .flat_map(|p| [p[0] - a[0], p[1] - a[1], p[2] - a[2]])
            .collect();
        for r in 0..d {
            for c in 0..d {
                xtx[(r, c)] += x[r] * x[c];
            }
            for (c, yc) in y.iter().enumerate() {
                xty[(r, c)] += x[r] * yc;
            }
        }
    }
    for r in 0..nf {
        scale += xtx[(r, r)];
    }
    scale /= nf.max(1) as f64;
    let mut best: Option<(f64, Baseline)> = None;
    for le in [-8, -6, -4, -3, -2, -1, 0] {
        let lambda = 10f64.powi(le) * scale.max(1e-12);
        let mut a = xtx.clone();
        for r in 0..nf {
            a[(r, r)] += lambda;
        }
        let sol = a
            .cholesky()
            .map(|c| c.solve(&xty))
            .ok_or(Error::Numerical("ridge normal equations"))?;
        let mut weights = vec![0.0; d * out];
        for r in 0..d {
            for c in 0..out {
                weights[r * out + c] = sol[(r, c)];
            }
        }
        let b = Baseline::Ridge {
            lambda,
            weights,
            n_features: nf,
        };
        let m = mse_m2(&b.predict_set(val, dt), val);
        if best.as_ref().is_none_or(|(bm, _)| m < *bm) {
            best = Some((m, b));
        }
    }
    best.map(|b| b.1).ok_or(Error::Numerical("ridge"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::{DataConfig, prepare, synthetic};

    #[test]
    fn extrapolators_are_exact_on_their_model() {
        let dt = 0.05;
        let f = |t: f64| [1.0 + 0.2 * t, 2.0 - 0.1 * t + 0.3 * t * t, 0.5];
        let hist: Vec<[f64; 3]> = (0..10).map(|k| f(k as f64 * dt)).collect();
        let truth: Vec<[f64; 3]> = (10..13).map(|k| f(k as f64 * dt)).collect();
        let ca = Baseline::ConstAcc.predict(&hist, 3, dt);
        for (a, b) in ca.iter().zip(&truth) {
            for i in 0..3 {
                assert!((a[i] - b[i]).abs() < 1e-12);
            }
        }
        let cv = Baseline::ConstVel.predict(&hist, 3, dt);
        assert!((cv[0][0] - truth[0][0]).abs() < 1e-12); // x is linear
        let hold = Baseline::Hold.predict(&hist, 3, dt);
        assert_eq!(hold[2], hist[9]);
        let kf = Baseline::Kalman { q: 1e-6, r: 1e-12 }.predict(&hist, 3, dt);
        for (a, b) in kf.iter().zip(&truth) {
            for i in 0..3 {
                assert!((a[i] - b[i]).abs() < 1e-4, "{a:?} {b:?}");
            }
        }
    }

    #[test]
    fn fitted_baselines_rank_sensibly_on_smooth_data() {
        let ds = synthetic(20, 80, 0.05, 5);
        let p = prepare(&ds, &DataConfig::default()).unwrap();
        let bl = fit_baselines(&p.train, &p.val, p.dt).unwrap();
        let m: Vec<f64> = bl
            .iter()
            .map(|b| mse_m2(&b.predict_set(&p.test, p.dt), &p.test))
            .collect();
        assert_eq!(bl.len(), 5);
        // Hold is the worst on smooth motion; ridge and Kalman beat it by far.
        assert!(m[1] < m[0] && m[3] < m[0] && m[4] < 0.5 * m[0], "{m:?}");
        assert!(m.iter().all(|v| v.is_finite()));
    }
}
