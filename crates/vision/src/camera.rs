//! A calibrated camera: pinhole [`Intrinsics`] followed by [`BrownConrady`] distortion.
//!
//! Projection: `c_p → (x, y) = (X/Z, Y/Z) → (x_d, y_d) = d(x, y) → (u, v) = (cx + fx x_d, cy + fy y_d)`.
//! Back-projection inverts each stage: pixel → distorted normalized → [`BrownConrady::undistort`].
//! Visibility is decided on the distorted pixel, where the sensor actually sees the point.

use crate::distortion::BrownConrady;
use crate::error::Result;
use crate::pinhole::{Intrinsics, Projection, Visibility, normalize};
use nalgebra::{Point2, Vector3};
use serde::{Deserialize, Serialize};

/// Intrinsics and distortion of one camera. The default is the paper's distortion-free
/// 640×480 camera of 1.04 rad horizontal field of view.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Camera {
    /// Pinhole intrinsics (px).
    pub intrinsics: Intrinsics,
    /// Lens distortion on normalized coordinates; zero by default.
    pub distortion: BrownConrady,
}

impl Camera {
    /// A distortion-free camera.
    #[must_use]
    pub fn pinhole(intrinsics: Intrinsics) -> Self {
        Self {
            intrinsics,
            distortion: BrownConrady::default(),
        }
    }

    /// Adds lens distortion.
    #[must_use]
    pub fn with_distortion(mut self, distortion: BrownConrady) -> Self {
        self.distortion = distortion;
        self
    }

    /// Checks intrinsics and distortion.
    pub fn validate(&self) -> Result<()> {
        self.intrinsics.validate()?;
        self.distortion.validate()
    }

    /// Projects `c_p` (camera frame, m). `normalized` is the *undistorted* `(X/Z, Y/Z)` (what the
    /// interaction matrices use); `pixel` includes distortion. Errors for non-finite input or
    /// `Z ≤ 0`.
    pub fn project(&self, c_p: &Vector3<f64>) -> Result<Projection> {
        let normalized = normalize(c_p)?;
        let pixel = self.normalized_to_pixel(&normalized);
        Ok(Projection {
            normalized,
            pixel,
            depth: c_p.z,
            inside: self.intrinsics.contains(&pixel),
        })
    }

    /// Where `c_p` (camera frame, m) falls on the sensor.
    #[must_use]
    pub fn visibility(&self, c_p: &Vector3<f64>) -> Visibility {
        match self.project(c_p) {
            Ok(p) if p.inside => Visibility::Visible,
            Ok(_) => Visibility::OutsideImage,
            Err(crate::Error::BehindCamera { .. }) => Visibility::BehindCamera,
            Err(_) => Visibility::NonFinite,
        }
    }

    /// The pixel of undistorted normalized coordinates (distortion applied).
    #[must_use]
    pub fn normalized_to_pixel(&self, normalized: &Point2<f64>) -> Point2<f64> {
        self.intrinsics
            .normalized_to_pixel(&self.distortion.distort(normalized))
    }

    /// The undistorted normalized coordinates of a pixel (errors as
    /// [`BrownConrady::undistort`]).
    pub fn pixel_to_normalized(&self, pixel: &Point2<f64>) -> Result<Point2<f64>> {
        self.distortion
            .undistort(&self.intrinsics.pixel_to_normalized(pixel))
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn pixel_round_trip_with_distortion() {
        let cam = Camera::default().with_distortion(BrownConrady {
            k1: -0.2,
            k2: 0.05,
            p1: 5e-4,
            p2: 1e-3,
            ..Default::default()
        });
        cam.validate().unwrap();
        for u in (0..=640).step_by(40) {
            for v in (0..=480).step_by(40) {
                let px = Point2::new(f64::from(u), f64::from(v));
                let n = cam.pixel_to_normalized(&px).unwrap();
                assert_relative_eq!(cam.normalized_to_pixel(&n), px, epsilon = 1e-9);
            }
        }
        // Barrel distortion pulls an edge point inwards.
        let c_p = Vector3::new(0.5, 0.0, 1.0);
        let p = cam.project(&c_p).unwrap();
        assert!(p.pixel.x < Camera::default().project(&c_p).unwrap().pixel.x);
        assert_eq!(cam.visibility(&c_p), Visibility::Visible);
    }
}
