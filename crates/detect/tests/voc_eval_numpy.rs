//! `eval::evaluate` against an independent numpy implementation of the devkit's `voc_eval`
//! (`tools/detect/voc_eval_reference.py`) on random ground truth (difficult boxes included)
//! and detections (good, sloppy, duplicate, wrong-class and background ones): the same PR
//! curves, AP by both rules and mAP.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use serde_json::Value;
use vservo_detect::eval::{Detection, EvalConfig, GroundTruth, evaluate};

fn bbox(v: &Value) -> [f64; 4] {
    let a: Vec<f64> = v
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    [a[0], a[1], a[2], a[3]]
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

#[test]
fn same_ap_as_numpy_voc_eval() {
    let path = format!(
        "{}/tests/fixtures/voc_eval_numpy.json",
        env!("CARGO_MANIFEST_DIR")
    );
    let fx: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let cases = fx["cases"].as_array().unwrap();
    assert_eq!(cases.len(), 3);
    for (k, case) in cases.iter().enumerate() {
        let images: Vec<String> = case["images"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s.as_str().unwrap().to_string())
            .collect();
        let gt: Vec<GroundTruth> = case["ground_truth"]
            .as_array()
            .unwrap()
            .iter()
            .map(|g| GroundTruth {
                image: g["image"].as_str().unwrap().into(),
                class: g["class"].as_str().unwrap().into(),
                bbox: bbox(&g["bbox"]),
                difficult: g["difficult"].as_bool().unwrap(),
            })
            .collect();
        let dets: Vec<Detection> = case["detections"]
            .as_array()
            .unwrap()
            .iter()
            .map(|d| Detection {
                image: d["image"].as_str().unwrap().into(),
                class: d["class"].as_str().unwrap().into(),
                score: d["score"].as_f64().unwrap(),
                bbox: bbox(&d["bbox"]),
            })
            .collect();
        let r = evaluate(&images, &gt, &dets, &EvalConfig::default()).unwrap();
        let want = case["classes"].as_object().unwrap();
        for c in &r.classes {
            let Some(w) = want.get(&c.name) else {
                assert_eq!(
                    c.npos, 0,
                    "case {k} {}: only classes without npos are absent",
                    c.name
                );
                continue;
            };
            assert_eq!(
                c.npos as u64,
                w["npos"].as_u64().unwrap(),
                "case {k} {}",
                c.name
            );
            assert_eq!(c.recall, floats(&w["recall"]), "case {k} {} recall", c.name);
            assert_eq!(
                c.precision,
                floats(&w["precision"]),
                "case {k} {} precision",
                c.name
            );
            let close = |a: f64, b: f64, what: &str| {
                assert!(
                    (a - b).abs() <= 1e-12,
                    "case {k} {} {what}: {a} vs {b}",
                    c.name
                );
            };
            close(c.ap_07.unwrap(), w["ap_07"].as_f64().unwrap(), "ap_07");
            close(c.ap_all.unwrap(), w["ap_all"].as_f64().unwrap(), "ap_all");
        }
        assert_eq!(r.classes.iter().filter(|c| c.npos > 0).count(), want.len());
        assert!((r.map_07.unwrap() - case["map_07"].as_f64().unwrap()).abs() <= 1e-12);
        assert!((r.map_all.unwrap() - case["map_all"].as_f64().unwrap()).abs() <= 1e-12);
    }
}
