#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers may panic

//! End-to-end tests of `vservo detect infer` on a small random-weight DETR saved by Hugging Face
//! transformers (crates/detect/tests/fixtures, from tools/detect/make_fixtures.sh): every
//! query's class, score and box in the JSON equal HF's raw outputs, `--threshold 0` keeps every
//! query, `--out` writes a PNG, bad input exits 2 naming the file.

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

/// An f32 tensor of a safetensors file, read by hand (8-byte header length, JSON header, data).
fn tensor(path: &Path, name: &str) -> Vec<f32> {
    let bytes = std::fs::read(path).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let t = &header[name];
    assert_eq!(t["dtype"], "F32", "{name}");
    let [a, b] = [0, 1].map(|i| t["data_offsets"][i].as_u64().unwrap() as usize);
    bytes[8 + n + a..8 + n + b]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

/// Every query against transformers' raw outputs for the image (`single0_logits`,
/// `single0_boxes`): the class and score of its best class (softmax over the classes and
/// no-object), its box in pixels. All queries with `--threshold 0`, not those above a threshold:
/// this fixture's scores lie within 3e-8 of one another (transformers' init makes its outputs
/// nearly constant), so which of them pass a threshold turns on the last bit of a sum, and
/// gemm's AVX-512 kernels sum in another order than the AVX2 ones.
#[test]
fn infer_json_matches_transformers() {
    let dir = fixture();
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
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let (w, h) = (96.0, 64.0);
    assert_eq!(v["width"], 96);
    assert_eq!(v["height"], 64);
    let expected = dir.join("expected.safetensors");
    let logits = tensor(&expected, "single0_logits");
    let boxes = tensor(&expected, "single0_boxes");
    let (queries, classes) = (boxes.len() / 4, logits.len() / (boxes.len() / 4));
    let dets = v["detections"].as_array().unwrap();
    assert_eq!(dets.len(), queries, "--threshold 0 keeps every query");
    let names = ["bottle", "tvmonitor", "chair", "pottedplant", "box"];
    for d in dets {
        let q = d["query"].as_u64().unwrap() as usize;
        let l = &logits[q * classes..(q + 1) * classes];
        let m = l.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let z: f32 = l.iter().map(|x| (x - m).exp()).sum();
        let p: Vec<f32> = l[..classes - 1].iter().map(|x| (x - m).exp() / z).collect();
        let label = d["label"].as_u64().unwrap() as usize;
        let best = p.iter().copied().fold(0.0, f32::max);
        assert!(p[label] >= best - 1e-6, "query {q}: label {label}, {p:?}");
        assert_eq!(d["class"], names[label]);
        let score = d["score"].as_f64().unwrap();
        assert!(
            (score - f64::from(best)).abs() < 1e-5,
            "query {q}: {score} vs {best}"
        );
        let [cx, cy, bw, bh] = [0, 1, 2, 3].map(|i| f64::from(boxes[q * 4 + i]));
        let want = [
            (cx - bw / 2.0) * w,
            (cy - bh / 2.0) * h,
            (cx + bw / 2.0) * w,
            (cy + bh / 2.0) * h,
        ];
        for (c, b) in want.iter().enumerate() {
            let a = d["box"][c].as_f64().unwrap();
            assert!((a - b).abs() < 1e-3, "query {q} box[{c}]: {a} vs {b}");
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
