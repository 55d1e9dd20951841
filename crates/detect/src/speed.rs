//! Single-image detection speed of a DETR folder on real images: what the closed loop pays
//! per frame (pre-processing, forward pass, post-processing), as a median over repeated runs,
//! beside the model's multiply-adds at its inference size ([`crate::DetrConfig::macs`]).
//!
//! A measurement, not a test: run it on an otherwise idle machine (`vservo detect bench`);
//! the thread count is the CPU backend's (`RAYON_NUM_THREADS`). The criterion benchmark
//! `cargo bench -p vservo-detect --bench detr` times the forward pass alone on random weights.

use std::time::Instant;

use serde::Serialize;

use crate::Detr;
use crate::error::Result;
use crate::preprocess::preprocess;

/// What [`measure`] found.
#[derive(Debug, Clone, Serialize)]
pub struct Speed {
    /// Images timed (each run once per round).
    pub images: usize,
    /// Timed runs in all (after one untimed warm-up round).
    pub runs: usize,
    /// Input size after pre-processing `[height, width]` (of the first image).
    pub input: [usize; 2],
    /// Multiply-adds of one forward pass at that size, in G.
    pub gmacs: f64,
    /// Median time per image, ms.
    pub median_ms: f64,
    /// 90th percentile, ms.
    pub p90_ms: f64,
    /// `1000 / median_ms`.
    pub images_per_s: f64,
    /// Threads of the CPU backend (`RAYON_NUM_THREADS`, else the machine's cores).
    pub threads: usize,
    /// Whether the folded inference trunk ran ([`crate::model::fused`]), not the modules.
    pub fused: bool,
}

/// Time `detr.detect` on each RGB8 image `(rgb, width, height)`, `rounds` times over; an empty
/// image list or zero rounds is an [`crate::error::Error::Invalid`], not a NaN median.
pub fn measure(detr: &Detr, images: &[(Vec<u8>, usize, usize)], rounds: usize) -> Result<Speed> {
    let Some((rgb, w, h)) = images.first().filter(|_| rounds > 0) else {
        return Err(crate::error::Error::Invalid {
            what: "speed measurement (images × rounds)".into(),
            value: format!("{} × {rounds}", images.len()),
            expected: "at least one image and one round".into(),
        });
    };
    let p = preprocess(rgb, *w, *h, &detr.processor)?;
    let input = [p.height, p.width];
    let mut times = Vec::with_capacity(images.len() * rounds);
    for round in 0..=rounds {
        for (rgb, w, h) in images {
            let t0 = Instant::now();
            let d = detr.detect(rgb, *w, *h, 0.5)?;
            let dt = t0.elapsed().as_secs_f64() * 1e3;
            std::hint::black_box(d);
            if round > 0 {
                times.push(dt);
            }
        }
    }
    times.sort_by(f64::total_cmp);
    let q = |p: f64| times[((times.len() - 1) as f64 * p).round() as usize];
    let median = q(0.5);
    let threads = std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, usize::from));
    Ok(Speed {
        images: images.len(),
        runs: times.len(),
        input,
        gmacs: detr.config.macs(input[0], input[1]) / 1e9,
        median_ms: median,
        p90_ms: q(0.9),
        images_per_s: 1e3 / median,
        threads,
        fused: detr.is_fused(),
    })
}

/// [`measure`] on the first `n` images of a VOC split.
pub fn measure_split(
    detr: &Detr,
    data: &std::path::Path,
    split: &str,
    n: usize,
    rounds: usize,
) -> Result<Speed> {
    let s = crate::voc::VocSplit::load(data, split)?;
    let mut images = Vec::new();
    for ann in s.annotations.iter().take(n) {
        images.push(crate::infer::read_rgb(&s.image_path(ann)?)?);
    }
    measure(detr, &images, rounds)
}
