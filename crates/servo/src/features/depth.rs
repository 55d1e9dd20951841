//! The log-depth feature `s = ln(Z / Z*)` of a point (ViSP's `vpFeatureDepth`), `s* = 0`.
//!
//! From `Ż = −v_z − ω_x Y + ω_y X` (a static point seen from a camera moving with `(v, ω)`):
//!
//! `L = [0, 0, −1/Z, −y, x, 0]`
//!
//! with `(x, y)` the point's normalized coordinates, `Z > 0` its depth and `Z* > 0` the desired
//! depth (m). It completes image points when the depth must be controlled explicitly.

use crate::error::{Error, Result};
use crate::features::point::PointFeature;
use nalgebra::RowVector6;

/// `ln(Z/Z*)` of a point.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LogDepth {
    point: PointFeature,
    z_star: f64,
}

impl LogDepth {
    /// The feature of `point` for the desired depth `z_star` (m, finite, `> 0`).
    pub fn try_new(point: PointFeature, z_star: f64) -> Result<Self> {
        if !(z_star.is_finite() && z_star > 0.0) {
            return Err(Error::InvalidDepth {
                index: 0,
                z: z_star,
            });
        }
        Ok(Self { point, z_star })
    }

    /// The desired feature: the point at its desired depth, `s* = 0`.
    #[must_use]
    pub fn desired(point_star: PointFeature) -> Self {
        Self {
            point: point_star,
            z_star: point_star.z(),
        }
    }

    /// The point.
    #[must_use]
    pub fn point(&self) -> &PointFeature {
        &self.point
    }

    /// The desired depth `Z*` (m).
    #[must_use]
    pub fn z_star(&self) -> f64 {
        self.z_star
    }

    /// The value `ln(Z/Z*)`.
    #[must_use]
    pub fn value(&self) -> f64 {
        (self.point.z() / self.z_star).ln()
    }

    /// The interaction row `[0, 0, −1/Z, −y, x, 0]`.
    #[must_use]
    pub fn interaction(&self) -> RowVector6<f64> {
        let p = &self.point;
        RowVector6::new(0.0, 0.0, -1.0 / p.z(), -p.y(), p.x(), 0.0)
    }
}
