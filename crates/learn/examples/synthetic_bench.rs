//! Reference use of the library API (what `vservo learn bench` wraps), on synthetic data:
//! `cargo run -p vservo-learn --example synthetic_bench -- [trajectories] [epochs] [out_dir]`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::ops::ControlFlow;

use vservo_learn::bench::{BenchConfig, BenchProgress, bench, markdown};
use vservo_learn::data::synthetic;
use vservo_learn::models::{EncoderKind, HeadKind, ModelConfig};
use vservo_learn::train::{Progress, TrainConfig};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args.get(1).map_or(60, |s| s.parse().unwrap());
    let epochs: usize = args.get(2).map_or(10, |s| s.parse().unwrap());
    let out = args.get(3).map(std::path::PathBuf::from);
    let ds = synthetic(n, 120, 0.05, 1);
    let models = match std::env::var("MODELS") {
        Ok(list) => list
            .split(',')
            .map(|m| ModelConfig::from_name(m).unwrap())
            .collect(),
        Err(_) => vec![
            ModelConfig::new(EncoderKind::BiLstm, HeadKind::Mlp),
            ModelConfig::new(EncoderKind::BiLstm, HeadKind::Kan),
        ],
    };
    let cfg = BenchConfig {
        train: TrainConfig {
            epochs,
            ..TrainConfig::default()
        },
        models,
        seeds: vec![0],
        out_dir: out,
        ..BenchConfig::default()
    };
    let device = vservo_learn::default_device();
    let t0 = std::time::Instant::now();
    let r = bench(&ds, &cfg, &device, &mut |p| {
        match p {
            BenchProgress::Run { model, seed, .. } => eprintln!("== {model} seed {seed}"),
            BenchProgress::Train(Progress::Epoch(s)) => eprintln!(
                "epoch {:3} lr {:.2e} train {:.4} val {:.4} R2disp {:.4} ({:.1} s)",
                s.epoch, s.lr, s.train_mse, s.val_mse, s.val_r2_disp, s.seconds
            ),
            _ => {}
        }
        ControlFlow::Continue(())
    })
    .unwrap();
    println!("{}", markdown(&r));
    eprintln!("total {:.1} s", t0.elapsed().as_secs_f64());
}
