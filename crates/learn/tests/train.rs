//! Training loop on tiny synthetic data: loss goes down, resume equals an uninterrupted run,
//! bad checkpoints give clear errors, model files round-trip.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::ops::ControlFlow;
use std::path::PathBuf;

use burn::tensor::Device;
use vservo_learn::data::{DataConfig, Prepared, prepare, synthetic};
use vservo_learn::models::{EncoderKind, HeadKind, ModelConfig};
use vservo_learn::train::{
    Progress, StopReason, TrainConfig, evaluate_metrics, load_model, predict_positions, save_model,
    train,
};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vservo-learn-test-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    let p = d.join(name);
    let _ = std::fs::remove_file(&p);
    p
}

fn data_config() -> DataConfig {
    DataConfig {
        window: 8,
        horizon: 4,
        ..DataConfig::default()
    }
}

fn setup() -> (Prepared, Device) {
    let ds = synthetic(40, 50, 0.05, 11);
    (prepare(&ds, &data_config()).unwrap(), Device::default())
}

/// A small model whose window, horizon and input width fit [`data_config`].
fn small(enc: EncoderKind, head: HeadKind) -> ModelConfig {
    ModelConfig::new(enc, head)
        .for_data(&data_config())
        .with_hidden(8)
        .with_n_heads(2)
        .with_kan_hidden(4)
}

fn quick(epochs: usize) -> TrainConfig {
    TrainConfig {
        epochs,
        batch_size: 32,
        lr: 1e-2,
        patience: 100,
        ..TrainConfig::default()
    }
}

const EPOCHS: usize = 20;

fn no_hook(_: &Progress) -> ControlFlow<()> {
    ControlFlow::Continue(())
}

#[test]
fn a_few_epochs_reduce_the_loss() {
    let (p, device) = setup();
    let m = small(EncoderKind::BiLstm, HeadKind::Kan);
    let untrained = m.init(&device).unwrap();
    let before =
        evaluate_metrics(&untrained, &p.val, &p.standardizer, None, p.dt, &device).unwrap();
    let before: f64 = before.iter().map(|h| h.mse_std).sum::<f64>() / before.len() as f64;
    let mut batches = 0;
    let tm = train(&p, &m, &quick(EPOCHS), &device, &mut |pr| {
        if matches!(pr, Progress::Batch { .. }) {
            batches += 1;
        }
        ControlFlow::Continue(())
    })
    .unwrap();
    assert_eq!(tm.history.len(), EPOCHS);
    assert!(batches >= 6);
    let best = tm.history[tm.best_epoch].val_mse;
    let hist: Vec<(f64, f64)> = tm
        .history
        .iter()
        .map(|h| (h.train_mse, h.val_mse))
        .collect();
    assert!(best < 0.5 * before, "val mse {before} -> {best}: {hist:?}");
    assert!(tm.history.last().unwrap().train_mse < tm.history[0].train_mse);
    assert_eq!(tm.stop, StopReason::Completed);
}

#[test]
fn every_model_trains_one_epoch_without_nan() {
    let (p, device) = setup();
    for enc in EncoderKind::ALL {
        for head in HeadKind::ALL {
            let cfg = TrainConfig {
                grid_update_every: 1,
                kan_lambda_act: 1e-4,
                kan_lambda_ent: 1e-4,
                max_train_windows: Some(96),
                ..quick(2)
            };
            let tm = train(&p, &small(enc, head), &cfg, &device, &mut no_hook).unwrap();
            assert!(
                tm.history.iter().all(|h| h.val_mse.is_finite()),
                "{enc:?}-{head:?}"
            );
            assert!(tm.params > 0);
        }
    }
}

#[test]
fn resume_equals_uninterrupted_training() {
    let (p, device) = setup();
    let m = small(EncoderKind::Lstm, HeadKind::Kan);
    // With a KAN grid update every epoch: the rebuilt spline weights must keep training in
    // both runs (they lost require_grad before the fix, so only the resumed run trained them).
    let a = TrainConfig {
        checkpoint: Some(tmp("a.ckpt")),
        grid_update_every: 1,
        ..quick(4)
    };
    let full = train(&p, &m, &a, &device, &mut no_hook).unwrap();

    let b = TrainConfig {
        checkpoint: Some(tmp("b.ckpt")),
        grid_update_every: 1,
        ..quick(4)
    };
    let part = train(&p, &m, &b, &device, &mut |pr| match pr {
        Progress::Epoch(s) if s.epoch == 1 => ControlFlow::Break(()),
        _ => ControlFlow::Continue(()),
    })
    .unwrap();
    assert_eq!(part.stop, StopReason::Interrupted);
    assert_eq!(part.history.len(), 2);
    let mut resumed_from = None;
    let rest = train(&p, &m, &b, &device, &mut |pr| {
        if let Progress::Resumed { epochs_done } = pr {
            resumed_from = Some(*epochs_done);
        }
        ControlFlow::Continue(())
    })
    .unwrap();
    assert_eq!(resumed_from, Some(2));
    assert_eq!(rest.history.len(), 4);
    for (x, y) in full.history.iter().zip(&rest.history) {
        assert!(
            (x.val_mse - y.val_mse).abs() < 1e-6,
            "{} vs {}",
            x.val_mse,
            y.val_mse
        );
        assert!((x.train_mse - y.train_mse).abs() < 1e-6);
    }
    let pa = predict_positions(&full.model, &p.test, &p.standardizer, &device, 64).unwrap();
    let pb = predict_positions(&rest.model, &p.test, &p.standardizer, &device, 64).unwrap();
    let d = pa
        .iter()
        .zip(&pb)
        .flat_map(|(x, y)| (0..3).map(move |i| (x[i] - y[i]).abs()))
        .fold(0.0, f64::max);
    assert!(d < 1e-6, "max position difference {d} m");
}

#[test]
fn corrupt_or_mismatched_checkpoints_are_refused() {
    let (p, device) = setup();
    let m = small(EncoderKind::Tcn, HeadKind::Mlp);
    let path = tmp("c.ckpt");
    let cfg = TrainConfig {
        checkpoint: Some(path.clone()),
        ..quick(1)
    };
    train(&p, &m, &cfg, &device, &mut no_hook).unwrap();
    let longer = TrainConfig {
        epochs: 2,
        ..cfg.clone()
    };
    // Another model.
    let other = small(EncoderKind::Lstm, HeadKind::Mlp);
    let e = train(&p, &other, &longer, &device, &mut no_hook)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("written for another run") && e.contains("encoder"),
        "{e}"
    );
    // Another training config.
    let other_lr = TrainConfig {
        lr: 5e-3,
        ..longer.clone()
    };
    let e = train(&p, &m, &other_lr, &device, &mut no_hook)
        .unwrap_err()
        .to_string();
    assert!(e.contains("train_config.lr"), "{e}");
    // More epochs extend the run.
    let tm = train(&p, &m, &longer, &device, &mut no_hook).unwrap();
    assert_eq!(tm.history.len(), 2);
    let cfg = longer;
    // Corrupt bytes.
    let mut bytes = std::fs::read(&path).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x55;
    std::fs::write(&path, &bytes).unwrap();
    let e = train(&p, &m, &cfg, &device, &mut no_hook)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("checksum mismatch") && e.contains("c.ckpt"),
        "{e}"
    );
    // Truncated.
    std::fs::write(&path, &bytes[..10]).unwrap();
    let e = train(&p, &m, &cfg, &device, &mut no_hook)
        .unwrap_err()
        .to_string();
    assert!(e.contains("c.ckpt"), "{e}");
}

#[test]
fn model_folder_roundtrip_and_corruption() {
    let (p, device) = setup();
    let m = small(EncoderKind::Transformer, HeadKind::Kan);
    let tm = train(&p, &m, &quick(1), &device, &mut no_hook).unwrap();
    let dir = tmp("m");
    save_model(&tm, &dir).unwrap();
    let back = load_model(&dir, &device).unwrap();
    assert_eq!(back.model_config, tm.model_config);
    assert_eq!(back.split, tm.split);
    assert_eq!(back.train_ids, tm.train_ids);
    let a = tm.predict_windows(&p.test).unwrap();
    let b = back.predict_windows(&p.test).unwrap();
    assert_eq!(a, b);
    // One history through the public single-window call gives the same numbers.
    let one = back.predict(p.test.history(7)).unwrap();
    for (k, q) in one.iter().enumerate() {
        for ax in 0..3 {
            assert!((q[ax] - a[7 * tm.horizon() + k][ax]).abs() < 1e-6);
        }
    }
    assert!(back.predict(&p.test.history(7)[1..]).is_err());
    // Weights of another architecture with a fixed-up checksum: refused by name.
    let other = train(
        &p,
        &small(EncoderKind::Tcn, HeadKind::Mlp),
        &quick(1),
        &device,
        &mut no_hook,
    )
    .unwrap();
    let odir = tmp("other");
    save_model(&other, &odir).unwrap();
    let w = dir.join("model.safetensors");
    std::fs::copy(odir.join("model.safetensors"), &w).unwrap();
    let e = load_model(&dir, &device).unwrap_err().to_string();
    assert!(
        e.contains("checksum") && e.contains("model.safetensors"),
        "{e}"
    );
    let json = std::fs::read_to_string(dir.join("model.json")).unwrap();
    let want = vservo_learn::train::checksum(&std::fs::read(&w).unwrap());
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    let fixed = json.replace(v["weights_fnv1a64"].as_str().unwrap(), &want);
    std::fs::write(dir.join("model.json"), fixed).unwrap();
    let e = load_model(&dir, &device).unwrap_err().to_string();
    assert!(e.contains("do not fit"), "{e}");
    let e = load_model(&tmp("missing"), &device)
        .unwrap_err()
        .to_string();
    assert!(e.contains("missing"), "{e}");
}

#[test]
fn relative_inputs_need_a_matching_model() {
    let ds = synthetic(40, 40, 0.05, 2);
    let data = DataConfig {
        window: 8,
        horizon: 4,
        absolute_inputs: false,
        ..DataConfig::default()
    };
    let p = prepare(&ds, &data).unwrap();
    let device = Device::default();
    let m = small(EncoderKind::Lstm, HeadKind::Mlp);
    let e = train(&p, &m, &quick(1), &device, &mut no_hook)
        .unwrap_err()
        .to_string();
    assert!(e.contains("d_input"), "{e}");
    let tm = train(&p, &m.for_data(&data), &quick(1), &device, &mut no_hook).unwrap();
    assert_eq!(tm.model_config.d_input, 12);
}
