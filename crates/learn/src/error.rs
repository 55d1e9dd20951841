//! The crate's single error type.

use std::path::PathBuf;

/// Everything that can go wrong in `vservo-learn`.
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
    /// An atomic file write (`vservo_io::write_atomic`) failed.
    #[error(transparent)]
    File(#[from] vservo_io::Error),
    /// A figure could not be drawn.
    #[error(transparent)]
    Plot(#[from] vservo_plot::Error),
    /// The dataset file breaks the plan crate's schema (file, line, column named).
    #[error(transparent)]
    Plan(#[from] vservo_plan::Error),
    /// A CSV/Parquet dataset line or column could not be parsed.
    #[error("{path}:{line}: {msg}")]
    Parse {
        /// Dataset file.
        path: PathBuf,
        /// 1-based line (0 when not line-based, e.g. Parquet).
        line: usize,
        /// What was wrong.
        msg: String,
    },
    /// The dataset is unusable for the requested protocol.
    #[error("dataset: {0}")]
    Dataset(String),
    /// A config value is out of range: field, value and the bound it violates.
    #[error("invalid config: {field} = {value} ({expected})")]
    InvalidConfig {
        /// Field name.
        field: &'static str,
        /// Offending value, formatted.
        value: String,
        /// What was expected.
        expected: &'static str,
    },
    /// Tensor/array shapes do not match.
    #[error("shape mismatch in {what}: expected {expected:?}, got {got:?}")]
    Shape {
        /// Which quantity.
        what: &'static str,
        /// Expected shape.
        expected: Vec<usize>,
        /// Actual shape.
        got: Vec<usize>,
    },
    /// A checkpoint or model file is corrupt, truncated or was written for another model.
    #[error("checkpoint {path}: {msg}")]
    Checkpoint {
        /// Checkpoint file.
        path: PathBuf,
        /// What is wrong with it.
        msg: String,
    },
    /// Training diverged (non-finite loss) at the given epoch and batch.
    #[error("training diverged: loss {loss} at epoch {epoch}, batch {batch}")]
    Diverged {
        /// Epoch (0-based).
        epoch: usize,
        /// Batch within the epoch (0-based).
        batch: usize,
        /// Offending loss value.
        loss: f64,
    },
    /// A linear solve (ridge, Kalman, KAN grid update) failed.
    #[error("numerical failure in {0}")]
    Numerical(&'static str),
    /// JSON (de)serialisation failure.
    #[error("json: {0}")]
    Json(#[from] serde_json::Error),
}

/// Crate result alias.
pub type Result<T, E = Error> = std::result::Result<T, E>;

pub(crate) fn io_err(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |source| Error::Io {
        path: path.to_path_buf(),
        source,
    }
}
