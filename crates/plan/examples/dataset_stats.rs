//! Prints dataset statistics for a speed scale: `cargo run -p vservo-plan --release --example
//! dataset_stats -- [speed_scale] [trajectories]`.

use std::time::Instant;
use vservo_plan::dataset::{DatasetConfig, generate};
use vservo_robot::Chain;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let mut cfg = DatasetConfig::default();
    if let Some(s) = args.next() {
        cfg.speed_scale = s.parse()?;
    }
    if let Some(n) = args.next() {
        cfg.trajectories = n.parse()?;
    }
    let chain = Chain::er20_1780(0.104)?;
    let t0 = Instant::now();
    let d = generate(&chain, &cfg, &|_| {})?;
    let dt = t0.elapsed().as_secs_f64();
    println!(
        "speed_scale {} trajectories {} rows {} mean duration {:.3} s (before {:.3} s) rejections {:?} time {dt:.2} s",
        cfg.speed_scale,
        cfg.trajectories,
        d.meta.rows,
        d.meta.mean_duration,
        d.meta.mean_duration_before,
        d.meta.rejections
    );
    Ok(())
}
