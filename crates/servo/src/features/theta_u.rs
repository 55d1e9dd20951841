//! The rotation feature `s = θu` of `c*_R_c`, the current camera orientation in the desired
//! camera frame (ViSP's `vpFeatureThetaU` of type `cdRc`), `s* = 0`.
//!
//! With `θ ∈ [0, π]` and `u` the unit axis (Malis, Chaumette & Boudet, *2½D visual servoing*,
//! IEEE TRA 1999; Chaumette & Hutchinson 2006, eq. 26):
//!
//! `L = [0₃ₓ₃ | L_ω]`, `L_ω = I₃ + (θ/2) [u]× + (1 − sinc θ / sinc²(θ/2)) [u]×²`
//!
//! written with `w = θu` as `I + ½[w]× + c(θ)[w]×²`, `c(θ) = (1 − sinc θ / sinc²(θ/2)) / θ²`,
//! which tends to 1/12 as θ → 0 (series used below θ = 1e-4). `L_ω` is singular at θ = 2π only,
//! so the feature is well defined on `[0, π]`.

use nalgebra::{Matrix3, Matrix3x6, UnitQuaternion, Vector3};
use vservo_robot::math::skew;

/// The θu vector (rad) of `c*_R_c`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ThetaU {
    tu: Vector3<f64>,
}

impl ThetaU {
    /// The feature of the rotation `cd_r_c` (current camera in the desired camera frame).
    #[must_use]
    pub fn from_rotation(cd_r_c: &UnitQuaternion<f64>) -> Self {
        Self {
            tu: cd_r_c.scaled_axis(),
        }
    }

    /// The desired feature, `θu = 0`.
    #[must_use]
    pub fn zero() -> Self {
        Self {
            tu: Vector3::zeros(),
        }
    }

    /// The value `θu` (rad).
    #[must_use]
    pub fn value(&self) -> Vector3<f64> {
        self.tu
    }

    /// The interaction matrix `[0 | L_ω]` (3 × 6, module doc).
    #[must_use]
    pub fn interaction(&self) -> Matrix3x6<f64> {
        let theta = self.tu.norm();
        let c = if theta < 1e-4 {
            1.0 / 12.0 + theta * theta / 720.0
        } else {
            let sinc = |a: f64| a.sin() / a;
            let h = sinc(0.5 * theta);
            (1.0 - sinc(theta) / (h * h)) / (theta * theta)
        };
        let w = skew(&self.tu);
        let l_w: Matrix3<f64> = Matrix3::identity() + 0.5 * w + c * w * w;
        let mut l = Matrix3x6::zeros();
        l.fixed_view_mut::<3, 3>(0, 3).copy_from(&l_w);
        l
    }
}
