//! The simulator's error type: scene files are reported with their path and line.

use std::path::PathBuf;

/// Errors of the simulator.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A scene file is malformed or inconsistent.
    #[error("{path}:{line}: {message}")]
    Scene {
        /// The scene file.
        path: PathBuf,
        /// 1-based line of the offending entry (0 when unknown).
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A mesh file cannot be used.
    #[error("mesh {path}: {message}")]
    Mesh {
        /// The mesh file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// An invalid setting outside a file (command line, code).
    #[error("{0}")]
    Invalid(String),
    /// A robot-model error.
    #[error(transparent)]
    Robot(#[from] vservo_robot::Error),
    /// A camera-model error.
    #[error(transparent)]
    Vision(#[from] vservo_vision::Error),
    /// Writing output failed.
    #[error("{path}: {message}")]
    Output {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
}

/// The simulator's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;
