//! # vservo-io
//!
//! Atomic file output for every vservo crate, with no dependency on the domain crates.
//!
//! A write goes to a uniquely named temporary file in the target's own folder
//! (`tempfile::Builder::tempfile_in`, the same mechanism as `NamedTempFile::new_in`), is flushed
//! and synced to disk, then renamed over the target (`TempPath::persist`, one `rename(2)`). A
//! reader therefore sees either the old file or the complete new one; a crash, a full disk or an
//! error in the caller's writer leaves the target untouched and removes the temporary file. The
//! temporary name is random (`.NAME.XXXXXX.tmp`), so two threads or processes writing the same
//! target never share a temporary file; the last rename wins.
//!
//! New files get the usual `0o666` minus the umask (not `tempfile`'s private `0o600`), as
//! `File::create` would give them.

#![warn(missing_docs)]

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// Errors of atomic writes: each names the file it was writing.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// Creating the folder or the temporary file, writing, syncing or renaming failed.
    #[error("{path}: {source}")]
    Io {
        /// The target file.
        path: PathBuf,
        /// The operating-system error.
        source: std::io::Error,
    },
    /// The caller's writer callback failed; the target is left as it was.
    #[error("{path}: {source}")]
    Writer {
        /// The target file.
        path: PathBuf,
        /// The callback's error.
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
    /// The path names no file (it is empty, `/` or ends in `..`).
    #[error("{path}: not a file path")]
    NotAFile {
        /// The path given.
        path: PathBuf,
    },
}

/// The io crate's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Writes `bytes` to `path` atomically (see the [crate docs](crate)). Parent folders are created.
///
/// # Errors
/// [`Error::Io`] naming `path` when the folder, the temporary file, the write or the rename fails;
/// [`Error::NotAFile`] when `path` has no file name.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_with(path, |w| w.write_all(bytes))
}

/// Writes `path` atomically through a buffered writer handed to `write` (for encoders that
/// stream: CSV, Parquet, PNG). The file is renamed into place only when `write` returns `Ok`;
/// otherwise the temporary file is removed and the target is left as it was. Parent folders are
/// created. The writer is `Write + Seek + Send`.
///
/// ```
/// # let dir = std::env::temp_dir().join(format!("vservo-io-doc-{}", std::process::id()));
/// use std::io::Write;
/// let path = dir.join("table.csv");
/// vservo_io::write_atomic_with(&path, |w| {
///     writeln!(w, "t,x")?;
///     writeln!(w, "0,1.5")
/// })?;
/// assert_eq!(std::fs::read_to_string(&path)?, "t,x\n0,1.5\n");
/// # std::fs::remove_dir_all(&dir)?;
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
///
/// # Errors
/// [`Error::Writer`] carrying the callback's error; [`Error::Io`] and [`Error::NotAFile`] as in
/// [`write_atomic`].
pub fn write_atomic_with<F, E>(path: &Path, write: F) -> Result<()>
where
    F: FnOnce(&mut BufWriter<File>) -> std::result::Result<(), E>,
    E: Into<Box<dyn std::error::Error + Send + Sync + 'static>>,
{
    let io = |source| Error::Io {
        path: path.to_path_buf(),
        source,
    };
    let Some(name) = path.file_name() else {
        return Err(Error::NotAFile {
            path: path.to_path_buf(),
        });
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    std::fs::create_dir_all(dir).map_err(io)?;
    let prefix = format!(".{}.", name.to_string_lossy());
    let mut builder = tempfile::Builder::new();
    builder.prefix(&prefix).suffix(".tmp");
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o666));
    }
    let tmp = builder.tempfile_in(dir).map_err(io)?;
    // The TempPath removes the temporary file when dropped on any early return below.
    let (file, tmp_path) = tmp.into_parts();
    let mut writer = BufWriter::new(file);
    write(&mut writer).map_err(|e| Error::Writer {
        path: path.to_path_buf(),
        source: e.into(),
    })?;
    let file = writer.into_inner().map_err(|e| io(e.into_error()))?;
    file.sync_all().map_err(io)?;
    drop(file);
    tmp_path.persist(path).map_err(|e| io(e.error))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    fn scratch(tag: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("vservo-io-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    fn entries(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn writes_and_replaces_leaving_no_temporary() {
        let dir = scratch("replace");
        let p = dir.join("sub").join("a.txt");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        assert_eq!(entries(p.parent().unwrap()), ["a.txt"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn failing_writer_keeps_the_old_file_and_cleans_up() {
        let dir = scratch("fail");
        let p = dir.join("keep.txt");
        write_atomic(&p, b"old").unwrap();
        let err = write_atomic_with(&p, |w| {
            w.write_all(b"half")?;
            Err(std::io::Error::other("encoder gave up"))
        })
        .unwrap_err();
        assert!(matches!(err, Error::Writer { .. }), "{err:?}");
        let msg = err.to_string();
        assert!(
            msg.contains("keep.txt") && msg.contains("encoder gave up"),
            "{msg}"
        );
        assert_eq!(std::fs::read(&p).unwrap(), b"old");
        assert_eq!(entries(&dir), ["keep.txt"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn concurrent_writers_of_one_target_do_not_collide() {
        // The old pid-named temporary file was shared by all threads of a process: two threads
        // writing the same target truncated each other's temporary and one rename failed.
        let dir = scratch("threads");
        let p = dir.join("same.bin");
        let payloads: Vec<Vec<u8>> = (0..8u8).map(|i| vec![i; 64 * 1024]).collect();
        std::thread::scope(|s| {
            for bytes in &payloads {
                let p = &p;
                s.spawn(move || {
                    for _ in 0..10 {
                        write_atomic(p, bytes).unwrap();
                    }
                });
            }
        });
        let got = std::fs::read(&p).unwrap();
        assert!(payloads.contains(&got), "the file is one complete payload");
        assert_eq!(entries(&dir), ["same.bin"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[cfg(unix)]
    #[test]
    fn new_files_are_not_private() {
        use std::os::unix::fs::PermissionsExt;
        let dir = scratch("mode");
        let p = dir.join("m.txt");
        write_atomic(&p, b"x").unwrap();
        let mode = std::fs::metadata(&p).unwrap().permissions().mode() & 0o777;
        // Whatever the umask, group/other bits it leaves are not stripped as 0o600 would.
        let reference = dir.join("ref.txt");
        std::fs::write(&reference, b"x").unwrap();
        let want = std::fs::metadata(&reference).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, want);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn unwritable_or_nameless_paths_are_errors() {
        let err = write_atomic(Path::new("/proc/definitely/not/here.txt"), b"x").unwrap_err();
        assert!(err.to_string().contains("/proc/definitely"), "{err}");
        let err = write_atomic(Path::new("/"), b"x").unwrap_err();
        assert!(matches!(err, Error::NotAFile { .. }), "{err:?}");
    }
}
