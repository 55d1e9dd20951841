//! The vision crate's error type: every variant names the offending value and its bound.

/// Errors of the vision crate.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A camera parameter is out of its range.
    #[error("camera parameter {name} = {value} is invalid: {reason}")]
    InvalidParameter {
        /// The parameter's name (`fx_px`, `hfov`, `k1`, …).
        name: &'static str,
        /// The value given.
        value: f64,
        /// The range it must lie in.
        reason: &'static str,
    },
    /// A number that must be finite is NaN or infinite.
    #[error("{what} is not finite ({value})")]
    NonFinite {
        /// What the number is ("point X", "pixel u").
        what: &'static str,
        /// The value found.
        value: f64,
    },
    /// A 3-D point lies on or behind the camera's image plane (`Z ≤ 0`).
    #[error("point at depth Z = {z} m lies behind the camera (Z must be > 0)")]
    BehindCamera {
        /// Its depth along the optical axis (m).
        z: f64,
    },
    /// The iterative undistortion did not meet its tolerance.
    #[error(
        "undistortion of ({xd}, {yd}) did not converge in {iterations} iterations (residual {residual:.3e})"
    )]
    UndistortionDiverged {
        /// Distorted normalized x.
        xd: f64,
        /// Distorted normalized y.
        yd: f64,
        /// Iterations run.
        iterations: usize,
        /// Final residual ‖distort(x) − x_d‖ (normalized units).
        residual: f64,
    },
}

/// The vision crate's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Checks `value` is finite.
pub(crate) fn finite(what: &'static str, value: f64) -> Result<f64> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(Error::NonFinite { what, value })
    }
}
