//! A free-flying camera under the law (ViSP's `vpSimulatorCamera`): the command is applied as a
//! camera-frame twist for one period, `w_m_c ← w_m_c · exp(v_s Δt)`, after saturation `v_s`
//! ([`crate::saturation`], 1 m/s and π/2 rad/s by default).
//!
//! The SE(3) exponential map (ViSP's `vpExponentialMap::direct`), for the twist increment
//! `(ρ, u) = v Δt`, `θ = ‖u‖`:
//!
//! `R = cos θ · I + sinc θ · [u]× + mcosc θ · u uᵀ`
//! `t = (sinc θ · I + mcosc θ · [u]× + msinc θ · u uᵀ) ρ`
//!
//! with `sinc θ = sin θ / θ` (1 for θ < 1e-8), `mcosc θ = (1 − cos θ)/θ²` (½ for θ < 2.5e-4) and
//! `msinc θ = (1 − sin θ/θ)/θ²` (⅙ for θ < 2.5e-4), exactly ViSP's cut-offs.

use crate::error::{Result, check_positive};
use crate::saturation::{VelocityLimits, saturate};
use nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};
use vservo_robot::math::{Pose, Twist, Vec3, skew};

/// `exp(v Δt)`: the motion of a frame moving with the twist `v` (m/s, rad/s, in its own frame)
/// for `dt` seconds (module doc).
#[must_use]
pub fn exp_map(v: &Twist, dt: f64) -> Pose {
    let vd = v * dt;
    let rho = Vec3::new(vd[0], vd[1], vd[2]);
    let u = Vec3::new(vd[3], vd[4], vd[5]);
    let theta = u.norm();
    let (s, c) = theta.sin_cos();
    let sinc = if theta < 1e-8 { 1.0 } else { s / theta };
    let (mcosc, msinc) = if theta < 2.5e-4 {
        (0.5, 1.0 / 6.0)
    } else {
        (
            (1.0 - c) / (theta * theta),
            (1.0 - s / theta) / (theta * theta),
        )
    };
    let ux = skew(&u);
    let uut = u * u.transpose();
    let r: Matrix3<f64> = c * Matrix3::identity() + sinc * ux + mcosc * uut;
    let t = (sinc * Matrix3::identity() + mcosc * ux + msinc * uut) * rho;
    Pose::from_parts(
        Translation3::from(t),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
    )
}

/// The free-flying camera's parameters; [`CameraRobot::step`] is a pure function of them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraRobot {
    /// Sampling period Δt (s), `> 0`. Default 0.04.
    pub dt: f64,
    /// Speed limits. Default 1 m/s, π/2 rad/s.
    pub limits: VelocityLimits,
}

impl Default for CameraRobot {
    fn default() -> Self {
        Self {
            dt: 0.04,
            limits: VelocityLimits::default(),
        }
    }
}

/// The result of one [`CameraRobot::step`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraStep {
    /// The camera pose after the step, `w_m_c`.
    pub w_m_c: Pose,
    /// The twist applied after saturation (m/s, rad/s).
    pub v_applied: Twist,
    /// The saturation factor in (0, 1] (1: not saturated).
    pub scale: f64,
}

impl CameraRobot {
    /// Checks the period and the limits.
    pub fn validate(&self) -> Result<()> {
        check_positive("dt", self.dt)?;
        self.limits.validate()
    }

    /// Applies the camera-frame twist `v` for one period from `w_m_c`.
    #[must_use]
    pub fn step(&self, w_m_c: &Pose, v: &Twist) -> CameraStep {
        let (v_applied, scale) = saturate(v, &self.limits.as_vector());
        CameraStep {
            w_m_c: w_m_c * exp_map(&v_applied, self.dt),
            v_applied,
            scale,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn exp_map_matches_small_step_integration() {
        let v = Twist::new(0.3, -0.2, 0.5, 0.8, -0.4, 1.1);
        let dt = 0.5;
        let n = 20000;
        let mut p = Pose::identity();
        for _ in 0..n {
            let h = dt / f64::from(n);
            let d = Pose::from_parts(
                Translation3::from(Vec3::new(v[0], v[1], v[2]) * h),
                UnitQuaternion::from_scaled_axis(Vec3::new(v[3], v[4], v[5]) * h),
            );
            p *= d;
        }
        assert_relative_eq!(exp_map(&v, dt), p, epsilon = 1e-4);
        // Below the cut-offs the map is still continuous.
        let tiny = Twist::new(1.0, 2.0, 3.0, 1e-5, -2e-5, 1e-5);
        let a = exp_map(&tiny, 1.0);
        assert_relative_eq!(
            a.translation.vector,
            Vec3::new(1.0, 2.0, 3.0),
            epsilon = 1e-4
        );
        // Pure rotation about z by θ.
        let r = exp_map(&Twist::new(0.0, 0.0, 0.0, 0.0, 0.0, 1.0), 0.7);
        assert_relative_eq!(r.rotation.angle(), 0.7, epsilon = 1e-14);
    }
}
