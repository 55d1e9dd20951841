//! The one error type of `vservo-run`: every failure names what and where.

use std::path::PathBuf;

/// Everything that can go wrong in a closed-loop run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A scenario file is malformed or inconsistent.
    #[error("{}{}: {message}", path.display(), line.map(|l| format!(":{l}")).unwrap_or_default())]
    Scenario {
        /// The scenario file.
        path: PathBuf,
        /// 1-based line of the offending entry, when known.
        line: Option<usize>,
        /// What is wrong.
        message: String,
    },
    /// A parameter is out of its range.
    #[error("invalid {name}: {message}")]
    Invalid {
        /// The parameter.
        name: String,
        /// Why.
        message: String,
    },
    /// An observer of the run (e.g. a bag recorder) failed.
    #[error("observer: {message}")]
    Observer {
        /// Why.
        message: String,
    },
    /// A predictor cannot be built or loaded.
    #[error("predictor {name}: {message}")]
    Predictor {
        /// The predictor (name or folder).
        name: String,
        /// Why.
        message: String,
    },
    /// A detector failed.
    #[error("detector {name}: {message}")]
    Detector {
        /// The detector.
        name: String,
        /// Why.
        message: String,
    },
    /// The target is not in the scene.
    #[error("target {0:?} is not an object of the scene")]
    NoTarget(String),
    /// A start or viewing pose cannot be reached.
    #[error("{what}: {message}")]
    Unreachable {
        /// Which pose.
        what: &'static str,
        /// Why.
        message: String,
    },
    /// A file cannot be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The simulator failed.
    #[error(transparent)]
    Sim(#[from] vservo_sim::Error),
    /// The servo law failed.
    #[error(transparent)]
    Servo(#[from] vservo_servo::Error),
    /// The robot model failed.
    #[error(transparent)]
    Robot(#[from] vservo_robot::Error),
    /// The planner failed.
    #[error(transparent)]
    Plan(#[from] vservo_plan::Error),
    /// The learn crate failed.
    #[error(transparent)]
    Learn(#[from] vservo_learn::Error),
    /// A file could not be written atomically.
    #[error(transparent)]
    Write(#[from] vservo_io::Error),
    /// A figure could not be drawn.
    #[error(transparent)]
    Plot(#[from] vservo_plot::Error),
    /// JSON could not be written or read.
    #[error("{what}: {source}")]
    Json {
        /// What was being (de)serialised.
        what: String,
        /// The cause.
        source: serde_json::Error,
    },
}

/// `Result` with [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

/// An [`Error::Invalid`].
pub(crate) fn invalid(name: impl Into<String>, message: impl Into<String>) -> Error {
    Error::Invalid {
        name: name.into(),
        message: message.into(),
    }
}
