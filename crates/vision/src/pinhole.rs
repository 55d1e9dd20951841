//! The pinhole camera: intrinsics, pixel ↔ normalized coordinates, projection with visibility.
//!
//! A point `c_p = (X, Y, Z)` in the camera frame (optical axis along +z, x right, y down, m)
//! projects to the normalized coordinates
//!
//! `x = X · (1/Z)`, `y = Y · (1/Z)`   (multiplied by the reciprocal, as ViSP's `vpPoint` does)
//!
//! and to the pixel `u = cx + fx · x`, `v = cy + fy · y` (pixels). The image covers
//! `[0, width] × [0, height]` in continuous pixel coordinates: pixel `(i, j)` spans
//! `[i, i + 1) × [j, j + 1)`, so a centred principal point is `(width/2, height/2)` and a camera of
//! horizontal field of view `φ` has `fx = (width/2) / tan(φ/2)` (Hartley & Zisserman, *Multiple
//! View Geometry*, §6.1). A point is visible when it lies in front of the camera (`Z > 0`) and its
//! pixel falls inside the image.
//!
//! The paper's cameras (Hao et al., *Electronics* 2024, 13, 3487, Table 5) are 640×480 with a
//! horizontal field of view of 1.04 rad: [`Intrinsics::paper`], also the `Default`.

use crate::error::{Error, Result, finite};
use nalgebra::{Point2, Vector3};
use serde::{Deserialize, Serialize};

/// Pinhole intrinsics (no distortion): focal lengths and principal point in pixels, image size.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Intrinsics {
    /// Horizontal focal length (px), `> 0`. Default 558.9 (640 px, 1.04 rad).
    pub fx_px: f64,
    /// Vertical focal length (px), `> 0`. Default equal to `fx_px` (square pixels).
    pub fy_px: f64,
    /// Principal point, horizontal (px). Default 320.
    pub cx_px: f64,
    /// Principal point, vertical (px). Default 240.
    pub cy_px: f64,
    /// Image width (px), `> 0`. Default 640.
    pub width_px: u32,
    /// Image height (px), `> 0`. Default 480.
    pub height_px: u32,
}

/// The horizontal field of view of the paper's cameras (rad).
pub const PAPER_HFOV: f64 = 1.04;

impl Default for Intrinsics {
    fn default() -> Self {
        Self::paper()
    }
}

/// Where a 3-D point falls with respect to the camera.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Visibility {
    /// In front of the camera and inside the image.
    Visible,
    /// In front of the camera, outside the image.
    OutsideImage,
    /// On or behind the image plane (`Z ≤ 0`).
    BehindCamera,
    /// A coordinate is NaN or infinite.
    NonFinite,
}

/// A projected point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Projection {
    /// Normalized image coordinates `(x, y)` (dimensionless, `X/Z`, `Y/Z`).
    pub normalized: Point2<f64>,
    /// Pixel coordinates `(u, v)` (px).
    pub pixel: Point2<f64>,
    /// Depth `Z` along the optical axis (m), `> 0`.
    pub depth: f64,
    /// Whether the pixel lies inside the image.
    pub inside: bool,
}

impl Intrinsics {
    /// Intrinsics from their values (see the field docs); checked by [`Intrinsics::validate`].
    pub fn try_new(
        fx_px: f64,
        fy_px: f64,
        cx_px: f64,
        cy_px: f64,
        width_px: u32,
        height_px: u32,
    ) -> Result<Self> {
        let k = Self {
            fx_px,
            fy_px,
            cx_px,
            cy_px,
            width_px,
            height_px,
        };
        k.validate()?;
        Ok(k)
    }

    /// Square-pixel intrinsics with a centred principal point, from the image size (px) and the
    /// horizontal field of view `hfov` (rad, in (0, π)): `fx = fy = (width/2) / tan(hfov/2)`.
    pub fn from_hfov(width_px: u32, height_px: u32, hfov: f64) -> Result<Self> {
        if !(hfov > 0.0 && hfov < std::f64::consts::PI) {
            return Err(Error::InvalidParameter {
                name: "hfov",
                value: hfov,
                reason: "the horizontal field of view must lie in (0, π) rad",
            });
        }
        let f = 0.5 * f64::from(width_px) / (0.5 * hfov).tan();
        Self::try_new(
            f,
            f,
            0.5 * f64::from(width_px),
            0.5 * f64::from(height_px),
            width_px,
            height_px,
        )
    }

    /// The paper's camera: 640×480 px, horizontal field of view 1.04 rad (Table 5).
    #[must_use]
    pub fn paper() -> Self {
        let f = 320.0 / (0.5 * PAPER_HFOV).tan();
        Self {
            fx_px: f,
            fy_px: f,
            cx_px: 320.0,
            cy_px: 240.0,
            width_px: 640,
            height_px: 480,
        }
    }

    /// Checks focal lengths are positive and finite, the principal point finite and the image
    /// non-empty.
    pub fn validate(&self) -> Result<()> {
        for (name, value) in [("fx_px", self.fx_px), ("fy_px", self.fy_px)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(Error::InvalidParameter {
                    name,
                    value,
                    reason: "a focal length must be finite and > 0 px",
                });
            }
        }
        for (name, value) in [("cx_px", self.cx_px), ("cy_px", self.cy_px)] {
            if !value.is_finite() {
                return Err(Error::InvalidParameter {
                    name,
                    value,
                    reason: "the principal point must be finite",
                });
            }
        }
        for (name, value) in [("width_px", self.width_px), ("height_px", self.height_px)] {
            if value == 0 {
                return Err(Error::InvalidParameter {
                    name,
                    value: 0.0,
                    reason: "the image size must be > 0 px",
                });
            }
        }
        Ok(())
    }

    /// The horizontal field of view (rad) spanned by the image width through the principal point.
    #[must_use]
    pub fn hfov(&self) -> f64 {
        (self.cx_px / self.fx_px).atan()
            + ((f64::from(self.width_px) - self.cx_px) / self.fx_px).atan()
    }

    /// The vertical field of view (rad).
    #[must_use]
    pub fn vfov(&self) -> f64 {
        (self.cy_px / self.fy_px).atan()
            + ((f64::from(self.height_px) - self.cy_px) / self.fy_px).atan()
    }

    /// Normalized coordinates `(x, y) = ((u − cx)/fx, (v − cy)/fy)` of a pixel.
    #[must_use]
    pub fn pixel_to_normalized(&self, pixel: &Point2<f64>) -> Point2<f64> {
        Point2::new(
            (pixel.x - self.cx_px) / self.fx_px,
            (pixel.y - self.cy_px) / self.fy_px,
        )
    }

    /// Pixel `(u, v) = (cx + fx·x, cy + fy·y)` of normalized coordinates.
    #[must_use]
    pub fn normalized_to_pixel(&self, normalized: &Point2<f64>) -> Point2<f64> {
        Point2::new(
            self.cx_px + self.fx_px * normalized.x,
            self.cy_px + self.fy_px * normalized.y,
        )
    }

    /// Whether a pixel lies inside the image `[0, width] × [0, height]`.
    #[must_use]
    pub fn contains(&self, pixel: &Point2<f64>) -> bool {
        pixel.x >= 0.0
            && pixel.x <= f64::from(self.width_px)
            && pixel.y >= 0.0
            && pixel.y <= f64::from(self.height_px)
    }

    /// Projects a point `c_p` of the camera frame (m). Errors when a coordinate is not finite
    /// or the point is on or behind the image plane (`Z ≤ 0`); a point outside the image is an
    /// ordinary result with `inside == false`.
    pub fn project(&self, c_p: &Vector3<f64>) -> Result<Projection> {
        let normalized = normalize(c_p)?;
        let pixel = self.normalized_to_pixel(&normalized);
        Ok(Projection {
            normalized,
            pixel,
            depth: c_p.z,
            inside: self.contains(&pixel),
        })
    }

    /// Where `c_p` (camera frame, m) falls: visible, outside the image, behind, or invalid.
    #[must_use]
    pub fn visibility(&self, c_p: &Vector3<f64>) -> Visibility {
        match self.project(c_p) {
            Ok(p) if p.inside => Visibility::Visible,
            Ok(_) => Visibility::OutsideImage,
            Err(Error::BehindCamera { .. }) => Visibility::BehindCamera,
            Err(_) => Visibility::NonFinite,
        }
    }
}

/// Normalized coordinates `(X·(1/Z), Y·(1/Z))` of a camera-frame point; `Z` must be `> 0`.
pub fn normalize(c_p: &Vector3<f64>) -> Result<Point2<f64>> {
    finite("point X", c_p.x)?;
    finite("point Y", c_p.y)?;
    finite("point Z", c_p.z)?;
    if c_p.z <= 0.0 {
        return Err(Error::BehindCamera { z: c_p.z });
    }
    let inv_z = 1.0 / c_p.z;
    Ok(Point2::new(c_p.x * inv_z, c_p.y * inv_z))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn paper_camera_matches_its_field_of_view() {
        let k = Intrinsics::paper();
        assert_relative_eq!(k.hfov(), PAPER_HFOV, epsilon = 1e-14);
        assert_eq!(k, Intrinsics::from_hfov(640, 480, 1.04).unwrap());
        assert_relative_eq!(k.fx_px, 558.8, epsilon = 0.2);
        // The edge of the image is at x = tan(hfov/2).
        let edge = k.pixel_to_normalized(&Point2::new(640.0, 240.0));
        assert_relative_eq!(edge.x, (0.52f64).tan(), epsilon = 1e-14);
        assert!(k.vfov() < k.hfov());
    }

    #[test]
    fn pixel_normalized_round_trip() {
        let k = Intrinsics::try_new(600.0, 610.0, 315.5, 242.25, 640, 480).unwrap();
        for (u, v) in [(0.0, 0.0), (640.0, 480.0), (12.3, 456.7), (-50.0, 900.0)] {
            let p = Point2::new(u, v);
            assert_relative_eq!(
                k.normalized_to_pixel(&k.pixel_to_normalized(&p)),
                p,
                epsilon = 1e-12
            );
        }
    }

    #[test]
    fn projection_and_visibility() {
        let k = Intrinsics::paper();
        let p = k.project(&Vector3::new(0.1, -0.05, 2.0)).unwrap();
        assert_relative_eq!(p.normalized, Point2::new(0.05, -0.025), epsilon = 1e-15);
        assert!(p.inside);
        assert_eq!(
            k.visibility(&Vector3::new(0.1, 0.0, 1.0)),
            Visibility::Visible
        );
        assert_eq!(
            k.visibility(&Vector3::new(2.0, 0.0, 1.0)),
            Visibility::OutsideImage
        );
        assert_eq!(
            k.visibility(&Vector3::new(0.0, 0.0, -1.0)),
            Visibility::BehindCamera
        );
        assert_eq!(
            k.visibility(&Vector3::new(0.0, 0.0, 0.0)),
            Visibility::BehindCamera
        );
        assert_eq!(
            k.visibility(&Vector3::new(f64::NAN, 0.0, 1.0)),
            Visibility::NonFinite
        );
        assert!(matches!(
            k.project(&Vector3::new(0.0, 0.0, -0.5)),
            Err(Error::BehindCamera { z }) if z == -0.5
        ));
    }

    #[test]
    fn bad_intrinsics_are_rejected() {
        assert!(Intrinsics::try_new(0.0, 1.0, 0.0, 0.0, 10, 10).is_err());
        assert!(Intrinsics::try_new(1.0, f64::NAN, 0.0, 0.0, 10, 10).is_err());
        assert!(Intrinsics::try_new(1.0, 1.0, 0.0, 0.0, 0, 10).is_err());
        let e = Intrinsics::from_hfov(640, 480, 3.2).unwrap_err();
        assert!(e.to_string().contains("hfov"), "{e}");
    }
}
