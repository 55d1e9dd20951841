//! A trained model folder end to end: train (resuming from the folder's checkpoint), save the
//! model ([`crate::train::save_model`]), evaluate it on the test split beside the baselines,
//! and write `history.json`, `eval.json` and the figures; what `vservo learn train` calls.
//!
//! Folder layout: `model.safetensors`, `model.json`, `checkpoint.ckpt` (resume state),
//! `history.json` (per-epoch statistics), `eval.json` ([`crate::eval::ModelEval`]),
//! `curves.png` (training curves) and `prediction.png` (predicted vs true position on a test
//! trajectory, when the evaluation has one).

use std::ops::ControlFlow;
use std::path::Path;

use burn::tensor::Device;

use crate::baselines::fit_baselines;
use crate::data::{DataConfig, Dataset, prepare};
use crate::error::Result;
use crate::eval::{ModelEval, evaluate_baseline, evaluate_model};
use crate::models::ModelConfig;
use crate::train::{Progress, TrainConfig, TrainedModel, save_model, train};

/// Trains `model` on `ds` into `dir` (module doc). `train.checkpoint` is set to
/// `dir/checkpoint.ckpt`; the model's window, horizon and input width come from `data`.
pub fn train_folder(
    ds: &Dataset,
    data: &DataConfig,
    model: &ModelConfig,
    train_cfg: &TrainConfig,
    dir: &Path,
    device: &Device,
    hook: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
) -> Result<(TrainedModel, ModelEval)> {
    let prep = prepare(ds, data)?;
    let mcfg = model.for_data(data);
    let mut tcfg = train_cfg.clone();
    tcfg.checkpoint = Some(dir.join("checkpoint.ckpt"));
    let tm = train(&prep, &mcfg, &tcfg, device, hook)?;
    save_model(&tm, dir)?;
    let ids = |i: usize| ds.trajectories.get(i).map_or(-1, |t| t.id);
    let report = evaluate_model(&tm, &prep, &ids, device)?;
    let baselines = fit_baselines(&prep.train, &prep.val, prep.dt)?
        .iter()
        .map(|b| evaluate_baseline(b, &prep, &ids))
        .collect();
    let ev = ModelEval {
        model: report,
        baselines,
    };
    vservo_io::write_atomic(
        &dir.join("history.json"),
        serde_json::to_string_pretty(&tm.history)?.as_bytes(),
    )?;
    vservo_io::write_atomic(
        &dir.join("eval.json"),
        serde_json::to_string_pretty(&ev)?.as_bytes(),
    )?;
    let name = &ev.model.name;
    crate::figures::training_curves(
        &dir.join("curves.png"),
        &format!("{name}: training curves"),
        &[(name.clone(), tm.history.clone())],
    )?;
    crate::figures::prediction_plot(&dir.join("prediction.png"), &ev.model)?;
    Ok((tm, ev))
}
