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
            Path::new("models"),
        )
        .unwrap(),
        animate: false,
    };
    let out = vservo_run::run(&spec, None, &mut |_, _| {}).unwrap();
    println!("{}", out.report.summary());
    for e in &out.report.events {
        println!("  {:7.3} {:12} {}", e.t, e.kind, e.detail);
    }
    vservo_run::figures::write_figures(&out, Path::new("/tmp/run_once")).ok();
}
