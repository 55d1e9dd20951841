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
    /// An atomic write (`vservo_io`) failed: the file and why.
    #[error(transparent)]
    Write(#[from] vservo_io::Error),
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
    /// A tensor the model needs is absent from a weights file.
    #[error("{path}: missing tensor {name} (shape {shape:?})")]
    MissingTensor {
        /// The weights file.
        path: PathBuf,
        /// The tensor name, in the hub layout.
        name: String,
        /// The shape the model expects.
        shape: Vec<usize>,
    },
    /// A weights file has tensors the model does not use.
    #[error("{path}: unexpected tensor {name}{more}")]
    UnexpectedTensor {
        /// The weights file.
        path: PathBuf,
        /// The first unexpected tensor name, as stored.
        name: String,
        /// ", and N more" when there are several.
        more: String,
    },
    /// A stored tensor has the wrong shape or dtype.
    #[error(
        "{path}: tensor {name} has shape {found:?} ({dtype}), the model needs {expected:?} (F32, F16 or BF16)"
    )]
    TensorShape {
        /// The weights file.
        path: PathBuf,
        /// The tensor name, as stored.
        name: String,
        /// The stored shape.
        found: Vec<usize>,
        /// The stored dtype.
        dtype: String,
        /// The shape the model expects.
        expected: Vec<usize>,
    },
    /// A safetensors file is malformed.
    #[error("{path}: not a readable safetensors file: {msg}")]
    Safetensors {
        /// The file.
        path: PathBuf,
        /// The parser's message.
        msg: String,
    },
    /// An image could not be decoded or has an unusable size.
    #[error("{what}: {msg}")]
    Image {
        /// The file or buffer.
        what: String,
        /// What is wrong.
        msg: String,
    },
    /// A training checkpoint cannot be used.
    #[error("checkpoint {path}: {msg}")]
    Checkpoint {
        /// The checkpoint file.
        path: PathBuf,
        /// What is wrong.
        msg: String,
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
