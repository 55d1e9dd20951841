//! The crate's single error type.

use std::path::PathBuf;

/// Everything that can go wrong in `vservo-detect`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// File-system failure, with the path involved.
    #[error("I/O error on {path}: {source}")]
    Io {
        /// File that failed.
        path: PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
    /// Atomic write or plotting through another vservo crate failed.
    #[error(transparent)]
    Robot(#[from] vservo_robot::Error),
    /// A PR-curve plot could not be drawn.
    #[error(transparent)]
    Plot(#[from] vservo_plot::Error),
    /// A VOC annotation, image set or results file is malformed: file, 1-based line (0 when
    /// not line-based) and what is wrong.
    #[error("{path}:{line}: {msg}")]
    Parse {
        /// The offending file.
        path: PathBuf,
        /// 1-based line, 0 when unknown.
        line: usize,
        /// What is wrong.
        msg: String,
    },
    /// A detection names an image that is not in the evaluated image set (the devkit's
    /// "unrecognized image").
    #[error("detection for unknown image {image:?} (class {class:?}): it is not in the image set")]
    UnknownImage {
        /// Image id as written in the detection.
        image: String,
        /// Class of the detection.
        class: String,
    },
    /// A value is out of its valid range: what, the value and the bound.
    #[error("invalid {what}: {value} ({expected})")]
    Invalid {
        /// Which quantity.
        what: String,
        /// The offending value, formatted.
        value: String,
        /// What was expected.
        expected: String,
    },
    /// A cost matrix for the assignment solver contains NaN or −∞ (scipy: "matrix contains
    /// invalid numeric entries"): row and column of the first such entry.
    #[error("cost matrix entry ({row}, {col}) is {value}: NaN and -inf are not allowed")]
    InvalidCost {
        /// Row of the entry.
        row: usize,
        /// Column of the entry.
        col: usize,
        /// The entry.
        value: f64,
    },
    /// No complete assignment of finite cost exists (scipy: "cost matrix is infeasible").
    #[error("cost matrix of {rows}×{cols} is infeasible: row {row} has no finite-cost assignment")]
    Infeasible {
        /// Rows of the matrix.
        rows: usize,
        /// Columns of the matrix.
        cols: usize,
        /// The row (of the possibly transposed matrix) whose augmenting path failed.
        row: usize,
    },
    /// Array lengths do not agree.
    #[error("shape mismatch in {what}: expected {expected}, got {got}")]
    Shape {
        /// Which quantity.
        what: String,
        /// Expected length or shape, formatted.
        expected: String,
        /// Actual length or shape, formatted.
        got: String,
    },
}

/// The crate's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// An [`Error::Io`] for `path`.
    pub(crate) fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> Self {
        let path = path.into();
        move |source| Self::Io { path, source }
    }
}
