#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers may panic

//! End-to-end tests of `vservo detect eval` on small VOC folders written here: the issue's
//! hand-checkable vectors through the devkit results format, output files, and bad input.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

mod common;
use common::Scratch;

fn vservo(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_vservo"))
        .args(args)
        .output()
        .expect("vservo runs")
}

fn tmp(name: &str) -> Scratch {
    Scratch::new("vservo-detcli", name)
}

/// One object: class, 1-based inclusive box, difficult.
type Obj<'a> = (&'a str, [u32; 4], bool);

fn write_voc(root: &Path, images: &[(&str, Vec<Obj<'_>>)]) {
    std::fs::create_dir_all(root.join("Annotations")).unwrap();
    std::fs::create_dir_all(root.join("ImageSets/Main")).unwrap();
    let mut list = String::new();
    for (id, objs) in images {
        let mut xml = format!(
            "<annotation><filename>{id}.png</filename><size><width>100</width><height>80</height><depth>3</depth></size>"
        );
        for (name, b, diff) in objs {
            xml += &format!(
                "<object><name>{name}</name><difficult>{}</difficult><bndbox><xmin>{}</xmin><ymin>{}</ymin><xmax>{}</xmax><ymax>{}</ymax></bndbox></object>",
                u8::from(*diff),
                b[0],
                b[1],
                b[2],
                b[3]
            );
        }
        xml += "</annotation>\n";
        std::fs::write(root.join(format!("Annotations/{id}.xml")), xml).unwrap();
        list += &format!("{id}\n");
    }
    std::fs::write(root.join("ImageSets/Main/test.txt"), list).unwrap();
}

/// The issue's vectors, shifted to 1-based pixels (the metric is shift-invariant): the VOC
/// folder and the results folder, inside the scratch folder (the third value).
fn issue_folder(name: &str) -> (PathBuf, PathBuf, Scratch) {
    let d = tmp(name);
    let voc = d.join("voc");
    write_voc(
        &voc,
        &[
            (
                "img1",
                vec![
                    ("bottle", [1, 1, 10, 10], false),
                    ("bottle", [21, 21, 30, 30], false),
                ],
            ),
            (
                "img2",
                vec![
                    ("bottle", [1, 1, 10, 10], false),
                    ("chair", [5, 5, 20, 20], true),
                ],
            ),
        ],
    );
    let res = d.join("results");
    std::fs::create_dir_all(&res).unwrap();
    std::fs::write(
        res.join("comp4_det_test_bottle.txt"),
        "img1 0.9 1 1 10 10\nimg1 0.8 1 1 10 10\nimg2 0.7 51 51 60 60\nimg1 0.6 21 21 30 30\nimg2 0.5 1 1 10 10\n",
    )
    .unwrap();
    (voc, res, d)
}

#[test]
fn issue_vectors_through_results_files() {
    let (voc, res, _scratch) = issue_folder("issue");
    let o = vservo(&[
        "detect",
        "eval",
        "--data",
        voc.to_str().unwrap(),
        "--detections",
        res.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let b = &v["classes"]["bottle"];
    assert!(
        (b["ap_all"].as_f64().unwrap() - 11.0 / 15.0).abs() < 1e-12,
        "{v}"
    );
    assert!(
        (b["ap_07"].as_f64().unwrap() - 8.2 / 11.0).abs() < 1e-12,
        "{v}"
    );
    assert_eq!(b["npos"], 3);
    // The chair is difficult only: no npos, no AP, left out of mAP.
    assert_eq!(v["classes"]["chair"]["npos"], 0);
    assert!(v["classes"]["chair"]["ap_all"].is_null());
    assert!((v["map_all"].as_f64().unwrap() - 11.0 / 15.0).abs() < 1e-12);
    assert!((v["map_07"].as_f64().unwrap() - 8.2 / 11.0).abs() < 1e-12);
}

#[test]
fn table_and_output_files() {
    let (voc, res, _scratch) = issue_folder("out");
    let out = voc.parent().unwrap().join("eval");
    let o = vservo(&[
        "detect",
        "eval",
        "--data",
        voc.to_str().unwrap(),
        "--detections",
        res.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("| bottle | 3 | 0 | 5 | 0.7455 | 0.7333 |"),
        "{text}"
    );
    for f in ["eval.json", "eval.md"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    for f in ["pr_curves.png", "ap.png", "f1.png"] {
        let png = std::fs::read(out.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert_eq!(&png[1..4], b"PNG", "{f}");
    }
    let j: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("eval.json")).unwrap()).unwrap();
    assert_eq!(
        j["pr_curves"]["bottle"]["precision"]
            .as_array()
            .unwrap()
            .len(),
        5
    );
}

fn fails_with(args: &[&str], needle: &str) {
    let o = vservo(args);
    assert_eq!(o.status.code(), Some(2), "{args:?}");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains(needle), "{args:?}: {err}");
    assert_eq!(err.lines().count(), 1, "one line: {err}");
}

#[test]
fn bad_input_names_the_file() {
    let (voc, res, _scratch) = issue_folder("bad");
    let (v, r) = (voc.to_str().unwrap(), res.to_str().unwrap());
    // A detection on an image outside the split.
    std::fs::write(res.join("comp4_det_test_chair.txt"), "img9 0.5 1 1 5 5\n").unwrap();
    fails_with(
        &["detect", "eval", "--data", v, "--detections", r],
        "unknown image \"img9\"",
    );
    // A malformed results line, by file and line.
    std::fs::write(res.join("comp4_det_test_chair.txt"), "img1 0.5 1 1 5\n").unwrap();
    fails_with(
        &["detect", "eval", "--data", v, "--detections", r],
        "comp4_det_test_chair.txt:1",
    );
    std::fs::remove_file(res.join("comp4_det_test_chair.txt")).unwrap();
    // A broken annotation, by file and line.
    std::fs::write(
        voc.join("Annotations/img2.xml"),
        "<annotation>\n<size><width>5</width>\n",
    )
    .unwrap();
    fails_with(
        &["detect", "eval", "--data", v, "--detections", r],
        "img2.xml:",
    );
    // A missing split file.
    fails_with(
        &[
            "detect",
            "eval",
            "--data",
            v,
            "--detections",
            r,
            "--split",
            "val",
        ],
        "ImageSets/Main/val.txt",
    );
    // Neither source.
    fails_with(&["detect", "eval", "--data", v], "required arguments");
}

/// `--weights` runs a DETR (here the small random-weight parity model of crates/detect, whose
/// labels are VOC names) on every image; its detections, written as devkit results files,
/// evaluate to exactly the same numbers through `--detections`.
#[test]
fn weights_and_written_results_agree() {
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("../detect/tests/fixtures/basic_resize");
    let d = tmp("weights");
    let voc = d.join("voc");
    write_voc(
        &voc,
        &[
            (
                "image0",
                vec![
                    ("bottle", [10, 12, 60, 70], false),
                    ("chair", [30, 5, 90, 40], false),
                ],
            ),
            (
                "image1",
                vec![
                    ("tvmonitor", [1, 1, 50, 50], false),
                    ("bottle", [40, 20, 70, 75], true),
                ],
            ),
        ],
    );
    std::fs::create_dir_all(voc.join("JPEGImages")).unwrap();
    for id in ["image0", "image1"] {
        std::fs::copy(
            model.join(format!("{id}.png")),
            voc.join(format!("JPEGImages/{id}.png")),
        )
        .unwrap();
    }
    let out = d.join("eval");
    let run = |args: &[&str]| -> serde_json::Value {
        let o = vservo(args);
        assert!(
            o.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        serde_json::from_slice(&o.stdout).unwrap()
    };
    let a = run(&[
        "detect",
        "eval",
        "--data",
        voc.to_str().unwrap(),
        "--weights",
        model.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(a["images"], 2);
    assert_eq!(a["classes"]["bottle"]["npos"], 1);
    assert_eq!(a["classes"]["bottle"]["difficult"], 1);
    // Every query is kept: 7 per image over the three classes.
    let dets: u64 = ["bottle", "chair", "tvmonitor"]
        .iter()
        .map(|c| a["classes"][c]["detections"].as_u64().unwrap())
        .sum();
    assert_eq!(dets, 14, "{a}");
    assert!(out.join("results/comp4_det_test_bottle.txt").is_file());
    let b = run(&[
        "detect",
        "eval",
        "--data",
        voc.to_str().unwrap(),
        "--detections",
        out.join("results").to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(a, b);
}
