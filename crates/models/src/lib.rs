//! # vservo-models
//!
//! Where vservo finds the models it names (`small-detr`, `bilstm-kan`,
//! `transformer-mlp+ridge`), wherever the binary runs. A name is looked up, in this order:
//! 1. `DIR/<name>` for the folder given by `--models DIR`;
//! 2. `$VSERVO_MODELS/<name>`;
//! 3. the copy embedded in the binary (cargo feature `embedded`, on by default: the files of
//!    `models/<name>/` at build time), written once into a cache folder named by its content
//!    hash, `$VSERVO_CACHE`, else `$XDG_CACHE_HOME/vservo`, else `$HOME/.cache/vservo`, else the
//!    system's temporary folder, as `models/<hash>/<name>/` (written in a temporary folder and
//!    renamed, so a reader sees all of it or none; a new build with other weights gets a new
//!    folder; the folder keeps the model's name, which reports show).
//!
//! Never the compile-time source path: a binary copied or installed elsewhere and run from any
//! directory finds the same models. The loaders stay folder-based (Hugging Face and safetensors
//! layouts), so the embedded copy is a folder like any other. Written by hand because it is a
//! lookup and a file copy: no crate does this better.

use std::path::{Path, PathBuf};

/// The variable naming a folder of models.
pub const ENV: &str = "VSERVO_MODELS";

/// Errors: each names the folder it was writing.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// Writing the embedded copy failed.
    #[error("writing the embedded model {name} to {path}: {message}")]
    Extract {
        /// The model.
        name: String,
        /// The folder.
        path: PathBuf,
        /// What failed.
        message: String,
    },
}

/// One embedded model: its name and its files `(file name, bytes)`.
#[derive(Debug, Clone, Copy)]
pub struct Embedded {
    /// The model's name.
    pub name: &'static str,
    /// Its files.
    pub files: &'static [(&'static str, &'static [u8])],
}

#[cfg(feature = "embedded")]
macro_rules! model_file {
    ($model:literal, $file:literal) => {
        (
            $file,
            include_bytes!(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../../models/",
                $model,
                "/",
                $file
            )) as &[u8],
        )
    };
}

/// The models embedded in this binary (none without the `embedded` feature).
#[cfg(feature = "embedded")]
pub const EMBEDDED: &[Embedded] = &[
    Embedded {
        name: "small-detr",
        files: &[
            model_file!("small-detr", "config.json"),
            model_file!("small-detr", "preprocessor_config.json"),
            model_file!("small-detr", "model.safetensors"),
            model_file!("small-detr", "README.md"),
        ],
    },
    Embedded {
        name: "bilstm-kan",
        files: &[
            model_file!("bilstm-kan", "model.json"),
            model_file!("bilstm-kan", "model.safetensors"),
            model_file!("bilstm-kan", "README.md"),
        ],
    },
    Embedded {
        name: "transformer-mlp+ridge",
        files: &[
            model_file!("transformer-mlp+ridge", "model.json"),
            model_file!("transformer-mlp+ridge", "model.safetensors"),
            model_file!("transformer-mlp+ridge", "README.md"),
        ],
    },
];

/// The models embedded in this binary (none without the `embedded` feature).
#[cfg(not(feature = "embedded"))]
pub const EMBEDDED: &[Embedded] = &[];

/// The names of the embedded models.
#[must_use]
pub fn embedded_names() -> Vec<&'static str> {
    EMBEDDED.iter().map(|e| e.name).collect()
}

/// The folder of model `name` (module doc), or `None` when no step has it. `models` is
/// `--models DIR`. An embedded model is written to the cache on first use.
///
/// # Errors
/// Writing the embedded copy failed.
pub fn find(name: &str, models: Option<&Path>) -> Result<Option<PathBuf>, Error> {
    find_in(
        name,
        models,
        std::env::var_os(ENV).map(PathBuf::from),
        EMBEDDED,
        &cache_dir(),
    )
}

/// [`find`] with every source given: the step order of the module doc.
///
/// # Errors
/// Writing the embedded copy failed.
pub fn find_in(
    name: &str,
    models: Option<&Path>,
    env: Option<PathBuf>,
    embedded: &[Embedded],
    cache: &Path,
) -> Result<Option<PathBuf>, Error> {
    if name.is_empty() || name.contains(['/', '\\']) || name == "." || name == ".." {
        return Ok(None);
    }
    for dir in models.map(Path::to_path_buf).into_iter().chain(env) {
        let p = dir.join(name);
        if p.is_dir() {
            return Ok(Some(p));
        }
    }
    match embedded.iter().find(|e| e.name == name) {
        Some(e) => extract(e, cache).map(Some),
        None => Ok(None),
    }
}

/// `$VSERVO_CACHE`, `$XDG_CACHE_HOME/vservo`, `$HOME/.cache/vservo` or `TMP/vservo-cache`.
#[must_use]
pub fn cache_dir() -> PathBuf {
    let var = |k: &str| {
        std::env::var_os(k)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
    };
    var("VSERVO_CACHE")
        .or_else(|| var("XDG_CACHE_HOME").map(|p| p.join("vservo")))
        .or_else(|| var("HOME").map(|p| p.join(".cache").join("vservo")))
        .unwrap_or_else(|| std::env::temp_dir().join("vservo-cache"))
}

/// FNV-1a (64 bit) over the files' names and bytes: names the cached copy.
fn content_hash(e: &Embedded) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for (n, b) in e.files {
        for &x in n.as_bytes().iter().chain(&[0u8]).chain(b.iter()) {
            h ^= u64::from(x);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

/// Writes `e` under `cache/models/<hash>/<name>/` unless it is there already; returns the folder.
fn extract(e: &Embedded, cache: &Path) -> Result<PathBuf, Error> {
    let root = cache
        .join("models")
        .join(format!("{:016x}", content_hash(e)));
    let dir = root.join(e.name);
    let complete = |d: &Path| {
        e.files
            .iter()
            .all(|(n, b)| std::fs::metadata(d.join(n)).is_ok_and(|m| m.len() == b.len() as u64))
    };
    if complete(&dir) {
        return Ok(dir);
    }
    let fail = |path: &Path, message: String| Error::Extract {
        name: e.name.into(),
        path: path.to_path_buf(),
        message,
    };
    let tmp = root.join(format!(".{}-{}.tmp", e.name, std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(|x| fail(&tmp, x.to_string()))?;
    for (n, b) in e.files {
        vservo_io::write_atomic(&tmp.join(n), b).map_err(|x| fail(&tmp, x.to_string()))?;
    }
    if dir.exists() {
        // an incomplete copy (a crash, or a cache cleaned by hand)
        let _ = std::fs::remove_dir_all(&dir);
    }
    if let Err(x) = std::fs::rename(&tmp, &dir) {
        // another process renamed its complete copy first
        let _ = std::fs::remove_dir_all(&tmp);
        if !complete(&dir) {
            return Err(fail(&dir, x.to_string()));
        }
    }
    Ok(dir)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    const TOY: Embedded = Embedded {
        name: "toy",
        files: &[("a.json", b"{}"), ("w.bin", &[1, 2, 3])],
    };

    #[test]
    fn the_search_order_is_models_then_env_then_embedded() {
        let t = tempfile::tempdir().unwrap();
        let (m, env, cache) = (t.path().join("m"), t.path().join("env"), t.path().join("c"));
        for d in [&m, &env] {
            std::fs::create_dir_all(d.join("toy")).unwrap();
        }
        let find = |models: Option<&Path>, env: Option<PathBuf>| {
            find_in("toy", models, env, &[TOY], &cache)
                .unwrap()
                .unwrap()
        };
        assert_eq!(find(Some(&m), Some(env.clone())), m.join("toy"));
        assert_eq!(find(None, Some(env.clone())), env.join("toy"));
        // a folder without the model falls through to the next step
        let empty = t.path().join("empty");
        assert_eq!(find(Some(&empty), Some(env.clone())), env.join("toy"));
        let e = find(Some(&empty), None);
        assert!(e.starts_with(cache.join("models")), "{e:?}");
        assert_eq!(e.file_name().unwrap(), "toy");
        assert_eq!(std::fs::read(e.join("w.bin")).unwrap(), [1, 2, 3]);
        assert_eq!(std::fs::read(e.join("a.json")).unwrap(), b"{}");
        // the second lookup finds the same folder; an unknown name or a path is not a model
        assert_eq!(find(None, None), e);
        assert!(
            find_in("nope", None, None, &[TOY], &cache)
                .unwrap()
                .is_none()
        );
        assert!(
            find_in("../toy", None, None, &[TOY], &cache)
                .unwrap()
                .is_none()
        );
    }

    #[test]
    fn a_truncated_cached_copy_is_written_again() {
        let t = tempfile::tempdir().unwrap();
        let dir = extract(&TOY, t.path()).unwrap();
        std::fs::write(dir.join("w.bin"), [1]).unwrap();
        assert_eq!(extract(&TOY, t.path()).unwrap(), dir);
        assert_eq!(std::fs::read(dir.join("w.bin")).unwrap(), [1, 2, 3]);
    }

    #[test]
    fn other_bytes_give_another_folder() {
        let other = Embedded {
            name: "toy",
            files: &[("a.json", b"{}"), ("w.bin", &[1, 2, 4])],
        };
        assert_ne!(content_hash(&TOY), content_hash(&other));
    }

    #[cfg(feature = "embedded")]
    #[test]
    fn the_committed_models_are_embedded() {
        assert_eq!(
            embedded_names(),
            ["small-detr", "bilstm-kan", "transformer-mlp+ridge"]
        );
        for e in EMBEDDED {
            assert!(e.files.iter().all(|(_, b)| !b.is_empty()), "{}", e.name);
        }
    }
}
