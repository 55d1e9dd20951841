//! A run's checkpoint ([`crate::store`]): the model, the optimizer state and the best model as
//! blobs, the configs and the run's counters in the header; a resume refuses a checkpoint of
//! another run by the first field that differs.

use burn::optim::ModuleOptimizer;
use burn::tensor::Bytes;
use serde_json::json;

use std::path::Path;

use super::saved::{load_model_bytes, record_bytes};
use super::{EpochStats, TrainConfig};
use crate::data::Prepared;
use crate::error::{Error, Result};
use crate::models::{ModelConfig, Predictor};
use crate::store;

pub(super) struct State {
    pub(super) epoch: usize,
    pub(super) steps: usize,
    pub(super) history: Vec<EpochStats>,
    pub(super) best_val: f64,
    pub(super) best_epoch: usize,
    pub(super) bad_epochs: usize,
    pub(super) seconds: f64,
    pub(super) best: Vec<u8>,
}

fn header(
    kind: &str,
    model: &ModelConfig,
    prep_fp: &serde_json::Value,
    train: &TrainConfig,
    st: &State,
) -> serde_json::Value {
    json!({
        "kind": kind,
        "model_config": model,
        "data": prep_fp,
        "train_config": train.fingerprint(),
        "epoch": st.epoch,
        "steps": st.steps,
        "history": st.history,
        "best_val": st.best_val,
        "best_epoch": st.best_epoch,
        "bad_epochs": st.bad_epochs,
        "seconds": st.seconds,
    })
}

pub(super) fn data_fingerprint(p: &Prepared) -> serde_json::Value {
    json!({
        "config": p.config,
        "split": p.split,
        "standardizer": p.standardizer,
        "n_train": p.train.len(),
        "dt": p.dt,
    })
}

fn first_diff(a: &serde_json::Value, b: &serde_json::Value, path: &str) -> Option<String> {
    match (a, b) {
        (serde_json::Value::Object(x), serde_json::Value::Object(y)) => {
            for (k, v) in x {
                let sub = format!("{path}.{k}");
                match y.get(k) {
                    Some(w) => {
                        if let Some(d) = first_diff(v, w, &sub) {
                            return Some(d);
                        }
                    }
                    None => return Some(format!("{sub} missing")),
                }
            }
            y.keys()
                .find(|k| !x.contains_key(*k))
                .map(|k| format!("{path}.{k} unexpected"))
        }
        _ if a == b => None,
        _ => Some(format!("{path}: checkpoint has {b}, run has {a}")),
    }
}

impl State {
    /// A run before its first epoch.
    pub(super) fn new() -> Self {
        Self {
            epoch: 0,
            steps: 0,
            history: Vec::new(),
            best_val: f64::INFINITY,
            best_epoch: 0,
            bad_epochs: 0,
            seconds: 0.0,
            best: Vec::new(),
        }
    }
}

/// Restores the run at `path`: its model, optimizer state and counters. The run is this one
/// (model config, data preparation and training fingerprint) or it is refused with the first
/// field that differs.
pub(super) fn resume(
    path: &Path,
    model: Predictor,
    optim: ModuleOptimizer,
    model_cfg: &ModelConfig,
    prep_fp: &serde_json::Value,
    cfg: &TrainConfig,
) -> Result<(Predictor, ModuleOptimizer, State)> {
    let (h, blobs) = store::read(path)?;
    let err = |msg: String| Error::Checkpoint {
        path: path.to_path_buf(),
        msg,
    };
    if h["kind"] != "checkpoint" || blobs.len() != 3 {
        return Err(err("not a training checkpoint".into()));
    }
    let want = json!({
        "model_config": model_cfg,
        "data": prep_fp,
        "train_config": cfg.fingerprint(),
    });
    let got = json!({
        "model_config": h["model_config"],
        "data": h["data"],
        "train_config": h["train_config"],
    });
    if let Some(d) = first_diff(&want, &got, "") {
        return Err(err(format!("written for another run ({d})")));
    }
    let model = load_model_bytes(model, &blobs[0], path)?;
    let optim = optim
        .from_bytes(Bytes::from_bytes_vec(blobs[1].clone()))
        .map_err(|e| err(format!("optimizer state unreadable: {e}")))?;
    let num = |k: &str| {
        h[k].as_f64()
            .ok_or_else(|| err(format!("header field {k}")))
    };
    let state = State {
        epoch: num("epoch")? as usize,
        steps: num("steps")? as usize,
        best_val: num("best_val")?,
        best_epoch: num("best_epoch")? as usize,
        bad_epochs: num("bad_epochs")? as usize,
        seconds: num("seconds")?,
        history: serde_json::from_value(h["history"].clone())
            .map_err(|e| err(format!("history: {e}")))?,
        best: blobs[2].clone(),
    };
    Ok((model, optim, state))
}

/// Writes the run's checkpoint to `path` atomically: the current model, the optimizer state
/// and the best model, with the configs and counters.
pub(super) fn write(
    path: &Path,
    model: &Predictor,
    optim: &ModuleOptimizer,
    model_cfg: &ModelConfig,
    prep_fp: &serde_json::Value,
    cfg: &TrainConfig,
    state: &State,
) -> Result<()> {
    let cur = record_bytes(model)?;
    let opt = optim.into_bytes().map_err(|e| Error::Checkpoint {
        path: path.to_path_buf(),
        msg: format!("cannot serialise optimizer: {e}"),
    })?;
    let h = header("checkpoint", model_cfg, prep_fp, cfg, state);
    store::write(path, &h, &[&cur, &opt, &state.best])
}
