#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers may panic

//! End-to-end tests of `vservo detect train` on the simulator stream (a `[stream]` table): a tiny
//! DETR trains two epochs on new simulated scenes each epoch, with per-epoch validation on a VOC
//! folder of another seed; the rerun resumes; the model detects; a config with neither data
//! source, or with both, exits 2 saying so.

use std::path::PathBuf;
use std::process::{Command, Output};

fn vservo(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_vservo"))
        .args(args)
        .output()
        .expect("vservo runs")
}

/// The command was refused (exit 2) with a message that says `why`.
fn refused(o: &Output, why: &str) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains(why), "{err}");
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vservo-train-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

const TINY: &str = r#"
epochs = 2
batch_size = 2
scales = [48]
max_size = 64
test_size = 48
[model]
embedding_size = 8
hidden_sizes = [8, 8, 16, 16]
depths = [1, 1, 1, 1]
d_model = 16
encoder_layers = 1
decoder_layers = 1
heads = 2
ffn_dim = 32
num_queries = 5
"#;

#[test]
fn trains_on_the_simulator_stream_validates_resumes_and_refuses_an_ambiguous_source() {
    let dir = tmp("stream");
    let val = dir.join("val");
    let o = vservo(&[
        "sim",
        "dataset",
        "--images",
        "4",
        "--seed",
        "77",
        "--out",
        val.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let cfg = dir.join("recipe.toml");
    std::fs::write(
        &cfg,
        format!(
            "{TINY}[val]\ndata = {:?}\nsplit = \"train\"\n[stream]\nseed = 5\nimages_per_epoch = 4\nprefetch = 2\n",
            val.to_str().unwrap()
        ),
    )
    .unwrap();
    let out = dir.join("model");
    let args = [
        "detect",
        "train",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    let o = vservo(&args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("epoch   1") && err.contains("val mAP"),
        "{err}"
    );
    let history: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("history.json")).unwrap()).unwrap();
    assert_eq!(history.as_array().unwrap().len(), 2);
    assert!(history[1]["val_map"].as_f64().is_some());
    // the curves beside the history and in the checkpoint, and drawn again on request
    for png in [out.join("history.png"), out.join("checkpoint/history.png")] {
        assert_eq!(
            &std::fs::read(&png).unwrap()[1..4],
            b"PNG",
            "{}",
            png.display()
        );
    }
    let curves = out.join("curves.png");
    let o = vservo(&[
        "detect",
        "history",
        out.to_str().unwrap(),
        out.join("history.json").to_str().unwrap(),
        "--chain",
        "--names",
        "first,again",
        "--out",
        curves.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let h: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(h["runs"].as_array().unwrap().len(), 2);
    assert_eq!(h["runs"][1]["name"], "again");
    assert_eq!(h["runs"][0]["epochs"], 2);
    assert_eq!(h["runs"][0]["final_val_map"], history[1]["val_map"]);
    assert!(curves.is_file());
    refused(
        &vservo(&["detect", "history", val.to_str().unwrap()]),
        "training history",
    );
    // the model has the simulator's seven classes and detects
    let config: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("config.json")).unwrap()).unwrap();
    assert_eq!(config["id2label"].as_object().unwrap().len(), 7);
    let img = val.join("JPEGImages/000000.jpg");
    let o = vservo(&[
        "detect",
        "infer",
        "--weights",
        out.to_str().unwrap(),
        "--image",
        img.to_str().unwrap(),
        "--threshold",
        "0",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // the rerun resumes after the two epochs
    let o = vservo(&args);
    assert!(o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("resumed after 2 epochs"));
    // --data beside a [stream] table, or neither: exit 2, saying which
    refused(
        &vservo(&[&args[..], &["--data", val.to_str().unwrap()]].concat()),
        "both --data and a [stream]",
    );
    let plain = dir.join("plain.toml");
    let train_plain = || {
        vservo(&[
            "detect",
            "train",
            "--config",
            plain.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
    };
    std::fs::write(&plain, TINY).unwrap();
    refused(&train_plain(), "neither --data nor a [stream]");
    // a misspelt key of the stream is named
    std::fs::write(&plain, format!("{TINY}[stream]\nimages_per_epok = 4\n")).unwrap();
    refused(&train_plain(), "images_per_epok");
    std::fs::remove_dir_all(&dir).unwrap();
}
