#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers may panic

//! End-to-end tests of `vservo learn …` on a tiny planner dataset: the plan → learn round
//! trip (`vservo plan dataset` → `vservo learn train --epochs 1`), the model folder
//! (safetensors + JSON), `eval --json` with its baselines, resume with more epochs, a corrupt
//! weights file, and `bench --quick --jobs 2` with a ridge-residual model.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn vservo(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_vservo"))
        .args(args)
        .output()
        .expect("vservo runs")
}

fn ok(o: &Output) -> String {
    assert!(
        o.status.success(),
        "stdout: {}\nstderr: {}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Safetensors header: `u64` length, then JSON naming every tensor.
fn safetensors_names(path: &Path) -> Vec<String> {
    let b = std::fs::read(path).unwrap();
    let n = u64::from_le_bytes(b[..8].try_into().unwrap()) as usize;
    let h: serde_json::Value = serde_json::from_slice(&b[8..8 + n]).unwrap();
    h.as_object()
        .unwrap()
        .keys()
        .filter(|k| *k != "__metadata__")
        .cloned()
        .collect()
}

const TRAIN: [&str; 8] = [
    "--epochs",
    "1",
    "--max-train-windows",
    "384",
    "--batch-size",
    "128",
    "--patience",
    "5",
];

#[test]
fn plan_dataset_to_train_eval_resume_and_bench() {
    let dir: PathBuf =
        std::env::temp_dir().join(format!("vservo-learn-cli-{}", std::process::id()));
    let csv = dir.join("d.csv");
    let pq = dir.join("d.parquet");
    for f in [&csv, &pq] {
        ok(&vservo(&[
            "plan",
            "dataset",
            "--trajectories",
            "30",
            "--seed",
            "2",
            "--out",
            s(f),
        ]));
    }
    assert!(dir.join("d.csv.json").is_file(), "CSV metadata sidecar");

    // Train on the CSV, one epoch.
    let model = dir.join("lstm-mlp");
    let mut args = vec![
        "learn",
        "train",
        "--model",
        "lstm-mlp",
        "--data",
        s(&csv),
        "--out",
        s(&model),
    ];
    args.extend(TRAIN);
    let text = ok(&vservo(&args));
    assert!(
        text.contains("ridge") && text.contains("lstm-mlp"),
        "{text}"
    );
    for f in [
        "model.safetensors",
        "model.json",
        "checkpoint.ckpt",
        "history.json",
        "eval.json",
        "curves.png",
    ] {
        assert!(model.join(f).is_file(), "{f}");
    }
    let names = safetensors_names(&model.join("model.safetensors"));
    assert!(names.iter().any(|n| n.contains("encoder")), "{names:?}");
    let cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(model.join("model.json")).unwrap()).unwrap();
    assert_eq!(cfg["name"], "lstm-mlp");
    assert_eq!(cfg["history"].as_array().unwrap().len(), 1);

    // Eval on the Parquet copy of the same trajectories: one JSON object.
    let out = ok(&vservo(&[
        "learn",
        "eval",
        "--model",
        s(&model),
        "--data",
        s(&pq),
        "--json",
    ]));
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let keys: Vec<&String> = v.as_object().unwrap().keys().collect();
    assert_eq!(
        keys,
        ["baselines", "horizons", "model", "rmse_mm"]
            .iter()
            .collect::<Vec<_>>()
    );
    assert_eq!(v["model"], "lstm-mlp");
    let horizons: Vec<u64> = v["horizons"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap())
        .collect();
    assert_eq!(horizons, (1..=10).collect::<Vec<_>>());
    assert_eq!(v["rmse_mm"].as_array().unwrap().len(), 10);
    for b in ["hold", "const-vel", "const-acc", "kalman-ca", "ridge"] {
        let r = v["baselines"][b].as_array().unwrap();
        assert_eq!(r.len(), 10, "{b}");
        assert!(r.iter().all(|x| x.as_f64().unwrap().is_finite()));
    }
    // Ridge beats holding still at h = 10 on smooth 3-5-3 motion.
    let at10 = |b: &str| v["baselines"][b][9].as_f64().unwrap();
    assert!(at10("ridge") < at10("hold"));

    // Rerunning with more epochs resumes and extends.
    let mut args = vec![
        "learn",
        "train",
        "--model",
        "lstm-mlp",
        "--data",
        s(&csv),
        "--out",
        s(&model),
    ];
    args.extend(TRAIN);
    args[9] = "2";
    let o = vservo(&args);
    ok(&o);
    assert!(String::from_utf8_lossy(&o.stderr).contains("resumed after 1 epochs"));
    let hist: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(model.join("history.json")).unwrap())
            .unwrap();
    assert_eq!(hist.as_array().unwrap().len(), 2);

    // A corrupt weights file is refused with a clear error and exit code 2.
    let w = model.join("model.safetensors");
    let mut bytes = std::fs::read(&w).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0x55;
    std::fs::write(&w, bytes).unwrap();
    let bad = vservo(&["learn", "eval", "--model", s(&model), "--data", s(&pq)]);
    assert_eq!(bad.status.code(), Some(2));
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        err.contains("checksum") && err.contains("model.safetensors"),
        "{err}"
    );

    // The quick bench with a pure and a ridge-residual model.
    let b = dir.join("bench");
    let mut args = vec![
        "learn",
        "bench",
        "--quick",
        "--data",
        s(&pq),
        "--out",
        s(&b),
        "--models",
        "lstm-mlp,lstm-mlp+ridge",
        "--seeds",
        "0",
        "--jobs",
        "2",
    ];
    args.extend(TRAIN);
    let md = ok(&vservo(&args));
    assert!(
        md.contains("| lstm-mlp+ridge |") && md.contains("| ridge |"),
        "{md}"
    );
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(b.join("bench.json")).unwrap()).unwrap();
    assert_eq!(j["runs"].as_array().unwrap().len(), 2);
    assert!(
        b.join("models")
            .join("lstm-mlp+ridge-s0")
            .join("model.safetensors")
            .is_file()
    );
    // no runs at once is refused before anything is read
    let o = vservo(&[
        "learn",
        "bench",
        "--data",
        s(&pq),
        "--out",
        s(&b),
        "--jobs",
        "0",
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--jobs"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}
