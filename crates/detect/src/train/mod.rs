//! DETR training (Carion et al. 2020, §3.1 and §4): Hungarian set loss with auxiliary
//! decoding losses, AdamW with a backbone parameter group, global-norm gradient clipping,
//! flip and scale augmentation, seeded, with atomic checkpoints, resume and fine-tuning.
//!
//! Per image, predictions are matched to the ground truth by [`crate::matcher`] (cost
//! `1·(−p̂[c]) + 5·‖b − b̂‖₁ + 2·(−GIoU)`, exact assignment by [`crate::lsap`]). Losses, for the
//! last decoder layer and (with `aux_loss`) every earlier one, summed:
//! - classification: cross-entropy over all queries, unmatched ones labelled "no object",
//!   class weights 1 and `eos_coef` (0.1) for no-object, PyTorch's weighted mean
//!   `Σ wᵢ·(−log p̂ᵢ[yᵢ]) / Σ wᵢ`;
//! - boxes: `Σ ‖b − b̂‖₁ / N` and `Σ (1 − GIoU(b, b̂)) / N` over matched pairs, `N` the number
//!   of ground-truth boxes in the batch (at least 1); weighted 5 and 2.
//!
//! Optimiser: AdamW (lr 1e-4, backbone 1e-5, weight decay 1e-4); gradients clipped by their
//! global L2 norm over all parameters, `g ← g·min(1, c/‖g‖)`, `c = 0.1` (burn's own clipping
//! is per tensor). Augmentation: horizontal flip with probability ½, the short side drawn from
//! `scales` (long side bounded by `max_size`), or with `crop` a random window of the native
//! image resized to a fixed input ([`crate::crop`]: the objects at up to native resolution).
//! Boxes are normalised by the image size, so a resize leaves the targets unchanged.
//!
//! Training from scratch converges slowly in DETR (its set loss trains a few matched queries per
//! image), so three training-only aids can be turned on; all are off by default (DETR as
//! published) and none changes the saved model: `dense_aux`, a one-stage head on the encoder
//! tokens with its own loss ([`crate::dense`]); `query_groups` (Group DETR, Chen et al.
//! 2023): `G − 1` extra groups of learned queries, decoded on the same memory without seeing
//! each other, each matched one-to-one and its set loss added, so each box trains `G` queries;
//! and `dn_groups` (DN-DETR, Li et al. 2022): noised copies of the ground truth as extra
//! queries, each trained to reconstruct its object without matching ([`crate::denoise`]).
//!
//! From scratch, the backbone's batch-norm trains with batch statistics by default
//! (`batch_statistics`, [`crate::model::backbone`]): without pretrained statistics a
//! frozen-batch-norm ResNet is an unnormalised one, which learns far more slowly.
//!
//! Data parallelism (`replicas`, off by default): burn-flex's kernels leave the second core
//! idle much of a DETR step (one replica on 2 threads runs as fast as on 1), so each batch can
//! be split over `R` threads, each with a single-threaded rayon pool and its own autodiff graph
//! (the model forked per step), by DETR's multi-GPU rule: each replica divides its box terms by
//! the batch's boxes per replica, `N / R`, and the replicas' gradients are averaged; batch-norm
//! statistics are per replica, as in DETR's distributed training without synchronised
//! batch-norm. The augmentation is drawn for the whole batch first, so it does not depend on
//! `R`.
//!
//! Checkpoints (every epoch, in `OUT/checkpoint/`): a whole Hugging Face DETR folder
//! (`model.safetensors`, `config.json`, `preprocessor_config.json`, so `--weights
//! OUT/checkpoint` evaluates or detects with the last epoch), `optimizer.bin` (burn's optimizer record) and `state.json` (epoch, history, config
//! fingerprint), each written atomically, `state.json` last. Rerunning the same command
//! resumes, and with more `epochs` it extends the run; a checkpoint of another configuration
//! (any other setting) is refused. A resumed run gives its parameters their saved ids (the
//! optimizer state is keyed by them) and continues exactly as an uninterrupted one.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use burn::module::{Module, Param, ParamId};
use burn::nn::LinearConfig;
use burn::optim::{AdamWConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Bytes, Device, Tensor, TensorData};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::crop::{CropConfig, crop_rgb, crop_targets, draw_window};
use crate::dense::{DenseImage, DenseWeights, dense_loss};
use crate::error::{Error, Result};
use crate::extras::Extras;
use crate::infer::read_rgb;
use crate::loss::{SetCriterion, set_loss};
use crate::matcher::MatcherConfig;
use crate::model::{BackboneConfig, BackboneLayout, BlockKind, DetrConfig, DetrModel, PixelMask};
use crate::preprocess::{Processed, ProcessorConfig, SizeRule, pad_batch, preprocess};
use crate::source::{ImageSource, LabelledImage, Prefetch};
use crate::voc::VocSplit;

mod batches;
mod curves;
mod step;

pub use batches::TrainData;
use batches::*;
pub(crate) use batches::{Sample, load_samples};
pub use curves::{History, HistorySummary, history_figure, plot_history};
use step::*;

/// The model to train from scratch (ignored with `--from`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelSpec {
    /// `basic` or `bottleneck`.
    pub block: BlockKind,
    /// Stem channels.
    pub embedding_size: usize,
    /// Channels per stage.
    pub hidden_sizes: Vec<usize>,
    /// Blocks per stage.
    pub depths: Vec<usize>,
    /// Transformer width.
    pub d_model: usize,
    /// Encoder layers.
    pub encoder_layers: usize,
    /// Decoder layers.
    pub decoder_layers: usize,
    /// Attention heads.
    pub heads: usize,
    /// FFN width.
    pub ffn_dim: usize,
    /// Object queries.
    pub num_queries: usize,
    /// Transformer dropout.
    pub dropout: f64,
}

impl Default for ModelSpec {
    fn default() -> Self {
        // The servo detector: a narrow ResNet-18, d_model 128, 3 + 3 layers, 25 queries.
        Self {
            block: BlockKind::Basic,
            embedding_size: 32,
            hidden_sizes: vec![32, 64, 128, 256],
            depths: vec![2, 2, 2, 2],
            d_model: 128,
            encoder_layers: 3,
            decoder_layers: 3,
            heads: 8,
            ffn_dim: 512,
            num_queries: 25,
            dropout: 0.1,
        }
    }
}

/// Training settings (`detr.toml`); every field has a working default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Epochs.
    pub epochs: usize,
    /// Images per batch.
    pub batch_size: usize,
    /// Learning rate of the transformer and heads.
    pub lr: f64,
    /// Learning rate of the backbone.
    pub lr_backbone: f64,
    /// AdamW weight decay.
    pub weight_decay: f64,
    /// Divide both learning rates by 10 from this epoch on (DETR's `lr_drop`); 0 = never.
    /// Ignored when `cosine` is on.
    pub lr_drop: usize,
    /// Linear warm-up: both learning rates rise from 0 to their value over the first this
    /// many optimiser steps (0 = off).
    pub warmup_steps: usize,
    /// Cosine schedule instead of the step drop: after the warm-up, the factor on both
    /// learning rates falls as `f + (1 − f)·½(1 + cos πx)`, `x` the fraction of the run's
    /// optimiser steps done, `f` = `min_lr_factor`.
    pub cosine: bool,
    /// Final factor of the cosine schedule (default 0.01).
    pub min_lr_factor: f64,
    /// Global gradient-norm bound.
    pub clip_max_norm: f64,
    /// Weight of the no-object class in the cross-entropy.
    pub eos_coef: f64,
    /// Loss weights: cross-entropy, L1, GIoU.
    pub loss_ce: f64,
    /// L1 box loss weight.
    pub loss_bbox: f64,
    /// GIoU loss weight.
    pub loss_giou: f64,
    /// Matching cost weights.
    pub matcher: MatcherConfig,
    /// Auxiliary losses on every decoder layer.
    pub aux_loss: bool,
    /// Weight of the training-only dense head on the encoder tokens ([`crate::dense`]);
    /// 0 = off (DETR as published).
    pub dense_aux: f64,
    /// The dense head predicts absolute box centres (as DETR's head) rather than offsets
    /// from its cell ([`crate::dense`]).
    pub dense_absolute: bool,
    /// Query groups during training (Group DETR, Chen et al., ICCV 2023): groups 2… are
    /// training-only copies of the queries, each matched one-to-one on its own and decoded
    /// without seeing the others, so every ground-truth box trains several queries per step;
    /// the saved detector keeps group 1 alone. 1 = off.
    pub query_groups: usize,
    /// Groups of denoising queries during training (DN-DETR, Li et al., CVPR 2022;
    /// [`crate::denoise`]): noised copies of the ground truth decoded by the detector's decoder,
    /// each reconstructing its own object without matching. Training-only; 0 = off.
    pub dn_groups: usize,
    /// Box noise scale λ of the denoising queries (DN-DETR: 0.4).
    pub dn_box_noise: f64,
    /// Label flip probability of the denoising queries (DN-DETR: 0.2).
    pub dn_label_noise: f64,
    /// From scratch, start the queries as anchor points on a grid and the decoder's
    /// cross-attention as looking near them ([`crate::anchor`]); ignored with `--from`.
    pub anchor_queries: bool,
    /// Backbone batch-norm trained with batch statistics ([`crate::model::backbone`]); unset:
    /// on from scratch (no pretrained statistics exist), off with `--from` (DETR's frozen
    /// batch-norm, which keeps the pretrained statistics).
    pub batch_statistics: Option<bool>,
    /// Random crops of the native images ([`crate::crop`]) instead of whole images resized to
    /// `scales`: every batch is `crop.size`, the objects at `crop.scale` of their native size.
    /// Unset: off.
    pub crop: Option<CropConfig>,
    /// Horizontal-flip probability.
    pub hflip: f64,
    /// Short sides to draw from (scale augmentation), px.
    pub scales: Vec<usize>,
    /// Bound on the long side, px.
    pub max_size: usize,
    /// Short side at inference (written to `preprocessor_config.json`), px.
    pub test_size: usize,
    /// Seed of shuffling, augmentation, dropout and initialisation.
    pub seed: u64,
    /// Split to train on.
    pub split: String,
    /// Stop after this many images per epoch (0 = all): for quick runs.
    pub max_images: usize,
    /// Precise batch-norm: before the model is saved, the backbone's running statistics are
    /// re-estimated as the plain average of their batch statistics over the first this many
    /// training images at `test_size`, unflipped, `batch_size` at a time (the running averages
    /// lag a backbone that learns fast; the checkpoint keeps them, so a resumed run goes on
    /// from there). 0 = off; ignored when batch statistics are off.
    pub precise_bn: usize,
    /// Data-parallel replicas: each step's batch is split over this many threads, each with
    /// its own single-threaded pool and autodiff graph, and their gradients are averaged
    /// (DETR's multi-GPU rule: box terms divided by the batch's boxes per replica). Batch-norm
    /// statistics are then per replica, as in DETR's distributed training without synchronised
    /// batch-norm. 1 = the whole batch on the global rayon pool. burn-flex's kernels keep a
    /// second core idle much of a DETR training step, so on 2 cores 2 replicas make an epoch
    /// about 1.4× faster (the README's detection results).
    pub replicas: usize,
    /// Validation after every epoch (mAP logged in the history); unset: none.
    pub val: Option<ValConfig>,
    /// The model (from scratch).
    pub model: ModelSpec,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            epochs: 50,
            batch_size: 4,
            lr: 1e-4,
            lr_backbone: 1e-5,
            weight_decay: 1e-4,
            lr_drop: 0,
            warmup_steps: 0,
            cosine: false,
            min_lr_factor: 0.01,
            clip_max_norm: 0.1,
            eos_coef: 0.1,
            loss_ce: 1.0,
            loss_bbox: 5.0,
            loss_giou: 2.0,
            matcher: MatcherConfig::default(),
            aux_loss: true,
            dense_aux: 0.0,
            dense_absolute: false,
            query_groups: 1,
            dn_groups: 0,
            dn_box_noise: 0.4,
            dn_label_noise: 0.2,
            batch_statistics: None,
            anchor_queries: false,
            crop: None,
            hflip: 0.5,
            scales: vec![208, 224, 240, 256, 272],
            max_size: 427,
            test_size: 240,
            seed: 0,
            split: "train".into(),
            max_images: 0,
            precise_bn: 0,
            replicas: 1,
            val: None,
            model: ModelSpec::default(),
        }
    }
}

impl TrainConfig {
    /// The set criterion's weights and matcher.
    pub(crate) fn criterion(&self) -> SetCriterion<'_> {
        SetCriterion {
            matcher: &self.matcher,
            eos_coef: self.eos_coef,
            loss_ce: self.loss_ce,
            loss_bbox: self.loss_bbox,
            loss_giou: self.loss_giou,
        }
    }

    /// Read a TOML file (missing fields take their defaults).
    pub fn from_toml_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(Error::io(path))?;
        let cfg: Self = toml::from_str(&text).map_err(|e| Error::Parse {
            path: path.to_path_buf(),
            line: 0,
            msg: e.to_string(),
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Check ranges.
    pub fn validate(&self) -> Result<()> {
        let bad = |what: &str, value: String, expected: &str| {
            Err(Error::Invalid {
                what: what.into(),
                value,
                expected: expected.into(),
            })
        };
        if self.replicas == 0 || !self.batch_size.is_multiple_of(self.replicas) {
            return bad(
                "replicas",
                format!("{} with batch_size {}", self.replicas, self.batch_size),
                "positive and dividing batch_size",
            );
        }
        if self.epochs == 0 || self.batch_size == 0 || self.query_groups == 0 {
            return bad(
                "epochs/batch_size/query_groups",
                format!("{}/{}/{}", self.epochs, self.batch_size, self.query_groups),
                "positive",
            );
        }
        for (n, v) in [
            ("lr", self.lr),
            ("lr_backbone", self.lr_backbone),
            ("weight_decay", self.weight_decay),
            ("clip_max_norm", self.clip_max_norm),
            ("dense_aux", self.dense_aux),
            ("min_lr_factor", self.min_lr_factor),
            ("dn_box_noise", self.dn_box_noise),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(n, v.to_string(), "finite and ≥ 0");
            }
        }
        if !(0.0..=1.0).contains(&self.hflip)
            || !(0.0..=1.0).contains(&self.eos_coef)
            || !(0.0..=1.0).contains(&self.dn_label_noise)
        {
            return bad(
                "hflip/eos_coef/dn_label_noise",
                format!("{}/{}/{}", self.hflip, self.eos_coef, self.dn_label_noise),
                "in [0, 1]",
            );
        }
        if self.scales.is_empty() || self.scales.contains(&0) || self.test_size == 0 {
            return bad(
                "scales/test_size",
                format!("{:?}/{}", self.scales, self.test_size),
                "positive sizes",
            );
        }
        if let Some(c) = &self.crop {
            c.validate()?;
        }
        let m = &self.model;
        if self.anchor_queries && (m.heads == 0 || m.d_model / m.heads < 16) {
            return bad(
                "anchor_queries",
                format!("d_model {} with {} heads", m.d_model, m.heads),
                "d_model / heads ≥ 16 (each head reads 16 position channels)",
            );
        }
        self.matcher.validate()
    }

    /// The factor on both learning rates at optimiser step `step` (from 0) of epoch `epoch`,
    /// in a run of `total` steps: the warm-up ramp times the step drop or the cosine.
    #[must_use]
    pub fn lr_factor(&self, epoch: usize, step: usize, total: usize) -> f64 {
        let warm = if step < self.warmup_steps {
            (step + 1) as f64 / self.warmup_steps as f64
        } else {
            1.0
        };
        let decay = if self.cosine {
            let x = step as f64 / total.max(1) as f64;
            let f = self.min_lr_factor;
            f + (1.0 - f) * 0.5 * (1.0 + (std::f64::consts::PI * x.min(1.0)).cos())
        } else if self.lr_drop > 0 && epoch >= self.lr_drop {
            0.1
        } else {
            1.0
        };
        warm * decay
    }

    /// The inference pre-processing these settings imply.
    #[must_use]
    pub fn processor(&self) -> ProcessorConfig {
        ProcessorConfig {
            size: SizeRule::ShortestLongest {
                shortest_edge: self.test_size,
                longest_edge: self.max_size,
            },
            ..ProcessorConfig::default()
        }
    }

    /// The DETR shape of [`Self::model`] for these classes.
    #[must_use]
    pub fn detr_config_for(&self, classes: &[String]) -> DetrConfig {
        let m = &self.model;
        DetrConfig {
            backbone: BackboneConfig {
                block: m.block,
                embedding_size: m.embedding_size,
                hidden_sizes: m.hidden_sizes.clone(),
                depths: m.depths.clone(),
                downsample_in_first_stage: false,
                downsample_in_bottleneck: false,
                layout: BackboneLayout::Hf,
            },
            d_model: m.d_model,
            encoder_layers: m.encoder_layers,
            decoder_layers: m.decoder_layers,
            encoder_attention_heads: m.heads,
            decoder_attention_heads: m.heads,
            encoder_ffn_dim: m.ffn_dim,
            decoder_ffn_dim: m.ffn_dim,
            num_queries: m.num_queries,
            num_labels: classes.len(),
            dropout: m.dropout,
            id2label: classes.to_vec(),
            auxiliary_loss: false,
        }
    }
}

/// Statistics of one epoch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochStats {
    /// Epoch index (0-based).
    pub epoch: usize,
    /// Mean total loss.
    pub loss: f64,
    /// Mean cross-entropy of the last layer.
    pub loss_ce: f64,
    /// Mean L1 of the last layer.
    pub loss_bbox: f64,
    /// Mean GIoU loss of the last layer.
    pub loss_giou: f64,
    /// Seconds of this epoch.
    pub seconds: f64,
    /// mAP@0.5 (VOC07 11-point) of the epoch's model on [`TrainConfig::val`], when set.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub val_map: Option<f64>,
}

/// A validation set evaluated after every epoch (`[val]` of a training TOML): a VOC folder of
/// its own, e.g. another seed of `vservo sim dataset`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ValConfig {
    /// The VOC folder.
    pub data: PathBuf,
    /// Its image set (`ImageSets/Main/<split>.txt`).
    #[serde(default = "default_val_split")]
    pub split: String,
}

fn default_val_split() -> String {
    "val".into()
}

/// What the training loop reports to its hook.
#[derive(Debug, Clone)]
pub enum Progress {
    /// Resumed from a checkpoint after `epochs_done` epochs.
    Resumed {
        /// Completed epochs.
        epochs_done: usize,
    },
    /// A batch finished.
    Batch {
        /// Epoch.
        epoch: usize,
        /// Images done in this epoch.
        images: usize,
        /// Images per epoch.
        total: usize,
        /// This batch's loss.
        loss: f64,
    },
    /// An epoch finished (checkpoint written).
    Epoch(EpochStats),
}

/// The outcome of [`train`].
#[derive(Debug, Clone)]
pub struct TrainReport {
    /// Per-epoch statistics, including resumed ones.
    pub history: Vec<EpochStats>,
    /// The folder the final model was written to.
    pub out: PathBuf,
    /// Training seconds, including resumed epochs.
    pub seconds: f64,
}

/// [`TrainConfig::precise_bn`]: batch `i` (from 0) enters every backbone batch-norm's running
/// statistics with momentum `1/(i + 1)`, so they end as the average over the batches.
fn precise_batch_norm(
    mut model: DetrModel,
    samples: &[&Sample],
    cfg: &TrainConfig,
    device: &Device,
) -> Result<DetrModel> {
    let proc = cfg.processor();
    let n = cfg.precise_bn.min(samples.len());
    for (i, chunk) in samples[..n].chunks(cfg.batch_size.max(1)).enumerate() {
        model.backbone = model.backbone.with_stats_momentum(1.0 / (i as f64 + 1.0));
        let processed = chunk
            .iter()
            .map(|s| preprocess(&s.rgb, s.width, s.height, &proc))
            .collect::<Result<Vec<_>>>()?;
        let batch = pad_batch(&processed);
        let x: Tensor<4> = Tensor::from_data(
            TensorData::new(
                batch.pixel_values,
                [batch.batch, 3, batch.height, batch.width],
            ),
            device,
        );
        drop(model.backbone.forward(x));
    }
    model.backbone = model.backbone.with_stats_momentum(0.1);
    Ok(model)
}

#[derive(Serialize, Deserialize)]
struct State {
    epoch: usize,
    history: Vec<EpochStats>,
    seconds: f64,
    fingerprint: serde_json::Value,
    classes: Vec<String>,
    /// Parameter ids of the detector then the training-only modules, in visiting order: the
    /// optimizer's state is keyed by them, so a resumed run gives its fresh modules these ids.
    #[serde(default)]
    param_ids: Vec<u64>,
}

fn param_ids(model: &DetrModel, extras: &Extras) -> Vec<u64> {
    let ids = vservo_train::param_ids(model);
    ids.iter()
        .chain(&vservo_train::param_ids(extras))
        .map(|id| id.val())
        .collect()
}

/// One single-threaded rayon pool per replica (none for one replica: it runs on the global
/// pool).
pub(crate) fn replica_pools(replicas: usize) -> Result<Vec<rayon::ThreadPool>> {
    vservo_train::replica_pools(replicas, "detr").map_err(|e| Error::Invalid {
        what: "replicas".into(),
        value: replicas.to_string(),
        expected: format!("a thread pool per replica ({e})"),
    })
}

/// mAP@0.5 (VOC07) of the current weights on the validation set, with the saved processor
/// (`None` when the set has no ground truth).
fn validate(
    v: &ValConfig,
    dcfg: &DetrConfig,
    model: &DetrModel,
    cfg: &TrainConfig,
    device: &Device,
) -> Result<Option<f64>> {
    let detr = crate::Detr::from_parts(dcfg.clone(), model.valid(), cfg.processor(), device);
    let ev = crate::voc::evaluate_voc(
        &v.data,
        &v.split,
        &crate::voc::DetectionSource::Detector(&detr),
        &crate::eval::EvalConfig::default(),
        None,
        &mut |_, _| {},
    )?;
    Ok(ev.report.map_07)
}

/// What a checkpoint must share with the run that resumes it: everything but the number of
/// epochs, so a finished run can be extended by asking for more.
fn fingerprint(cfg: &TrainConfig, data: &TrainData, from: Option<&Path>) -> serde_json::Value {
    // neither changes the epochs already trained: a finished run is extended, or its last
    // step redone, by rerunning it with a larger `epochs` or another `precise_bn`
    // nor does the validation set, which only measures
    let cfg = TrainConfig {
        epochs: 0,
        precise_bn: 0,
        val: None,
        ..cfg.clone()
    };
    serde_json::json!({"config": cfg, "data": data.fingerprint(), "from": from})
}

/// Whether a stored fingerprint names the run `fp` describes. The stored configuration is read
/// back through [`TrainConfig`] first, so an option added since the checkpoint was written
/// (absent from its file, hence at its default, the behaviour the checkpoint was trained with)
/// does not block the resume.
fn same_run(stored: &serde_json::Value, fp: &serde_json::Value) -> bool {
    if stored == fp {
        return true;
    }
    let mut s = stored.clone();
    let Some(c) = s.get("config").cloned() else {
        return false;
    };
    let Ok(cfg) = serde_json::from_value::<TrainConfig>(c) else {
        return false;
    };
    match serde_json::to_value(cfg) {
        Ok(v) => {
            s["config"] = v;
            s == *fp
        }
        Err(_) => false,
    }
}

/// The model a run starts from: `from`'s (a fresh class head when the data has classes it
/// lacks), or a fresh one for `classes`; the backbone's batch-norm mode set.
pub(crate) fn initial_model(
    from: Option<&Path>,
    classes: &[String],
    cfg: &TrainConfig,
    ad: &Device,
) -> Result<(DetrConfig, DetrModel, bool)> {
    let (mut dcfg, mut model) = match from {
        Some(dir) => {
            let l = crate::hf::load_folder(dir, ad)?;
            (l.config, l.model)
        }
        None => {
            let d = cfg.detr_config_for(classes);
            let m = d.init(ad)?;
            (d, m)
        }
    };
    if dcfg.id2label != classes {
        // fine-tuning on other classes: a fresh class head
        let missing = classes.iter().any(|c| !dcfg.id2label.contains(c));
        if from.is_none() || missing {
            dcfg.id2label = classes.to_vec();
            dcfg.num_labels = classes.len();
            model.class_labels_classifier =
                LinearConfig::new(dcfg.d_model, classes.len() + 1).init(ad);
        }
    }
    let batch_statistics = cfg.batch_statistics.unwrap_or(from.is_none());
    model.backbone = model.backbone.with_batch_statistics(batch_statistics);
    Ok((dcfg, model, batch_statistics))
}

/// A run's mutable parts: the detector, the training-only modules, the optimizer and the
/// checkpointed state.
pub(crate) struct Run {
    dcfg: DetrConfig,
    pub(crate) model: DetrModel,
    extras: Extras,
    optim: ModuleOptimizer,
    state: State,
    ck: PathBuf,
}

impl Run {
    fn has_extras(&self) -> bool {
        self.extras.dense.is_some() || self.extras.groups.is_some() || self.extras.dn.is_some()
    }

    /// A fresh run (anchor queries placed), then, when `ck/state.json` exists, the checkpoint
    /// loaded over it: refused if written for another configuration.
    pub(crate) fn start(
        dcfg: DetrConfig,
        mut model: DetrModel,
        fingerprint: serde_json::Value,
        from: Option<&Path>,
        ck: PathBuf,
        cfg: &TrainConfig,
        ad: &Device,
    ) -> Result<(Self, bool)> {
        let classes = dcfg.id2label.clone();
        let mut extras = Extras::new(
            cfg.dense_aux > 0.0,
            cfg.query_groups,
            cfg.dn_groups > 0,
            dcfg.d_model,
            dcfg.num_queries,
            classes.len(),
            ad,
        );
        if cfg.anchor_queries && from.is_none() {
            model = crate::anchor::init_anchors(model, dcfg.decoder_attention_heads, ad);
            if let Some(g) = extras.groups.as_mut() {
                let [n, d] = g.dims();
                let q = dcfg.num_queries;
                *g = Param::from_tensor(crate::anchor::anchor_groups(n / q, q, d, ad));
            }
        }
        let state = State {
            epoch: 0,
            history: Vec::new(),
            seconds: 0.0,
            fingerprint,
            classes,
            param_ids: param_ids(&model, &extras),
        };
        let mut run = Self {
            dcfg,
            model,
            extras,
            optim: AdamWConfig::new()
                .with_weight_decay(cfg.weight_decay as f32)
                .init(),
            state,
            ck,
        };
        let resumed = run.ck.join("state.json").exists();
        if resumed {
            run.resume(ad)?;
        }
        Ok((run, resumed))
    }

    fn resume(&mut self, ad: &Device) -> Result<()> {
        let spath = self.ck.join("state.json");
        let text = std::fs::read_to_string(&spath).map_err(Error::io(&spath))?;
        let st: State = serde_json::from_str(&text).map_err(|e| Error::Checkpoint {
            path: spath.clone(),
            msg: e.to_string(),
        })?;
        if !same_run(&st.fingerprint, &self.state.fingerprint) {
            return Err(Error::Checkpoint {
                path: spath,
                msg: "written for another configuration, data or --from (delete the checkpoint folder to start over)".into(),
            });
        }
        // The optimizer state is keyed by these ids: without them a resume would silently
        // restart Adam, so a state that does not name one per parameter is refused.
        if st.param_ids.len() != self.state.param_ids.len() {
            return Err(Error::Checkpoint {
                path: spath,
                msg: format!(
                    "holds {} parameter ids for {} parameters (delete the checkpoint folder to start over)",
                    st.param_ids.len(),
                    self.state.param_ids.len()
                ),
            });
        }
        let mut ids = vservo_train::SetIds(st.param_ids.iter());
        self.model = self.model.clone().map(&mut ids);
        self.extras = self.extras.clone().map(&mut ids);
        let layout = self.dcfg.backbone.layout;
        crate::hf::load_weights(
            &mut self.model,
            layout,
            &self.ck.join("model.safetensors"),
            ad,
        )?;
        if self.has_extras() {
            crate::extras::load_extras(&mut self.extras, &self.ck.join("extras.safetensors"), ad)?;
        }
        let opath = self.ck.join("optimizer.bin");
        let bytes = std::fs::read(&opath).map_err(Error::io(&opath))?;
        self.optim = std::mem::replace(&mut self.optim, AdamWConfig::new().init())
            .from_bytes(Bytes::from_bytes_vec(bytes))
            .map_err(|e| Error::Checkpoint {
                path: opath,
                msg: format!("optimizer state unreadable: {e}"),
            })?;
        self.state = st;
        Ok(())
    }

    /// One optimiser step on `batch`; returns the run and the loss and its parts (the run by
    /// value, so that the optimiser updates parameters no one else holds, in place).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn step(
        self,
        batch: &[&Sample],
        lr_factor: f64,
        bb_ids: &[ParamId],
        cfg: &TrainConfig,
        rng: &mut ChaCha8Rng,
        pools: &[rayon::ThreadPool],
        ad: &Device,
    ) -> Result<(Self, f64, [f64; 3])> {
        let StepGrads {
            loss,
            parts,
            mut g_bb,
            mut g_extra,
            mut g_rest,
        } = step_grads(
            &self.model,
            &self.extras,
            bb_ids,
            batch,
            cfg,
            rng,
            pools,
            ad,
        )?;
        if !loss.is_finite() {
            return Ok((self, loss, parts));
        }
        // clip by one global norm over the detector and the training-only modules
        let norm = vservo_train::grad_norm(&self.model, &[&g_bb, &g_rest])
            .hypot(vservo_train::grad_norm(&self.extras, &[&g_extra]));
        if cfg.clip_max_norm > 0.0 && norm > cfg.clip_max_norm {
            let factor = (cfg.clip_max_norm / (norm + 1e-6)) as f32;
            for g in [&mut g_bb, &mut g_rest] {
                vservo_train::scale(&self.model, g, factor);
            }
            vservo_train::scale(&self.extras, &mut g_extra, factor);
        }
        let has_extras = self.has_extras();
        let Self {
            dcfg,
            mut model,
            mut extras,
            mut optim,
            state,
            ck,
        } = self;
        model = optim.step(cfg.lr * lr_factor, model, g_rest);
        if has_extras {
            extras = optim.step(cfg.lr * lr_factor, extras, g_extra);
        }
        if cfg.lr_backbone > 0.0 {
            model = optim.step(cfg.lr_backbone * lr_factor, model, g_bb);
        }
        let run = Self {
            dcfg,
            model,
            extras,
            optim,
            state,
            ck,
        };
        Ok((run, loss, parts))
    }

    /// Writes the checkpoint: the weights as a whole DETR folder (so any checkpoint also loads
    /// as a detector), the training-only modules, the optimizer, then the state, which names
    /// the epoch, last.
    fn checkpoint(&self, cfg: &TrainConfig) -> Result<()> {
        let ck = &self.ck;
        std::fs::create_dir_all(ck).map_err(Error::io(ck))?;
        crate::hf::save_folder(ck, &self.dcfg, &self.model.valid(), &cfg.processor())?;
        if self.has_extras() {
            crate::extras::save_extras(&self.extras, &ck.join("extras.safetensors"))?;
        }
        let opath = ck.join("optimizer.bin");
        let ob = self.optim.into_bytes().map_err(|e| Error::Checkpoint {
            path: opath.clone(),
            msg: e.to_string(),
        })?;
        vservo_io::write_atomic(&opath, &ob)?;
        let text = serde_json::to_string(&self.state).unwrap_or_default();
        Ok(vservo_io::write_atomic(
            &ck.join("state.json"),
            text.as_bytes(),
        )?)
    }
}

/// Train (or fine-tune, with `from`) a DETR on the VOC folder `data`; the final model goes to
/// `out` as a Hugging Face folder. The hook sees every batch and epoch; `Break` stops after
/// the current batch (a checkpoint of the last full epoch stays).
///
/// # Errors
/// As [`train_on`].
pub fn train(
    data: &Path,
    out: &Path,
    from: Option<&Path>,
    cfg: &TrainConfig,
    device: &Device,
    hook: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
) -> Result<TrainReport> {
    train_on(
        &TrainData::Voc(data.to_path_buf()),
        out,
        from,
        cfg,
        device,
        hook,
    )
}

/// Train (or fine-tune, with `from`) a DETR on `data`, a VOC folder or a stream; the final
/// model goes to `out` as a Hugging Face folder (module doc: checkpoints and resume). The hook
/// sees every batch and epoch; `Break` stops after the current batch (a checkpoint of the last
/// full epoch stays).
///
/// # Errors
/// A bad configuration or stream, unreadable data, a checkpoint of another run, a diverged
/// (non-finite) loss, write errors.
pub fn train_on(
    data: &TrainData,
    out: &Path,
    from: Option<&Path>,
    cfg: &TrainConfig,
    device: &Device,
    hook: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
) -> Result<TrainReport> {
    cfg.validate()?;
    let (classes, split) = data.open(cfg)?;
    let ad = device.clone().autodiff();
    ad.seed(cfg.seed);
    let (dcfg, model, batch_statistics) = initial_model(from, &classes, cfg, &ad)?;
    let images = Images::load(data, split.as_ref(), &dcfg.id2label, cfg)?;
    let fp = fingerprint(cfg, data, from);
    let (mut run, resumed) = Run::start(dcfg, model, fp, from, out.join("checkpoint"), cfg, &ad)?;
    if resumed {
        let _ = hook(&Progress::Resumed {
            epochs_done: run.state.epoch,
        });
    }
    let bb_ids = vservo_train::param_ids(&run.model.backbone);
    let pools = replica_pools(cfg.replicas)?;
    while run.state.epoch < cfg.epochs {
        let (r, stats) = train_epoch(run, &images, &bb_ids, cfg, &pools, &ad, device, hook)?;
        run = r;
        let Some(stats) = stats else {
            return Ok(TrainReport {
                history: run.state.history,
                out: out.to_path_buf(),
                seconds: run.state.seconds,
            });
        };
        run.state.seconds += stats.seconds;
        run.state.history.push(stats.clone());
        run.state.epoch += 1;
        run.checkpoint(cfg)?;
        draw_history(&run.state.history, out, &run.ck.join("history.png"))?;
        let _ = hook(&Progress::Epoch(stats));
    }
    if cfg.precise_bn > 0 && batch_statistics {
        let batch = images.for_statistics(cfg.precise_bn, cfg.epochs)?;
        run.model = precise_batch_norm(run.model, &batch.refs(), cfg, &ad)?;
    }
    crate::hf::save_folder(out, &run.dcfg, &run.model.valid(), &cfg.processor())?;
    let hist = serde_json::to_string_pretty(&run.state.history).unwrap_or_default();
    vservo_io::write_atomic(&out.join("history.json"), hist.as_bytes())?;
    draw_history(&run.state.history, out, &out.join("history.png"))?;
    Ok(TrainReport {
        history: run.state.history,
        out: out.to_path_buf(),
        seconds: run.state.seconds,
    })
}

/// `history.png`: the run's curves so far (named by its output folder).
fn draw_history(epochs: &[EpochStats], out: &Path, png: &Path) -> Result<()> {
    let name = out.file_name().map_or_else(
        || out.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let h = History {
        name,
        epochs: epochs.to_vec(),
    };
    plot_history(std::slice::from_ref(&h), false, png)
}

/// One epoch of `run` (the epoch its state names), then the validation mAP; `None` when the
/// hook asked to stop.
#[allow(clippy::too_many_arguments)]
fn train_epoch(
    mut run: Run,
    images: &Images,
    bb_ids: &[ParamId],
    cfg: &TrainConfig,
    pools: &[rayon::ThreadPool],
    ad: &Device,
    device: &Device,
    hook: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
) -> Result<(Run, Option<EpochStats>)> {
    let epoch = run.state.epoch;
    let n = images.per_epoch();
    let steps_per_epoch = n.div_ceil(cfg.batch_size);
    let total_steps = steps_per_epoch * cfg.epochs;
    let t0 = Instant::now();
    let mut rng =
        ChaCha8Rng::seed_from_u64(cfg.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ epoch as u64);
    let mut feed = images.epoch(epoch, &mut rng)?;
    let (mut sums, mut batches, mut done) = ([0.0; 4], 0usize, 0);
    while let Some(batch) = feed.batch(cfg.batch_size)? {
        let batch = batch.refs();
        let factor = cfg.lr_factor(epoch, epoch * steps_per_epoch + batches, total_steps);
        let (r, loss, parts) = run.step(&batch, factor, bb_ids, cfg, &mut rng, pools, ad)?;
        run = r;
        if !loss.is_finite() {
            return Err(Error::Invalid {
                what: format!("loss at epoch {epoch}, image {done}"),
                value: loss.to_string(),
                expected: "finite (training diverged)".into(),
            });
        }
        for (s, v) in sums.iter_mut().zip([loss, parts[0], parts[1], parts[2]]) {
            *s += v;
        }
        batches += 1;
        done += batch.len();
        let progress = Progress::Batch {
            epoch,
            images: done,
            total: n,
            loss,
        };
        if hook(&progress).is_break() {
            return Ok((run, None));
        }
    }
    let b = batches.max(1) as f64;
    let seconds = t0.elapsed().as_secs_f64();
    let val_map = match &cfg.val {
        Some(v) => validate(v, &run.dcfg, &run.model, cfg, device)?,
        None => None,
    };
    let stats = EpochStats {
        epoch,
        loss: sums[0] / b,
        loss_ce: sums[1] / b,
        loss_bbox: sums[2] / b,
        loss_giou: sums[3] / b,
        seconds,
        val_map,
    };
    Ok((run, Some(stats)))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Max |a − b| over every gradient of `model`'s parameters in two gradient sets.
    struct MaxDiff<'a> {
        a: &'a GradientsParams,
        b: &'a GradientsParams,
        diff: f32,
        scale: f32,
        count: usize,
    }
    impl burn::module::ModuleVisitor for MaxDiff<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let (Some(x), Some(y)) = (self.a.get::<D>(param.id), self.b.get::<D>(param.id)) else {
                assert!(
                    self.a.get::<D>(param.id).is_none() && self.b.get::<D>(param.id).is_none(),
                    "a gradient in one set only"
                );
                return;
            };
            let d: f32 = (x.clone() - y).abs().max().into_scalar();
            let m: f32 = x.abs().max().into_scalar();
            self.diff = self.diff.max(d);
            self.scale = self.scale.max(m);
            self.count += 1;
        }
    }

    #[test]
    fn two_replicas_of_two_equal_images_give_the_one_replica_gradient() {
        // Two copies of one image: per-replica batch statistics, class-loss means and box
        // normalisation (boxes per replica) all equal the whole batch's, so DETR's
        // distributed rule must reproduce the single-replica gradient.
        let cfg = TrainConfig {
            batch_size: 2,
            replicas: 2,
            hflip: 0.0,
            scales: vec![48],
            max_size: 80,
            dense_aux: 1.0,
            query_groups: 2,
            dn_groups: 2,
            model: ModelSpec {
                embedding_size: 8,
                hidden_sizes: vec![8, 8, 16, 16],
                depths: vec![1, 1, 1, 1],
                d_model: 16,
                encoder_layers: 1,
                decoder_layers: 2,
                heads: 2,
                ffn_dim: 32,
                num_queries: 5,
                dropout: 0.0,
                ..ModelSpec::default()
            },
            ..TrainConfig::default()
        };
        cfg.validate().unwrap();
        let ad = crate::default_device().autodiff();
        ad.seed(3);
        let classes = vec!["a".to_string(), "b".to_string()];
        let dcfg = cfg.detr_config_for(&classes);
        let mut model = dcfg.init(&ad).unwrap();
        model.backbone = model.backbone.with_batch_statistics(true);
        let extras = Extras::new(
            cfg.dense_aux > 0.0,
            cfg.query_groups,
            cfg.dn_groups > 0,
            dcfg.d_model,
            dcfg.num_queries,
            classes.len(),
            &ad,
        );
        let (w, h) = (64, 48);
        let rgb: Vec<u8> = (0..w * h * 3).map(|i| (i * 37 % 251) as u8).collect();
        let s = Sample {
            rgb,
            width: w,
            height: h,
            labels: vec![0, 1],
            boxes: vec![[0.3, 0.4, 0.2, 0.3], [0.7, 0.6, 0.25, 0.2]],
        };
        let bb = vservo_train::param_ids(&model.backbone);
        let refs = [&s, &s];
        let pools = replica_pools(2).unwrap();
        let mut grads = Vec::new();
        for p in [&pools[..0], &pools[..]] {
            let mut rng = ChaCha8Rng::seed_from_u64(1);
            grads.push(step_grads(&model, &extras, &bb, &refs, &cfg, &mut rng, p, &ad).unwrap());
        }
        let (one, two) = (&grads[0], &grads[1]);
        assert!(
            (one.loss - two.loss).abs() < 1e-5 * one.loss.abs(),
            "{} vs {}",
            one.loss,
            two.loss
        );
        for (a, b, m) in [
            (&one.g_bb, &two.g_bb, true),
            (&one.g_rest, &two.g_rest, true),
            (&one.g_extra, &two.g_extra, false),
        ] {
            let mut v = MaxDiff {
                a,
                b,
                diff: 0.0,
                scale: 0.0,
                count: 0,
            };
            if m {
                model.visit(&mut v);
            } else {
                extras.visit(&mut v);
            }
            assert!(v.count > 0);
            assert!(
                v.diff <= 1e-4 * v.scale,
                "max diff {} of max {}",
                v.diff,
                v.scale
            );
        }
    }

    #[test]
    fn precise_batch_norm_averages_the_batch_statistics() {
        // Two single-image batches: the stem's running mean must end as the mean of the two
        // images' own channel means of the stem convolution's output, whatever it was before.
        let cfg = TrainConfig {
            batch_size: 1,
            precise_bn: 2,
            test_size: 48,
            max_size: 80,
            model: ModelSpec {
                embedding_size: 8,
                hidden_sizes: vec![8, 8, 16, 16],
                depths: vec![1, 1, 1, 1],
                d_model: 16,
                encoder_layers: 1,
                decoder_layers: 1,
                heads: 2,
                ffn_dim: 32,
                num_queries: 5,
                ..ModelSpec::default()
            },
            ..TrainConfig::default()
        };
        let ad = crate::default_device().autodiff();
        ad.seed(5);
        let classes = vec!["a".to_string()];
        let mut model = cfg.detr_config_for(&classes).init(&ad).unwrap();
        model.backbone = model.backbone.with_batch_statistics(true);
        let (w, h) = (64, 48);
        let sample = |k: usize| Sample {
            rgb: (0..w * h * 3).map(|i| ((i * k) % 251) as u8).collect(),
            width: w,
            height: h,
            labels: vec![],
            boxes: vec![],
        };
        let samples = [sample(37), sample(11), sample(3)];
        let proc = cfg.processor();
        let mut want = vec![0.0_f32; 8];
        for s in &samples[..2] {
            let p = preprocess(&s.rgb, s.width, s.height, &proc).unwrap();
            let x: Tensor<4> = Tensor::from_data(
                TensorData::new(p.pixel_values, [1, 3, p.height, p.width]),
                &ad,
            );
            let y = model.backbone.stem.conv.forward(x);
            let m: Vec<f32> = y.mean_dims(&[0, 2, 3]).into_data().try_into_vec().unwrap();
            for (a, b) in want.iter_mut().zip(m) {
                *a += b / 2.0;
            }
        }
        let model =
            precise_batch_norm(model, &samples.iter().collect::<Vec<_>>(), &cfg, &ad).unwrap();
        let got: Vec<f32> = model
            .backbone
            .stem
            .bn
            .running_mean
            .value_sync()
            .into_data()
            .try_into_vec()
            .unwrap();
        for (g, w) in got.iter().zip(&want) {
            assert!(
                (g - w).abs() <= 1e-5 * (1.0 + w.abs()),
                "{got:?} vs {want:?}"
            );
        }
        assert_eq!(model.backbone.stem.bn.stats_momentum, 0.1);
    }

    #[test]
    fn a_checkpoint_without_a_later_option_at_its_default_still_resumes() {
        let cfg = TrainConfig::default();
        let fp = fingerprint(&cfg, &TrainData::Voc("data/voc".into()), None);
        let mut old = fp.clone();
        old["config"]
            .as_object_mut()
            .unwrap()
            .remove("anchor_queries");
        assert_ne!(old, fp);
        assert!(same_run(&old, &fp));
        // a changed value is another run
        let mut other = fp.clone();
        other["config"]["lr"] = serde_json::json!(cfg.lr * 2.0);
        assert!(!same_run(&other, &fp));
        // and so is another data folder, or an unreadable configuration
        let mut data = fp.clone();
        data["data"] = serde_json::json!("elsewhere");
        assert!(!same_run(&data, &fp));
        let mut bad = fp.clone();
        bad["config"]["unknown_option"] = serde_json::json!(1);
        assert!(!same_run(&bad, &fp));
    }

    #[test]
    fn the_learning_rate_factor_warms_up_then_drops_or_follows_the_cosine() {
        let step = TrainConfig {
            lr_drop: 3,
            warmup_steps: 4,
            ..TrainConfig::default()
        };
        // the ramp reaches 1 at step 3 (the fourth), the drop is by epoch
        let ramp: Vec<f64> = (0..5).map(|s| step.lr_factor(0, s, 100)).collect();
        assert_eq!(ramp, [0.25, 0.5, 0.75, 1.0, 1.0]);
        assert_eq!(step.lr_factor(2, 50, 100), 1.0);
        assert_eq!(step.lr_factor(3, 60, 100), 0.1);
        let cos = TrainConfig {
            cosine: true,
            lr_drop: 3,
            min_lr_factor: 0.1,
            ..TrainConfig::default()
        };
        assert_eq!(cos.lr_factor(0, 0, 100), 1.0);
        assert!((cos.lr_factor(5, 50, 100) - 0.55).abs() < 1e-15);
        assert!((cos.lr_factor(9, 100, 100) - 0.1).abs() < 1e-15);
        // monotone, and lr_drop has no say
        let f: Vec<f64> = (0..=100).map(|s| cos.lr_factor(s / 10, s, 100)).collect();
        assert!(f.windows(2).all(|w| w[1] <= w[0]));
    }
}
