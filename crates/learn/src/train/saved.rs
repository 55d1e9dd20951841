//! Model records in memory (checkpoint blobs) and trained-model folders on disk
//! ([`save_model`], [`load_model`]): `model.safetensors` and `model.json` with the FNV-1a
//! checksum of the weights (module doc of [`super`]).

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use burn::module::Module;
use burn::store::{ModuleRecord, ModuleSnapshot, SafetensorsStore};
use burn::tensor::{Bytes, Device};
use serde_json::json;

use super::TrainedModel;
use crate::error::{Error, Result, io_err};
use crate::models::{ModelConfig, Predictor};
use crate::store;

pub(super) fn record_bytes(model: &Predictor) -> Result<Vec<u8>> {
    model
        .clone()
        .into_record()
        .into_bytes()
        .map(|b| b.to_vec())
        .map_err(|e| Error::Checkpoint {
            path: PathBuf::new(),
            msg: format!("cannot serialise model: {e}"),
        })
}

pub(super) fn load_model_bytes(model: Predictor, bytes: &[u8], path: &Path) -> Result<Predictor> {
    let err = |msg: String| Error::Checkpoint {
        path: path.to_path_buf(),
        msg,
    };
    let rec = ModuleRecord::from_bytes(Bytes::from_bytes_vec(bytes.to_vec()))
        .map_err(|e| err(format!("model record unreadable: {e}")))?;
    model
        .try_load_record(rec)
        .map_err(|e| err(format!("model record does not fit this model: {e}")))
}

/// Format tag of `model.json`.
pub const MODEL_FORMAT: &str = "vservo-learn model v2";

/// The weights file of a model folder.
pub const WEIGHTS_FILE: &str = "model.safetensors";

/// The config file of a model folder.
pub const CONFIG_FILE: &str = "model.json";

/// FNV-1a (64-bit) of `bytes`, as 16 hex digits.
#[must_use]
pub fn checksum(bytes: &[u8]) -> String {
    format!("{:016x}", store::fnv1a(bytes))
}

/// The weights as safetensors bytes (tensor names are module paths).
pub fn safetensors_bytes(model: &Predictor) -> Result<Vec<u8>> {
    let mut st = SafetensorsStore::from_bytes(None).metadata("producer", "vservo-learn");
    let err = |e: burn::store::SafetensorsStoreError| Error::Checkpoint {
        path: PathBuf::from(WEIGHTS_FILE),
        msg: format!("cannot serialise weights: {e}"),
    };
    model.save_into(&mut st).map_err(err)?;
    st.get_bytes().map_err(err)
}

/// Writes a trained model folder `dir` ([`WEIGHTS_FILE`] + [`CONFIG_FILE`], module doc), each
/// file atomically; the weights first, so a crash between the two leaves a checksum mismatch,
/// never a silently wrong model.
pub fn save_model(tm: &TrainedModel, dir: &Path) -> Result<()> {
    let weights = safetensors_bytes(&tm.model)?;
    let h = json!({
        "format": MODEL_FORMAT,
        "name": tm.model_config.name(),
        "weights": WEIGHTS_FILE,
        "weights_fnv1a64": checksum(&weights),
        "model_config": tm.model_config,
        "data_config": tm.data_config,
        "train_config": tm.train_config,
        "standardizer": tm.standardizer,
        "split": tm.split,
        "train_ids": tm.train_ids,
        "dt": tm.dt,
        "base": tm.base,
        "history": tm.history,
        "best_epoch": tm.best_epoch,
        "stop": tm.stop,
        "train_seconds": tm.train_seconds,
        "params": tm.params,
    });
    vservo_io::write_atomic(&dir.join(WEIGHTS_FILE), &weights)?;
    vservo_io::write_atomic(
        &dir.join(CONFIG_FILE),
        serde_json::to_string_pretty(&h)?.as_bytes(),
    )?;
    Ok(())
}

/// Loads a model folder written by [`save_model`] onto `device` (a path to its
/// `model.json` works too). A corrupt or swapped weights file fails the checksum; weights
/// of another architecture fail with the first tensor that does not fit.
pub fn load_model(path: &Path, device: &Device) -> Result<TrainedModel> {
    if !path.exists() {
        return Err(io_err(path)(std::io::Error::from(
            std::io::ErrorKind::NotFound,
        )));
    }
    let dir = if path.is_dir() {
        path
    } else {
        path.parent().unwrap_or(Path::new("."))
    };
    let cfg_path = dir.join(CONFIG_FILE);
    let legacy = dir.join("model.vsm");
    if !cfg_path.exists() && legacy.is_file() {
        return load_legacy(&legacy, device);
    }
    let err = |p: &Path, msg: String| Error::Checkpoint {
        path: p.to_path_buf(),
        msg,
    };
    let text = std::fs::read_to_string(&cfg_path).map_err(io_err(&cfg_path))?;
    let h: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| err(&cfg_path, format!("not valid JSON: {e}")))?;
    if h["format"] != MODEL_FORMAT {
        return Err(err(
            &cfg_path,
            format!("format {} is not `{MODEL_FORMAT}`", h["format"]),
        ));
    }
    let field = |k: &str| {
        h.get(k)
            .cloned()
            .ok_or_else(|| err(&cfg_path, format!("missing field `{k}`")))
    };
    let de = |k: &str| -> Result<serde_json::Value> { field(k) };
    macro_rules! get {
        ($k:expr) => {
            serde_json::from_value(de($k)?).map_err(|e| err(&cfg_path, format!("{}: {e}", $k)))?
        };
    }
    let model_config = stored_model_config(&de("model_config")?).map_err(|e| err(&cfg_path, e))?;
    let wpath = dir.join(WEIGHTS_FILE);
    let weights = std::fs::read(&wpath).map_err(io_err(&wpath))?;
    let want: String = get!("weights_fnv1a64");
    if checksum(&weights) != want {
        return Err(err(
            &wpath,
            format!(
                "checksum {} differs from {want} in {CONFIG_FILE}: the weights are corrupt or \
                 belong to another model",
                checksum(&weights)
            ),
        ));
    }
    let mut model = model_config.init(device)?;
    let mut st = SafetensorsStore::from_bytes(Some(weights));
    let applied = model.load_from(&mut st).map_err(|e| {
        err(
            &wpath,
            format!("weights do not fit {}: {e}", model_config.name()),
        )
    })?;
    if !applied.errors.is_empty() || !applied.missing.is_empty() || !applied.unused.is_empty() {
        return Err(err(
            &wpath,
            format!(
                "weights do not fit {}: errors {:?}, missing {:?}, unused {:?}",
                model_config.name(),
                applied.errors,
                applied.missing,
                applied.unused
            ),
        ));
    }
    Ok(TrainedModel {
        data_config: get!("data_config"),
        train_config: get!("train_config"),
        standardizer: get!("standardizer"),
        split: get!("split"),
        train_ids: get!("train_ids"),
        dt: get!("dt"),
        base: get!("base"),
        history: get!("history"),
        best_epoch: get!("best_epoch"),
        stop: get!("stop"),
        train_seconds: get!("train_seconds"),
        steps_trained: 0,
        params: get!("params"),
        model_config,
        model,
        device: device.clone(),
        host: OnceLock::new(),
    })
}

/// A stored model configuration; fields added to [`ModelConfig`] since the file was written
/// take their defaults (burn's `Config` derive does not apply `#[config(default)]` on
/// deserialisation).
fn stored_model_config(v: &serde_json::Value) -> std::result::Result<ModelConfig, String> {
    let Some(stored) = v.as_object() else {
        return Err("model_config: not an object".into());
    };
    let defaults = ModelConfig::new(
        crate::models::EncoderKind::Lstm,
        crate::models::HeadKind::Mlp,
    );
    let mut full = serde_json::to_value(defaults).map_err(|e| format!("model_config: {e}"))?;
    if let Some(obj) = full.as_object_mut() {
        for (k, x) in stored {
            obj.insert(k.clone(), x.clone());
        }
    }
    serde_json::from_value(full).map_err(|e| format!("model_config: {e}"))
}

/// A model file of the earlier `.vsm` container (burn record + JSON header; offsets inputs,
/// index split): loads for prediction; it has no training ids, so evaluating it on a dataset
/// asks for a retrained folder.
fn load_legacy(path: &Path, device: &Device) -> Result<TrainedModel> {
    let (h, blobs) = store::read(path)?;
    let err = |msg: String| Error::Checkpoint {
        path: path.to_path_buf(),
        msg,
    };
    if h["kind"] != "model" || blobs.len() != 1 {
        return Err(err("not a model file (a training checkpoint?)".into()));
    }
    macro_rules! get {
        ($k:expr) => {
            serde_json::from_value(h.get($k).cloned().unwrap_or_default())
                .map_err(|e| err(format!("{}: {e}", $k)))?
        };
    }
    let model_config = stored_model_config(&h["model_config"]).map_err(err)?;
    let model = load_model_bytes(model_config.init(device)?, &blobs[0], path)?;
    Ok(TrainedModel {
        data_config: get!("data_config"),
        train_config: get!("train_config"),
        standardizer: get!("standardizer"),
        split: get!("split"),
        train_ids: Vec::new(),
        dt: get!("dt"),
        base: None,
        history: get!("history"),
        best_epoch: get!("best_epoch"),
        stop: get!("stop"),
        train_seconds: get!("train_seconds"),
        steps_trained: 0,
        params: get!("params"),
        model_config,
        model,
        device: device.clone(),
        host: OnceLock::new(),
    })
}
