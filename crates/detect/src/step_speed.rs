//! The speed of one DETR training step, to set beside PyTorch's (issue 29, item 8;
//! `tools/detect/torch_train_step.py` times the same step in PyTorch + transformers).
//!
//! The step is what [`crate::train`] does per batch: pre-processing of the batch, the forward
//! pass with auxiliary decoding outputs, the Hungarian matching and set loss, the backward
//! pass, global-norm clipping and the AdamW updates (backbone at its own rate). To time the
//! same work on both sides the batch is fixed: the first `batch_size` images of a VOC split,
//! resized to the first of `scales` (long side ≤ `max_size`), no flip, no crop. A measurement,
//! not a test: run it on an otherwise idle machine (`vservo detect bench --train`); threads
//! are the CPU backend's (`RAYON_NUM_THREADS`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::error::{Error, Result};
use crate::preprocess::{ProcessorConfig, SizeRule, preprocess};
use crate::train::{Run, Sample, TrainConfig, initial_model, load_samples, replica_pools};
use crate::voc::VocSplit;

/// What [`measure_step`] found.
#[derive(Debug, Clone, Serialize)]
pub struct StepSpeed {
    /// Images per step.
    pub batch: usize,
    /// Input size after pre-processing `[height, width]`.
    pub input: [usize; 2],
    /// Timed steps (after one untimed warm-up step).
    pub runs: usize,
    /// Median time per step, ms.
    pub median_ms: f64,
    /// 90th percentile, ms.
    pub p90_ms: f64,
    /// Training images per second at the median, `batch · 1000 / median_ms`.
    pub images_per_s: f64,
    /// The median step's loss.
    pub loss: f64,
    /// The first (warm-up) step's loss, at the folder's weights before any update: the number
    /// to set beside transformers' `outputs.loss` for the same batch and weights
    /// (`tools/detect/torch_train_step.py` prints it too).
    pub first_loss: f64,
    /// Threads of the CPU backend.
    pub threads: usize,
}

/// Times `rounds` training steps of the DETR folder `from` on the fixed batch of `data`'s
/// split `cfg.split` (module doc), with `cfg`'s optimiser, loss and replicas.
///
/// # Errors
/// [`Error::Invalid`] for zero rounds or an empty split; load and training errors.
pub fn measure_step(
    from: &Path,
    data: &Path,
    cfg: &TrainConfig,
    rounds: usize,
) -> Result<StepSpeed> {
    let cfg = TrainConfig {
        hflip: 0.0,
        crop: None,
        scales: cfg.scales.iter().take(1).copied().collect(),
        ..cfg.clone()
    };
    cfg.validate()?;
    let split = VocSplit::load(data, &cfg.split)?;
    let device = crate::default_device();
    let ad = device.autodiff();
    ad.seed(cfg.seed);
    let (dcfg, model, _) = initial_model(Some(from), &split.classes(), &cfg, &ad)?;
    let samples = load_samples(&split, &dcfg.id2label, cfg.batch_size)?;
    if rounds == 0 || samples.len() < cfg.batch_size {
        return Err(Error::Invalid {
            what: "training-step measurement (images × rounds)".into(),
            value: format!("{} of {} images × {rounds}", samples.len(), cfg.batch_size),
            expected: "a full batch and at least one round".into(),
        });
    }
    let input = input_size(&samples[0], &cfg)?;
    let batch: Vec<&Sample> = samples.iter().collect();
    // no checkpoint folder: nothing to resume
    let nowhere = PathBuf::from("/nonexistent/vservo-step-speed");
    let (mut run, _) = Run::start(
        dcfg,
        model,
        serde_json::Value::Null,
        Some(from),
        nowhere,
        &cfg,
        &ad,
    )?;
    let bb_ids = vservo_train::param_ids(&run.model.backbone);
    let pools = replica_pools(cfg.replicas)?;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut times = Vec::with_capacity(rounds);
    let mut first_loss = f64::NAN;
    for round in 0..=rounds {
        let t0 = Instant::now();
        let (r, loss, _) = run.step(&batch, 1.0, &bb_ids, &cfg, &mut rng, &pools, &ad)?;
        run = r;
        if round > 0 {
            times.push((t0.elapsed().as_secs_f64() * 1e3, loss));
        } else {
            first_loss = loss;
        }
    }
    times.sort_by(|a, b| a.0.total_cmp(&b.0));
    let q = |p: f64| times[((times.len() - 1) as f64 * p).round() as usize];
    let (median_ms, loss) = q(0.5);
    let threads = std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, usize::from));
    Ok(StepSpeed {
        batch: cfg.batch_size,
        input,
        runs: times.len(),
        median_ms,
        p90_ms: q(0.9).0,
        images_per_s: cfg.batch_size as f64 * 1e3 / median_ms,
        loss,
        first_loss,
        threads,
    })
}

fn input_size(s: &Sample, cfg: &TrainConfig) -> Result<[usize; 2]> {
    let proc = ProcessorConfig {
        size: SizeRule::ShortestLongest {
            shortest_edge: cfg.scales[0],
            longest_edge: cfg.max_size,
        },
        ..ProcessorConfig::default()
    };
    let p = preprocess(&s.rgb, s.width, s.height, &proc)?;
    Ok([p.height, p.width])
}
