//! Velocity saturation that keeps the direction (ViSP's `vpRobot::saturateVelocities`).
//!
//! For a command `v` and limits `v_max` (per component, > 0), the whole vector is scaled by one
//! factor `s = min(1, min_{i : |v_i| > v_max,i} v_max,i / |v_i|)`, `v_sat = s · v`. No component
//! is clipped on its own, so a twist keeps its screw axis and a joint command its path.

use crate::error::{Result, check_positive};
use nalgebra::Vector6;
use serde::{Deserialize, Serialize};

/// Speed limits of a free-flying camera (`vpSimulatorCamera`'s defaults).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VelocityLimits {
    /// Maximum |v_x|, |v_y|, |v_z| (m/s), `> 0`. Default 1.
    pub linear: f64,
    /// Maximum |ω_x|, |ω_y|, |ω_z| (rad/s), `> 0`. Default π/2 (90°/s).
    pub angular: f64,
}

impl Default for VelocityLimits {
    fn default() -> Self {
        Self {
            linear: 1.0,
            angular: std::f64::consts::FRAC_PI_2,
        }
    }
}

impl VelocityLimits {
    /// Checks both limits are positive and finite.
    pub fn validate(&self) -> Result<()> {
        check_positive("limits.linear", self.linear)?;
        check_positive("limits.angular", self.angular)?;
        Ok(())
    }

    /// The per-component limits `(v, v, v, ω, ω, ω)`.
    #[must_use]
    pub fn as_vector(&self) -> Vector6<f64> {
        Vector6::new(
            self.linear,
            self.linear,
            self.linear,
            self.angular,
            self.angular,
            self.angular,
        )
    }
}

/// The factor `s ∈ [0, 1]` that brings every `|v_i|` within `v_max,i` (module doc).
#[must_use]
pub fn saturation_scale(v: &Vector6<f64>, v_max: &Vector6<f64>) -> f64 {
    let mut scale = 1.0;
    for (vi, mi) in v.iter().zip(v_max.iter()) {
        let (a, m) = (vi.abs(), mi.abs());
        if a > m {
            let si = m / a;
            if si < scale {
                scale = si;
            }
        }
    }
    scale
}

/// `(s · v, s)` with `s` from [`saturation_scale`].
#[must_use]
pub fn saturate(v: &Vector6<f64>, v_max: &Vector6<f64>) -> (Vector6<f64>, f64) {
    let s = saturation_scale(v, v_max);
    (v * s, s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn direction_is_kept() {
        let lim = VelocityLimits::default().as_vector();
        let v = Vector6::new(0.5, -1.2, 0.1, 0.0, 3.0, -0.2);
        let (vs, s) = saturate(&v, &lim);
        assert!((s - std::f64::consts::FRAC_PI_2 / 3.0).abs() < 1e-15);
        assert!((vs[4] - std::f64::consts::FRAC_PI_2).abs() < 1e-15);
        assert!((vs[1] / vs[0] - v[1] / v[0]).abs() < 1e-15);
        let (same, one) = saturate(&(v * 0.1), &lim);
        assert_eq!((same, one), (v * 0.1, 1.0));
    }
}
