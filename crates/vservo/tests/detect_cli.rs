#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers may panic

//! End-to-end tests of `vservo detect infer` on a small random-weight DETR saved by Hugging Face
//! transformers (crates/detect/tests/fixtures, from tools/detect/make_fixtures.sh): the JSON
//! equals HF's post-processed detections, `--threshold 0` keeps every query, `--out` writes
//! a PNG, bad input exits 2 naming the file.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn vservo(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_vservo"))
        .args(args)
        .output()
        .expect("vservo runs")
}

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../detect/tests/fixtures/bottleneck_noresize")
}

#[test]
fn infer_json_matches_transformers() {
    let dir = fixture();
    let exp: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("expected.json")).unwrap()).unwrap();
    let thr = exp["threshold"].as_f64().unwrap();
    let o = vservo(&[
        "detect",
        "infer",
        "--weights",
        dir.to_str().unwrap(),
        "--image",
        dir.join("image0.png").to_str().unwrap(),
        "--threshold",
        &format!("{thr}"),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["width"], 96);
    assert_eq!(v["height"], 64);
    let dets = v["detections"].as_array().unwrap();
    let hf = &exp["detections"][0];
    assert_eq!(dets.len(), hf["labels"].as_array().unwrap().len());
    let mut last_query = -1i64;
    for (i, d) in dets.iter().enumerate() {
        assert_eq!(d["label"], hf["labels"][i]);
        let q = d["query"].as_i64().unwrap();
        assert!(q > last_query, "query order");
        last_query = q;
        let names = ["bottle", "tvmonitor", "chair", "pottedplant", "box"];
        assert_eq!(d["class"], names[d["label"].as_u64().unwrap() as usize]);
        assert!((d["score"].as_f64().unwrap() - hf["scores"][i].as_f64().unwrap()).abs() < 1e-5);
        for c in 0..4 {
            let a = d["box"][c].as_f64().unwrap();
            let b = hf["boxes"][i][c].as_f64().unwrap();
            assert!((a - b).abs() < 1e-3, "box {i}[{c}]: {a} vs {b}");
        }
    }
}

#[test]
fn threshold_zero_keeps_every_query_and_out_writes_png() {
    let dir = fixture();
    let png = std::env::temp_dir().join(format!("vservo-detect-infer-{}.png", std::process::id()));
    let o = vservo(&[
        "detect",
        "infer",
        "--weights",
        dir.to_str().unwrap(),
        "--image",
        dir.join("image0.png").to_str().unwrap(),
        "--threshold",
        "0",
        "--json",
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["detections"].as_array().unwrap().len(), 11);
    let img = image::open(&png).unwrap();
    assert_eq!((img.width(), img.height()), (96, 64));
    std::fs::remove_file(&png).unwrap();
}

#[test]
fn missing_weights_exit_2_naming_the_file() {
    let dir = std::env::temp_dir().join(format!("vservo-detect-empty-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let o = vservo(&[
        "detect",
        "infer",
        "--weights",
        dir.to_str().unwrap(),
        "--image",
        fixture().join("image0.png").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("config.json"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}
