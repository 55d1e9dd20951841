//! The robot crate's error type: every variant names the offending value and the bound it broke.

use std::path::PathBuf;

/// Why a pose cannot be reached by the analytic solver, before joint limits are considered.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum Unreachable {
    /// The wrist centre lies farther from the shoulder than the stretched arm reaches.
    TooFar {
        /// Shoulder-to-wrist-centre distance asked for (m).
        distance: f64,
        /// The longest distance the arm spans (m).
        reach: f64,
    },
    /// The wrist centre lies closer to the shoulder than the folded arm allows.
    TooClose {
        /// Shoulder-to-wrist-centre distance asked for (m).
        distance: f64,
        /// The shortest distance the folded arm spans (m).
        min_reach: f64,
    },
    /// The wrist centre lies inside the cylinder of radius |d2 + d3| around joint 1's axis.
    InsideShoulderOffset {
        /// Horizontal distance of the wrist centre from joint 1's axis (m).
        radius: f64,
        /// The lateral shoulder offset |d2 + d3| (m).
        offset: f64,
    },
}

impl std::fmt::Display for Unreachable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::TooFar { distance, reach } => write!(
                f,
                "wrist centre is {distance:.4} m from the shoulder, beyond the arm's reach of {reach:.4} m"
            ),
            Self::TooClose {
                distance,
                min_reach,
            } => write!(
                f,
                "wrist centre is {distance:.4} m from the shoulder, closer than the folded arm's {min_reach:.4} m"
            ),
            Self::InsideShoulderOffset { radius, offset } => write!(
                f,
                "wrist centre is {radius:.4} m from the base axis, inside the shoulder offset of {offset:.4} m"
            ),
        }
    }
}

/// Errors of the robot crate.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A number that must be finite is NaN or infinite.
    #[error("{what} {index} is not finite ({value})")]
    NonFinite {
        /// What the number is ("joint", "pose component").
        what: &'static str,
        /// Its index, 1-based for joints.
        index: usize,
        /// The value found.
        value: f64,
    },
    /// A joint position lies outside its limits.
    #[error(
        "joint {joint} position {value:.6} rad lies outside its limits [{min:.6}, {max:.6}] rad"
    )]
    JointOutOfLimits {
        /// The joint, 1-based.
        joint: usize,
        /// The position (rad).
        value: f64,
        /// Lower limit (rad).
        min: f64,
        /// Upper limit (rad).
        max: f64,
    },
    /// The pose cannot be reached by any configuration, whatever the limits.
    #[error("unreachable pose: {0}")]
    Unreachable(Unreachable),
    /// Every branch that reaches the pose violates a joint limit.
    #[error(
        "pose reachable by {branches} inverse-kinematics branches, but each violates a joint limit (first: joint {joint} needs {value:.4} rad, limits [{min:.4}, {max:.4}])"
    )]
    OutOfLimits {
        /// How many branches reach the pose.
        branches: usize,
        /// The first violated joint of the branch nearest the seed, 1-based.
        joint: usize,
        /// The position that joint would need (rad).
        value: f64,
        /// Its lower limit (rad).
        min: f64,
        /// Its upper limit (rad).
        max: f64,
    },
    /// The numeric solver stopped without meeting its tolerance.
    #[error(
        "numeric IK did not converge in {iterations} iterations: residual {position:.3e} m, {orientation:.3e} rad"
    )]
    NotConverged {
        /// Iterations run.
        iterations: usize,
        /// Final position residual (m).
        position: f64,
        /// Final orientation residual (rad).
        orientation: f64,
    },
    /// The analytic solver does not apply to this chain's geometry.
    #[error("analytic IK needs a spherical-wrist arm of the ER20 DH geometry: {0}")]
    AnalyticIkUnsupported(String),
    /// A robot description is inconsistent.
    #[error("invalid robot model: {0}")]
    InvalidModel(String),
    /// A URDF file could not be used.
    #[error("URDF {path}: {message}")]
    Urdf {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// Writing an output file failed (atomic write, `vservo_io`).
    #[error(transparent)]
    Write(#[from] vservo_io::Error),
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating-system error.
        source: std::io::Error,
    },
}

impl From<crate::math::NonFinite> for Error {
    fn from(e: crate::math::NonFinite) -> Self {
        Self::NonFinite {
            what: e.what,
            index: e.index,
            value: e.value,
        }
    }
}

/// The robot crate's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;
