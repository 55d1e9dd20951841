//! The plan crate's error type: every variant names the offending value, where it sits and the
//! bound it broke.

/// Errors of the plan crate.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A number that must be finite is NaN or infinite.
    #[error("{what} {index} is not finite ({value})")]
    NonFinite {
        /// What the number is ("waypoint 2 joint", "duration").
        what: &'static str,
        /// Its index, 1-based.
        index: usize,
        /// The value found.
        value: f64,
    },
    /// A velocity or acceleration limit is not a positive finite number.
    #[error("joint {joint} {what} limit {value} must be positive and finite")]
    InvalidLimit {
        /// The joint, 1-based.
        joint: usize,
        /// `"velocity"` or `"acceleration"`.
        what: &'static str,
        /// The value found (rad/s or rad/s²).
        value: f64,
    },
    /// Position limits that are not an interval `min < max`.
    #[error("joint {joint} position limits [{min}, {max}] rad are not an interval")]
    InvalidPositionLimits {
        /// The joint, 1-based.
        joint: usize,
        /// Lower bound (rad).
        min: f64,
        /// Upper bound (rad).
        max: f64,
    },
    /// A segment duration that is not a positive finite number.
    #[error("segment {segment} duration {value} s must be positive and finite")]
    InvalidDuration {
        /// The segment, 1-based.
        segment: usize,
        /// The value found (s).
        value: f64,
    },
    /// Time stamps that do not increase strictly.
    #[error("time {index} ({value} s) does not increase past the previous one ({previous} s)")]
    NonIncreasingTime {
        /// The index of the offending stamp, 0-based.
        index: usize,
        /// The offending stamp (s).
        value: f64,
        /// The stamp before it (s).
        previous: f64,
    },
    /// A configuration parameter outside its range.
    #[error("{name} = {value} is invalid: {expected}")]
    InvalidParameter {
        /// The parameter's name, as in the config struct.
        name: &'static str,
        /// The value found.
        value: f64,
        /// The range or rule it must satisfy.
        expected: &'static str,
    },
    /// A waypoint outside the joint position limits.
    #[error(
        "waypoint {waypoint} joint {joint} position {value:.6} rad lies outside [{min:.6}, {max:.6}] rad"
    )]
    WaypointOutOfLimits {
        /// The waypoint, 0-based (0 start, 1 and 2 vias, 3 end).
        waypoint: usize,
        /// The joint, 1-based.
        joint: usize,
        /// Its position (rad).
        value: f64,
        /// Lower bound (rad).
        min: f64,
        /// Upper bound (rad).
        max: f64,
    },
    /// A given Cartesian waypoint cannot be reached on the start's IK branch within limits.
    #[error("waypoint {waypoint} cannot be reached: {source}")]
    Unreachable {
        /// The waypoint, 0-based.
        waypoint: usize,
        /// Why the robot crate rejected it.
        #[source]
        source: vservo_robot::Error,
    },
    /// A given Cartesian waypoint is reachable, but not on the start's branch.
    #[error("waypoint {waypoint} is reachable only on other IK branches than the start's")]
    BranchUnavailable {
        /// The waypoint, 0-based.
        waypoint: usize,
    },
    /// The 3-5-3 spline through these waypoints leaves the position limits at every timing.
    #[error(
        "joint {joint} leaves its position limits ({value:.4} rad, limits [{min:.4}, {max:.4}]) for every segment-time ratio tried"
    )]
    PositionInfeasible {
        /// The joint, 1-based.
        joint: usize,
        /// The most out-of-range position found (rad).
        value: f64,
        /// Lower bound (rad).
        min: f64,
        /// Upper bound (rad).
        max: f64,
    },
    /// Random drawing found no acceptable trajectory within the attempt budget.
    #[error("trajectory {trajectory}: no acceptable waypoint set after {attempts} attempts")]
    TooManyRejections {
        /// The trajectory index, 0-based.
        trajectory: usize,
        /// Attempts made.
        attempts: usize,
    },
    /// The time-optimal reference (rsruckig) failed.
    #[error("time-optimal reference, move {segment}: {message}")]
    Reference {
        /// The rest-to-rest move, 1-based.
        segment: usize,
        /// rsruckig's message.
        message: String,
    },
    /// Writing Parquet failed.
    #[error("parquet: {0}")]
    Parquet(String),
    /// A dataset file could not be read.
    #[error("cannot read {path}: {source}")]
    ReadFile {
        /// The file.
        path: std::path::PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A dataset file breaks the schema (`vservo_plan::dataset`): what, in which file, and on
    /// which line when the format has lines.
    #[error("{}{}: {message}", path.display(), line.map(|l| format!(":{l}")).unwrap_or_default())]
    DatasetFile {
        /// The file.
        path: std::path::PathBuf,
        /// The 1-based line (CSV), when known.
        line: Option<usize>,
        /// What is wrong.
        message: String,
    },
    /// Serialising the metadata failed.
    #[error("metadata: {0}")]
    Json(#[from] serde_json::Error),
    /// An error of the robot crate (kinematics).
    #[error(transparent)]
    Robot(#[from] vservo_robot::Error),
    /// An atomic file write (`vservo_io::write_atomic`) failed.
    #[error(transparent)]
    File(#[from] vservo_io::Error),
    /// A figure could not be drawn.
    #[error(transparent)]
    Plot(#[from] vservo_plot::Error),
}

/// The plan crate's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// The workspace's one finiteness check; its [`vservo_robot::math::NonFinite`] converts into
/// [`Error::NonFinite`] with `?`.
pub(crate) use vservo_robot::math::check_finite;

impl From<vservo_robot::math::NonFinite> for Error {
    fn from(e: vservo_robot::math::NonFinite) -> Self {
        Self::NonFinite {
            what: e.what,
            index: e.index,
            value: e.value,
        }
    }
}
