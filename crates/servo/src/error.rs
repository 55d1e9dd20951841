//! The servo crate's error type: every variant names the offending value, index and bound.

/// Errors of the servo crate.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A feature's depth is not a positive finite number.
    #[error("feature {index}: depth Z = {z} m must be finite and > 0 (point behind the camera?)")]
    InvalidDepth {
        /// Index of the feature in its task (0-based), or 0 for a lone feature.
        index: usize,
        /// The depth given (m).
        z: f64,
    },
    /// A number that must be finite is NaN or infinite.
    #[error("{what} {index} is not finite ({value})")]
    NonFinite {
        /// What the number is ("feature value", "de/dt", "joint").
        what: &'static str,
        /// Its index (0-based).
        index: usize,
        /// The value found.
        value: f64,
    },
    /// A bounding box with a non-positive width or height.
    #[error(
        "bounding box is degenerate: width {width}, height {height} (normalized units) must be > 0"
    )]
    DegenerateBox {
        /// `x_max − x_min`.
        width: f64,
        /// `y_max − y_min`.
        height: f64,
    },
    /// Current and desired features do not pair up.
    #[error("feature {index}: current is {current}, desired is {desired}")]
    FeatureMismatch {
        /// Index of the pair (0-based).
        index: usize,
        /// Kind of the current feature.
        current: &'static str,
        /// Kind of the desired feature.
        desired: &'static str,
    },
    /// A vector or list has the wrong length.
    #[error("{what} has length {found}, expected {expected}")]
    DimensionMismatch {
        /// What it is.
        what: &'static str,
        /// The length required.
        expected: usize,
        /// The length given.
        found: usize,
    },
    /// A task without features.
    #[error("a task needs at least one feature")]
    EmptyTask,
    /// A configuration value out of its range.
    #[error("{name} = {value} is invalid: {reason}")]
    InvalidParameter {
        /// The parameter (`gain.lambda`, `dt`, …).
        name: &'static str,
        /// The value given.
        value: f64,
        /// The range it must lie in.
        reason: &'static str,
    },
    /// No feasible start configuration was found.
    #[error("no feasible start found in {attempts} attempts: {last}")]
    NoFeasibleStart {
        /// Draws tried.
        attempts: usize,
        /// Why the last one failed.
        last: String,
    },
    /// A joint left its position limits (a bug in the limit stages if it ever happens).
    #[error("joint {joint} position {value:.6} rad left its limits [{min:.6}, {max:.6}] rad")]
    JointLimitViolated {
        /// The joint, 1-based.
        joint: usize,
        /// The position (rad).
        value: f64,
        /// Lower limit (rad).
        min: f64,
        /// Upper limit (rad).
        max: f64,
    },
    /// A joint velocity beyond its limit (a bug in the limit stages if it ever happens).
    #[error("joint {joint} velocity {value:.6} rad/s exceeds its limit {max:.6} rad/s")]
    JointVelocityExceeded {
        /// The joint, 1-based.
        joint: usize,
        /// The velocity (rad/s).
        value: f64,
        /// The limit (rad/s).
        max: f64,
    },
    /// From the robot crate (kinematics, IK).
    #[error(transparent)]
    Robot(#[from] vservo_robot::Error),
    /// From the vision crate (projection, camera model).
    #[error(transparent)]
    Vision(#[from] vservo_vision::Error),
}

/// The servo crate's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// From the workspace's one finiteness check, `vservo_robot::math::check_finite` (1-based
/// index), into this crate's variant (0-based, as the feature indices of [`Error::InvalidDepth`]).
impl From<vservo_robot::math::NonFinite> for Error {
    fn from(e: vservo_robot::math::NonFinite) -> Self {
        Error::NonFinite {
            what: e.what,
            index: e.index.saturating_sub(1),
            value: e.value,
        }
    }
}

/// Checks `value` is finite and `> 0`.
pub fn check_positive(name: &'static str, value: f64) -> Result<f64> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(Error::InvalidParameter {
            name,
            value,
            reason: "must be finite and > 0",
        })
    }
}
