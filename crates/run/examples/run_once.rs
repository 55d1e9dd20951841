//! Runs one closed loop and prints its summary: `cargo run -p vservo-run --example run_once --
//! [scenario] [predictor] [latency] [seed]`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use vservo_run::{DetectorChoice, PredictorChoice, RunSpec, Scenario};

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let mut sc = Scenario::load(a.get(1).map_or("static", String::as_str)).unwrap();
    if let Some(l) = a.get(3) {
        sc.clocks.latency_frames = l.parse().unwrap();
    }
    let spec = RunSpec {
        scenario: sc,
        seed: a.get(4).map_or(0, |s| s.parse().unwrap()),
        detector: DetectorChoice::Oracle,
        predictor: PredictorChoice::parse(
            a.get(2).map_or("none", String::as_str),
            Some(Path::new("models")),
        )
        .unwrap(),
        animate: false,
    };
    let out = vservo_run::run(&spec, None, &mut |_, _| {}).unwrap();
    println!("{}", out.report.summary());
    for e in &out.report.events {
        println!("  {:7.3} {:12} {}", e.t, e.kind, e.detail);
    }
    spread(&out);
    vservo_run::figures::write_figures(&out, Path::new("/tmp/run_once")).ok();
}

fn spread(out: &vservo_run::RunOutput) {
    let e: Vec<[f64; 3]> = out
        .trace
        .frames
        .iter()
        .filter(|f| matches!(f.phase, vservo_run::report::Phase::Track))
        .filter_map(|f| {
            f.estimated_target
                .map(|e| [0, 1, 2].map(|i| e[i] - f.true_target[i]))
        })
        .collect();
    let n = e.len() as f64;
    let m = [0, 1, 2].map(|i| e.iter().map(|v| v[i]).sum::<f64>() / n);
    let sd = [0, 1, 2].map(|i| (e.iter().map(|v| (v[i] - m[i]).powi(2)).sum::<f64>() / n).sqrt());
    let d: Vec<f64> = e
        .windows(2)
        .map(|w| {
            ((w[1][0] - w[0][0]).powi(2)
                + (w[1][1] - w[0][1]).powi(2)
                + (w[1][2] - w[0][2]).powi(2))
            .sqrt()
        })
        .collect();
    let md = d.iter().sum::<f64>() / d.len().max(1) as f64;
    println!(
        "estimate - truth over track: mean {m:?} m, sd {sd:?} m, mean frame-to-frame jump {md:.5} m ({} frames)",
        e.len()
    );
}
