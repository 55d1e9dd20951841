//! The simulator's error type: scene files are reported with their path and line.

use std::path::PathBuf;

/// Errors of the simulator.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A scene file is malformed or inconsistent: `FILE:LINE: message`, or `FILE: message`
    /// when no line is known (a whole-table check, an unreadable file).
    #[error("{}{}: {message}", path.display(), line.map(|l| format!(":{l}")).unwrap_or_default())]
    Scene {
        /// The scene file.
        path: PathBuf,
        /// 1-based line of the offending entry, when known.
        line: Option<usize>,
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
    /// Writing a file atomically failed.
    #[error(transparent)]
    Write(#[from] vservo_io::Error),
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
