//! Atomic file writes, kept for crates that have not yet switched to the `vservo-io` crate.
//!
//! Deprecated: call [`vservo_io::write_atomic`] directly. This wrapper only maps its error into
//! [`Error::Io`] and will be removed once no crate uses it. (It is not marked `#[deprecated]`
//! because the workspace builds with `-D warnings`.)

use crate::error::{Error, Result};
use std::path::Path;

/// Writes `bytes` to `path` atomically through [`vservo_io::write_atomic`]; parent folders are
/// created. Deprecated: use `vservo_io::write_atomic`.
///
/// # Errors
/// [`Error::Io`] naming `path` when the write fails.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    vservo_io::write_atomic(path, bytes).map_err(|e| match e {
        vservo_io::Error::Io { path, source } => Error::Io { path, source },
        other => Error::Io {
            path: path.to_path_buf(),
            source: std::io::Error::other(other.to_string()),
        },
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn forwards_and_names_the_path_on_error() {
        let dir = std::env::temp_dir().join(format!("vservo-robot-io-{}", std::process::id()));
        let p = dir.join("a.txt");
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        std::fs::remove_dir_all(&dir).unwrap();
        let err = write_atomic(Path::new("/proc/definitely/not/here.txt"), b"x").unwrap_err();
        assert!(matches!(err, Error::Io { .. }));
        assert!(err.to_string().contains("/proc/definitely"));
    }
}
