//! Bench and eval end to end on tiny data (step times are in `benches/step.rs`).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::ops::ControlFlow;

use burn::tensor::Device;
use vservo_learn::bench::{BenchConfig, BenchProgress, bench};
use vservo_learn::data::{DataConfig, synthetic};
use vservo_learn::eval::{eval_on_dataset, prepare_for};
use vservo_learn::models::{EncoderKind, HeadKind, ModelConfig};
use vservo_learn::train::{Progress, TrainConfig, load_model};

fn cfg(dir: &std::path::Path) -> BenchConfig {
    let m = |e, h| ModelConfig::new(e, h).with_hidden(8).with_kan_hidden(4);
    BenchConfig {
        data: DataConfig {
            window: 6,
            horizon: 3,
            ..DataConfig::default()
        },
        train: TrainConfig {
            epochs: 2,
            batch_size: 64,
            lr: 1e-2,
            ..TrainConfig::default()
        },
        models: vec![
            m(EncoderKind::BiLstm, HeadKind::Mlp),
            m(EncoderKind::BiLstm, HeadKind::Kan),
        ],
        seeds: vec![0, 1],
        out_dir: Some(dir.to_path_buf()),
        trajectories: None,
        jobs: 1,
    }
}

#[test]
fn two_jobs_train_the_same_runs_as_one() {
    let ds = synthetic(30, 40, 0.05, 4);
    let device = Device::default();
    let run = |jobs| {
        let mut c = cfg(std::path::Path::new("unused"));
        c.out_dir = None;
        c.jobs = jobs;
        bench(&ds, &c, &device, &mut |_| ControlFlow::Continue(())).unwrap()
    };
    let (a, b) = (run(1), run(2));
    assert_eq!(a.runs.len(), 4);
    assert_eq!(b.runs.len(), 4);
    for (x, y) in a.runs.iter().zip(&b.runs) {
        assert_eq!((&x.model, x.seed), (&y.model, y.seed), "runs in task order");
        let losses = |r: &vservo_learn::bench::BenchRun| -> Vec<(f64, f64)> {
            r.history.iter().map(|e| (e.train_mse, e.val_mse)).collect()
        };
        assert_eq!(losses(x), losses(y), "{} seed {}", x.model, x.seed);
        let (rx, ry) = (x.report.as_ref().unwrap(), y.report.as_ref().unwrap());
        assert_eq!(rx.metrics, ry.metrics);
    }
}

#[test]
fn bench_writes_tables_and_resumes() {
    let dir = std::env::temp_dir().join(format!("vservo-learn-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let ds = synthetic(40, 40, 0.05, 4);
    let device = Device::default();
    let mut runs = 0;
    let r = bench(&ds, &cfg(&dir), &device, &mut |p| {
        if matches!(p, BenchProgress::Run { .. }) {
            runs += 1;
        }
        ControlFlow::Continue(())
    })
    .unwrap();
    assert_eq!(runs, 4);
    assert_eq!(r.rows.len(), 5 + 2);
    assert_eq!(r.rows[5].runs, 2);
    assert_eq!(r.rows[5].horizons.len(), 3);
    assert!(
        r.rows
            .iter()
            .all(|row| row.horizons[0].rmse_mm.mean.is_finite())
    );
    let md = std::fs::read_to_string(dir.join("bench.md")).unwrap();
    assert!(md.contains("| kalman-ca |") && md.contains("bilstm-kan") && md.contains("±"));
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("bench.json")).unwrap()).unwrap();
    assert_eq!(json["runs"].as_array().unwrap().len(), 4);
    let series = &json["runs"][0]["report"]["series"];
    assert_eq!(series["pred"].as_array().unwrap().len(), 3);
    assert!(!json["runs"][0]["history"].as_array().unwrap().is_empty());

    // A second bench over the same folder resumes every run from its final checkpoint: all
    // four runs, each read back after its 2 epochs with no optimiser step (a deterministic
    // retrain from scratch would give the same losses, but not 0 steps or 0 batches).
    assert!(r.runs.iter().all(|x| x.steps_trained > 0));
    let (mut resumed, mut batches) = (Vec::new(), 0);
    let again = bench(&ds, &cfg(&dir), &device, &mut |p| {
        match p {
            BenchProgress::Train(Progress::Resumed { epochs_done }) => resumed.push(*epochs_done),
            BenchProgress::Train(Progress::Batch { .. }) => batches += 1,
            _ => {}
        }
        ControlFlow::Continue(())
    })
    .unwrap();
    assert_eq!((resumed, batches), (vec![2; 4], 0));
    assert_eq!(again.runs.len(), r.runs.len());
    for (a, b) in r.runs.iter().zip(&again.runs) {
        assert_eq!((&a.model, a.seed), (&b.model, b.seed));
        assert_eq!(b.steps_trained, 0, "{} seed {}", b.model, b.seed);
        assert_eq!(a.history, b.history);
    }

    // Saved models evaluate on the same dataset and refuse another one.
    let tm = load_model(&dir.join("models/bilstm-kan-s1"), &device).unwrap();
    let rep = eval_on_dataset(&tm, &ds, &device).unwrap();
    assert_eq!(rep.model.name, "bilstm-kan");
    assert_eq!(rep.baselines.len(), 5);
    let want = &r
        .runs
        .iter()
        .find(|x| x.model == "bilstm-kan" && x.seed == 1)
        .unwrap()
        .report
        .as_ref()
        .unwrap();
    assert_eq!(rep.model.metrics, want.metrics);
    let other = synthetic(40, 40, 0.05, 5);
    let e = prepare_for(&tm, &other).unwrap_err().to_string();
    assert!(e.contains("differ"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
