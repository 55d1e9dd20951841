//! Per-horizon error metrics.
//!
//! For horizon `h` over the `N` windows of a set, with prediction `p̂`, truth `p` (m) and the
//! per-axis error `e = p̂ − p`:
//! - `mse_std`: mean over windows and axes of the squared error in standardised target units
//!   `((p̂ − p)_a / σ_{h,a})²` — the number to set beside the paper's 0.019;
//! - `mse_mm2`: mean over windows and axes of `e_a²`, mm²;
//! - `rmse_mm`: `√(mean |e|²)` of the 3-D error, mm; `p95_mm`: 95th percentile of `|e|`, mm;
//! - `r2_pos`: `1 − Σ|e|² / Σ|p − p̄|²` (pooled over axes, `p̄` the per-axis mean) — what the
//!   paper reports; near 1 even for "hold" on smooth trajectories;
//! - `r2_disp`: the same on displacements `p(t+h) − p(t)`, which does rank predictors;
//! - `rmse_via_mm` / `rmse_segment_mm`: RMSE over future steps flagged near a via (see
//!   [`crate::data::ViaRule`]) and over the others.

use serde::{Deserialize, Serialize};

use crate::data::{Standardizer, WindowSet};

/// Metrics of one horizon.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HorizonMetrics {
    /// Horizon, control periods (1-based).
    pub h: usize,
    /// MSE, standardised units.
    pub mse_std: f64,
    /// MSE per axis, mm².
    pub mse_mm2: f64,
    /// RMSE of the 3-D error, mm.
    pub rmse_mm: f64,
    /// 95th percentile of the 3-D error, mm.
    pub p95_mm: f64,
    /// R² on absolute positions.
    pub r2_pos: f64,
    /// R² on displacements from the anchor.
    pub r2_disp: f64,
    /// RMSE near vias, mm (NaN when none).
    pub rmse_via_mm: f64,
    /// RMSE inside segments, mm (NaN when none).
    pub rmse_segment_mm: f64,
    /// Number of near-via samples.
    pub n_via: usize,
    /// Number of samples.
    pub n: usize,
}

/// Compute [`HorizonMetrics`] for every horizon. `pred` is `[N][H]` positions in m.
#[must_use]
pub fn horizon_metrics(
    pred: &[[f64; 3]],
    ws: &WindowSet,
    st: &Standardizer,
) -> Vec<HorizonMetrics> {
    let (n, hz) = (ws.len(), ws.horizon);
    let mut out = Vec::with_capacity(hz);
    for k in 0..hz {
        let mut se_std = 0.0;
        let mut se = 0.0;
        let mut errs = Vec::with_capacity(n);
        let mut mean_p = [0.0; 3];
        let mut mean_d = [0.0; 3];
        let (mut via_se, mut via_n, mut seg_se, mut seg_n) = (0.0, 0usize, 0.0, 0usize);
        for i in 0..n {
            let p = ws.future[i * hz + k];
            let a = ws.anchor(i);
            for ax in 0..3 {
                mean_p[ax] += p[ax] / n as f64;
                mean_d[ax] += (p[ax] - a[ax]) / n as f64;
            }
        }
        let (mut tot_p, mut tot_d) = (0.0, 0.0);
        for i in 0..n {
            let p = ws.future[i * hz + k];
            let q = pred[i * hz + k];
            let a = ws.anchor(i);
            let zs = st.to_standard(q, k, a);
            let zt = st.to_standard(p, k, a);
            let mut e2 = 0.0;
            for ax in 0..3 {
                se_std += (zs[ax] - zt[ax]).powi(2);
                e2 += (q[ax] - p[ax]).powi(2);
                tot_p += (p[ax] - mean_p[ax]).powi(2);
                tot_d += (p[ax] - a[ax] - mean_d[ax]).powi(2);
            }
            se += e2;
            errs.push(e2.sqrt());
            if ws.near_via[i * hz + k] {
                via_se += e2;
                via_n += 1;
            } else {
                seg_se += e2;
                seg_n += 1;
            }
        }
        errs.sort_by(f64::total_cmp);
        let nn = n.max(1) as f64;
        let rms = |s: f64, c: usize| {
            if c == 0 {
                f64::NAN
            } else {
                (s / c as f64).sqrt() * 1e3
            }
        };
        out.push(HorizonMetrics {
            h: k + 1,
            mse_std: se_std / (3.0 * nn),
            mse_mm2: se / (3.0 * nn) * 1e6,
            rmse_mm: (se / nn).sqrt() * 1e3,
            p95_mm: percentile(&errs, 0.95) * 1e3,
            r2_pos: 1.0 - se / tot_p.max(f64::MIN_POSITIVE),
            r2_disp: 1.0 - se / tot_d.max(f64::MIN_POSITIVE),
            rmse_via_mm: rms(via_se, via_n),
            rmse_segment_mm: rms(seg_se, seg_n),
            n_via: via_n,
            n,
        });
    }
    out
}

/// Linear-interpolated percentile of sorted values, `q ∈ [0, 1]`.
#[must_use]
pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let x = q * (sorted.len() - 1) as f64;
    let lo = x.floor() as usize;
    let hi = x.ceil() as usize;
    sorted[lo] + (sorted[hi] - sorted[lo]) * (x - lo as f64)
}

/// Mean of `f` over horizons.
#[must_use]
pub fn mean_over(m: &[HorizonMetrics], f: impl Fn(&HorizonMetrics) -> f64) -> f64 {
    m.iter().map(f).sum::<f64>() / m.len().max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::baselines::Baseline;
    use crate::data::{DataConfig, prepare, synthetic};

    #[test]
    fn perfect_prediction_and_hold_r2_gap() {
        let ds = synthetic(12, 80, 0.05, 9);
        let p = prepare(&ds, &DataConfig::default()).unwrap();
        let m = horizon_metrics(&p.test.future, &p.test, &p.standardizer);
        assert!(
            m.iter()
                .all(|h| h.rmse_mm == 0.0 && h.r2_pos == 1.0 && h.mse_std == 0.0)
        );
        let hold = Baseline::Hold.predict_set(&p.test, p.dt);
        let m = horizon_metrics(&hold, &p.test, &p.standardizer);
        // The paper's failure mode: "no motion" gets a high R² on positions at short horizons
        // and R²_disp ≤ 0 by construction (up to the mean displacement).
        assert!(m[0].r2_pos > 0.95, "{}", m[0].r2_pos);
        assert!(m[0].r2_disp < 0.05, "{}", m[0].r2_disp);
        assert!(m[9].rmse_mm > m[0].rmse_mm);
        assert_eq!(m[0].n, p.test.len());
    }

    #[test]
    fn percentile_interpolates() {
        let v = [0.0, 1.0, 2.0, 3.0, 4.0];
        assert_eq!(percentile(&v, 0.5), 2.0);
        assert!((percentile(&v, 0.95) - 3.8).abs() < 1e-12);
    }
}
