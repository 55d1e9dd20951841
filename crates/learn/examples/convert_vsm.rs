//! Converts a model folder written before the safetensors format (`model.vsm`, vservo's own
//! checksummed container) into `model.json` + `model.safetensors`, the same weights, and checks
//! that the converted model predicts exactly what the old one did.
//!
//! `cargo run -p vservo-learn --example convert_vsm -- models/bilstm-kan`
#![allow(clippy::print_stdout)]

use std::path::PathBuf;

use burn::tensor::Device;
use vservo_learn::train::{load_model, save_model};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = PathBuf::from(
        std::env::args()
            .nth(1)
            .ok_or("usage: convert_vsm MODEL_DIR")?,
    );
    let device = Device::default();
    let old = load_model(&dir, &device)?;
    save_model(&old, &dir)?;
    let new = load_model(&dir, &device)?;
    let w = old.window();
    let history: Vec<[f64; 3]> = (0..w)
        .map(|k| {
            let t = k as f64 * 0.05;
            [0.3 * t, -0.1 * t * t, 0.02 * t]
        })
        .collect();
    let (a, b) = (old.predict(&history)?, new.predict(&history)?);
    let diff = a
        .iter()
        .zip(&b)
        .flat_map(|(x, y)| x.iter().zip(y).map(|(p, q)| (p - q).abs()))
        .fold(0.0_f64, f64::max);
    if diff > 0.0 {
        return Err(format!("converted model predicts differently (max |Δ| {diff:e})").into());
    }
    std::fs::remove_file(dir.join("model.vsm"))?;
    println!(
        "converted {} to model.json + model.safetensors (same predictions)",
        dir.display()
    );
    Ok(())
}
