//! The image point feature `s = (x, y)` of a point at depth `Z` (ViSP's `vpFeaturePoint`).
//!
//! For a static point and a camera moving with the twist `v_c = (v, ω)` (camera frame), the
//! point moves in the camera frame as `Ṗ = −v − ω × P`, and its normalized coordinates
//! `x = X/Z`, `y = Y/Z` move as `ṡ = L_s v_c` with (Chaumette & Hutchinson, *Visual servo control
//! I*, IEEE RAM 2006, eq. 11)
//!
//! `L_x = [−1/Z,    0, x/Z,  x y, −(1 + x²),  y]`
//! `L_y = [   0, −1/Z, y/Z, 1 + y²,    −x y, −x]`
//!
//! `Z` is in metres and must be finite and `> 0`; `x`, `y` are dimensionless.

use crate::error::{Error, Result};
use nalgebra::{Matrix2x6, Vector2};
use vservo_robot::math::Vec3;
use vservo_robot::math::check_finite;

/// An image point in normalized coordinates with its depth.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PointFeature {
    x: f64,
    y: f64,
    z: f64,
}

impl PointFeature {
    /// A point from normalized coordinates `(x, y)` and depth `z` (m, finite, `> 0`).
    pub fn try_new(x: f64, y: f64, z: f64) -> Result<Self> {
        check_finite("point x", &[x])?;
        check_finite("point y", &[y])?;
        if !(z.is_finite() && z > 0.0) {
            return Err(Error::InvalidDepth { index: 0, z });
        }
        Ok(Self { x, y, z })
    }

    /// The feature of a camera-frame point `c_p` (m): `x = X·(1/Z)`, `y = Y·(1/Z)`, as ViSP's
    /// `vpPoint::projection` computes it.
    pub fn from_camera_point(c_p: &Vec3) -> Result<Self> {
        check_finite("point X", &[c_p.x])?;
        check_finite("point Y", &[c_p.y])?;
        if !(c_p.z.is_finite() && c_p.z > 0.0) {
            return Err(Error::InvalidDepth { index: 0, z: c_p.z });
        }
        let inv_z = 1.0 / c_p.z;
        Ok(Self {
            x: c_p.x * inv_z,
            y: c_p.y * inv_z,
            z: c_p.z,
        })
    }

    /// Normalized x (dimensionless).
    #[must_use]
    pub fn x(&self) -> f64 {
        self.x
    }
    /// Normalized y (dimensionless).
    #[must_use]
    pub fn y(&self) -> f64 {
        self.y
    }
    /// Depth Z (m).
    #[must_use]
    pub fn z(&self) -> f64 {
        self.z
    }

    /// The value `s = (x, y)`.
    #[must_use]
    pub fn value(&self) -> Vector2<f64> {
        Vector2::new(self.x, self.y)
    }

    /// The interaction matrix `L_s` (2 × 6, module doc).
    #[must_use]
    pub fn interaction(&self) -> Matrix2x6<f64> {
        let (x, y) = (self.x, self.y);
        let inv_z = 1.0 / self.z;
        Matrix2x6::new(
            -inv_z,
            0.0,
            x * inv_z,
            x * y,
            -(1.0 + x * x),
            y,
            0.0,
            -inv_z,
            y * inv_z,
            1.0 + y * y,
            -x * y,
            -x,
        )
    }

    /// The error `s − s*`.
    #[must_use]
    pub fn error(&self, desired: &Self) -> Vector2<f64> {
        self.value() - desired.value()
    }
}

/// The features of camera-frame points (m); an error names the first point behind the camera.
pub fn points_from_camera(c_points: &[Vec3]) -> Result<Vec<PointFeature>> {
    c_points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            PointFeature::from_camera_point(p).map_err(|e| match e {
                Error::InvalidDepth { z, .. } => Error::InvalidDepth { index: i, z },
                Error::NonFinite { what, value, .. } => Error::NonFinite {
                    what,
                    index: i,
                    value,
                },
                other => other,
            })
        })
        .collect()
}

/// The four corners `(∓h, ∓h, 0)` of the tutorial's square of half-side `h` (m), in the object
/// frame, in ViSP's order: `(−h, −h)`, `(h, −h)`, `(h, h)`, `(−h, h)`.
#[must_use]
pub fn square_points(half_side: f64) -> [Vec3; 4] {
    let h = half_side;
    [
        Vec3::new(-h, -h, 0.0),
        Vec3::new(h, -h, 0.0),
        Vec3::new(h, h, 0.0),
        Vec3::new(-h, h, 0.0),
    ]
}
