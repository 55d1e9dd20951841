//! Brown–Conrady lens distortion on normalized image coordinates, with iterative undistortion.
//!
//! The model (Brown 1966; the `k1, k2, p1, p2, k3` order of OpenCV's `calibrateCamera`), for
//! undistorted normalized coordinates `(x, y)` and `r² = x² + y²`:
//!
//! `x_d = x · (1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2x²)`
//! `y_d = y · (1 + k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2y²) + 2 p2 x y`
//!
//! All coefficients are dimensionless (they act on normalized coordinates, not pixels).
//!
//! # Undistortion and its convergence
//!
//! The inverse has no closed form. [`BrownConrady::undistort`] solves `d(x) = x_d` by Newton's
//! method on the 2×2 system, starting from `x₀ = x_d`, with the analytic Jacobian
//! [`BrownConrady::jacobian`] and a backtracking line search (the step is halved until the
//! residual decreases). Where the Jacobian is invertible along the way, Newton converges
//! quadratically: for lenses of ordinary strength (|k1| ≤ 0.5 across a 1.04 rad image) three to
//! five iterations reach the tolerance `‖d(x) − x_d‖ ≤ 1e-14` (about 1e-11 px). The Jacobian
//! becomes singular where the radial map `r ↦ r(1 + k1 r² + k2 r⁴ + k3 r⁶)` stops increasing;
//! beyond that radius the model is not invertible and the solver reports
//! [`Error::UndistortionDiverged`] instead of returning a wrong point. OpenCV's fixed-point
//! iteration `x ← (x_d − Δ(x)) / radial(x)` is a contraction only for weak distortion, hence the
//! Newton solver.

use crate::error::{Error, Result, finite};
use nalgebra::{Matrix2, Point2, Vector2};
use serde::{Deserialize, Serialize};

/// Brown–Conrady coefficients; all zero (the default) is the identity.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BrownConrady {
    /// Radial coefficient of r² (dimensionless). Default 0.
    pub k1: f64,
    /// Radial coefficient of r⁴. Default 0.
    pub k2: f64,
    /// Radial coefficient of r⁶. Default 0.
    pub k3: f64,
    /// First tangential coefficient. Default 0.
    pub p1: f64,
    /// Second tangential coefficient. Default 0.
    pub p2: f64,
}

/// Residual at which [`BrownConrady::undistort`] stops (normalized units).
pub const UNDISTORT_TOLERANCE: f64 = 1e-14;
/// Newton iterations [`BrownConrady::undistort`] allows.
pub const UNDISTORT_MAX_ITERATIONS: usize = 50;

impl BrownConrady {
    /// Checks every coefficient is finite.
    pub fn validate(&self) -> Result<()> {
        for (name, value) in [
            ("k1", self.k1),
            ("k2", self.k2),
            ("k3", self.k3),
            ("p1", self.p1),
            ("p2", self.p2),
        ] {
            if !value.is_finite() {
                return Err(Error::InvalidParameter {
                    name,
                    value,
                    reason: "a distortion coefficient must be finite",
                });
            }
        }
        Ok(())
    }

    /// Whether every coefficient is zero.
    #[must_use]
    pub fn is_identity(&self) -> bool {
        [self.k1, self.k2, self.k3, self.p1, self.p2]
            .iter()
            .all(|&c| c == 0.0)
    }

    /// Distorts undistorted normalized coordinates (module doc).
    #[must_use]
    pub fn distort(&self, p: &Point2<f64>) -> Point2<f64> {
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        Point2::new(
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }

    /// The Jacobian `∂(x_d, y_d)/∂(x, y)` of [`BrownConrady::distort`] at `p`.
    #[must_use]
    pub fn jacobian(&self, p: &Point2<f64>) -> Matrix2<f64> {
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        // d radial / d r² .
        let dradial = self.k1 + r2 * (2.0 * self.k2 + 3.0 * r2 * self.k3);
        let (dr2x, dr2y) = (2.0 * x, 2.0 * y);
        Matrix2::new(
            radial + x * dradial * dr2x + 2.0 * self.p1 * y + self.p2 * (dr2x + 4.0 * x),
            x * dradial * dr2y + 2.0 * self.p1 * x + self.p2 * dr2y,
            y * dradial * dr2x + self.p1 * dr2x + 2.0 * self.p2 * y,
            radial + y * dradial * dr2y + self.p1 * (dr2y + 4.0 * y) + 2.0 * self.p2 * x,
        )
    }

    /// Undistorts distorted normalized coordinates by Newton's method (module doc). Errors when
    /// the input is not finite or the iteration does not reach [`UNDISTORT_TOLERANCE`] within
    /// [`UNDISTORT_MAX_ITERATIONS`] (outside the model's invertible region).
    pub fn undistort(&self, pd: &Point2<f64>) -> Result<Point2<f64>> {
        finite("distorted x", pd.x)?;
        finite("distorted y", pd.y)?;
        if self.is_identity() {
            return Ok(*pd);
        }
        let residual_of = |p: &Point2<f64>| -> Vector2<f64> { self.distort(p) - pd };
        let mut p = *pd;
        let mut r = residual_of(&p);
        let mut norm = r.norm();
        for _ in 0..UNDISTORT_MAX_ITERATIONS {
            if norm <= UNDISTORT_TOLERANCE {
                return Ok(p);
            }
            let Some(inv) = self.jacobian(&p).try_inverse() else {
                break;
            };
            let step = inv * r;
            let mut alpha = 1.0;
            let mut improved = false;
            for _ in 0..30 {
                let cand = p - alpha * step;
                let rc = residual_of(&cand);
                let nc = rc.norm();
                if nc < norm {
                    p = cand;
                    r = rc;
                    norm = nc;
                    improved = true;
                    break;
                }
                alpha *= 0.5;
            }
            if !improved {
                break;
            }
        }
        if norm <= UNDISTORT_TOLERANCE {
            return Ok(p);
        }
        Err(Error::UndistortionDiverged {
            xd: pd.x,
            yd: pd.y,
            iterations: UNDISTORT_MAX_ITERATIONS,
            residual: norm,
        })
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn lens() -> BrownConrady {
        BrownConrady {
            k1: -0.28,
            k2: 0.07,
            k3: -0.005,
            p1: 1.2e-3,
            p2: -6e-4,
        }
    }

    #[test]
    fn identity_does_nothing() {
        let d = BrownConrady::default();
        let p = Point2::new(0.3, -0.2);
        assert_eq!(d.distort(&p), p);
        assert_eq!(d.undistort(&p).unwrap(), p);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let d = lens();
        let h = 1e-6;
        for p in [
            Point2::new(0.3, -0.2),
            Point2::new(-0.55, 0.4),
            Point2::new(0.0, 0.1),
        ] {
            let j = d.jacobian(&p);
            for c in 0..2 {
                let mut dp = Vector2::zeros();
                dp[c] = h;
                let fd = (d.distort(&(p + dp)) - d.distort(&(p - dp))) / (2.0 * h);
                assert_relative_eq!(j.column(c).into_owned(), fd, epsilon = 1e-9);
            }
        }
    }

    /// Round trip over a grid covering the paper camera's image (|x| ≤ 0.58, |y| ≤ 0.43).
    #[test]
    fn undistort_inverts_distort_over_the_image() {
        for d in [
            lens(),
            BrownConrady {
                k1: 0.15,
                k2: -0.02,
                ..Default::default()
            },
        ] {
            for i in -10..=10 {
                for j in -10..=10 {
                    let p = Point2::new(0.058 * f64::from(i), 0.043 * f64::from(j));
                    let pd = d.distort(&p);
                    let back = d.undistort(&pd).unwrap();
                    assert_relative_eq!(back, p, epsilon = 1e-12);
                }
            }
        }
    }

    #[test]
    fn non_invertible_region_is_an_error() {
        // r(1 − 0.5 r²) peaks at r = 0.816, value 0.544: larger distorted radii have no preimage.
        let d = BrownConrady {
            k1: -0.5,
            ..Default::default()
        };
        let e = d.undistort(&Point2::new(0.7, 0.0)).unwrap_err();
        assert!(matches!(e, Error::UndistortionDiverged { .. }), "{e}");
        assert!(d.undistort(&Point2::new(f64::NAN, 0.0)).is_err());
    }
}
