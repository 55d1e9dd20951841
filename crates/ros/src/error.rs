//! The crate's error type.

use std::path::PathBuf;

/// Everything that can go wrong in the ROS 2 bridge.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A CDR payload did not encode or decode as the named type.
    #[error("{type_name}: CDR {action} failed: {reason}")]
    Cdr {
        /// ROS type name.
        type_name: String,
        /// `encoding` or `decoding`.
        action: &'static str,
        /// What the CDR codec said.
        reason: String,
    },
    /// The 4-byte encapsulation header is missing or names a representation other than plain
    /// CDR (e.g. XCDR2 or a parameter list).
    #[error("{type_name}: unsupported CDR encapsulation {header:02x?} (expected 00 01 or 00 00)")]
    Encapsulation {
        /// ROS type name.
        type_name: String,
        /// The header bytes found (fewer than 4 if the payload is shorter).
        header: Vec<u8>,
    },
    /// Bytes left over after the message, more than alignment padding.
    #[error("{type_name}: {count} bytes left after the message (payload of {len} bytes)")]
    TrailingBytes {
        /// ROS type name.
        type_name: String,
        /// Bytes left over.
        count: usize,
        /// Payload length including the header.
        len: usize,
    },
    /// A message is well-formed CDR but its content is unusable (wrong image encoding, sizes that
    /// disagree, a zero quaternion, ...).
    #[error("{type_name}: {reason}")]
    BadMessage {
        /// ROS type name.
        type_name: &'static str,
        /// What is wrong, with the offending values.
        reason: String,
    },
    /// A setting is out of range.
    #[error("ros setting {field}: {reason}")]
    Config {
        /// The setting (`topics.tf`, `rates.step_hz`, ...).
        field: String,
        /// What is wrong, with the value.
        reason: String,
    },
    /// Writing or reading an MCAP file failed.
    #[error("MCAP file {path}: {reason}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// What the MCAP library said.
        reason: String,
    },
    /// The DDS layer refused an operation (participant, topic, publisher, a sample that does
    /// not decode).
    #[error("DDS: {0}")]
    Dds(String),
    /// A file operation failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A recorder was used after [`crate::record::Recorder::finish`] failed, or a channel is
    /// unknown.
    #[error("recorder: {0}")]
    Recorder(String),
    /// The simulator failed.
    #[error(transparent)]
    Sim(#[from] vservo_sim::Error),
    /// A camera model is invalid.
    #[error(transparent)]
    Vision(#[from] vservo_vision::Error),
    /// The servo loop (scenario, detector, predictor, law).
    #[error(transparent)]
    Run(#[from] vservo_run::Error),
    /// The robot model.
    #[error(transparent)]
    Robot(#[from] vservo_robot::Error),
}

/// The crate's result type.
pub type Result<T> = std::result::Result<T, Error>;
