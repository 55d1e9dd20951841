//! `lsap::linear_sum_assignment` against scipy 1.17's `linear_sum_assignment`, and
//! `matcher::match_image` against DETR's Hungarian matcher transcribed in float32 numpy
//! (fixtures from `tools/detect/make_lsap_fixture.sh`): the same pairs, ties included.
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use serde_json::Value;
use vservo_detect::lsap::linear_sum_assignment;

fn fixture(name: &str) -> Value {
    let path = format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"));
    serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap()
}

fn num(v: &Value) -> f64 {
    match v {
        Value::String(s) if s == "inf" => f64::INFINITY,
        v => v.as_f64().unwrap(),
    }
}

fn usizes(v: &Value) -> Vec<usize> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap() as usize)
        .collect()
}

#[test]
fn same_assignment_as_scipy() {
    let fx = fixture("lsap_scipy.json");
    let cases = fx["cases"].as_array().unwrap();
    assert!(cases.len() > 40);
    let mut ties = 0;
    for case in cases {
        let name = case["name"].as_str().unwrap();
        let (nr, nc) = (
            case["rows"].as_u64().unwrap() as usize,
            case["cols"].as_u64().unwrap() as usize,
        );
        let cost: Vec<f64> = case["cost"].as_array().unwrap().iter().map(num).collect();
        let a = linear_sum_assignment(&cost, nr, nc, case["maximize"].as_bool().unwrap())
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(a.rows, usizes(&case["row_ind"]), "{name}: rows");
        assert_eq!(a.cols, usizes(&case["col_ind"]), "{name}: cols");
        ties += usize::from(name.contains("ties") || name.contains("constant"));
    }
    assert!(ties >= 20, "the fixture should exercise tie-breaking");
}

#[test]
fn same_matching_as_detr() {
    use vservo_detect::matcher::{MatcherConfig, Predictions, Targets, cost_matrix, match_image};
    let fx = fixture("matcher_detr.json");
    let to4 = |v: &Value| -> Vec<[f32; 4]> {
        let f: Vec<f32> = v
            .as_array()
            .unwrap()
            .iter()
            .map(|x| num(x) as f32)
            .collect();
        f.chunks(4).map(|c| [c[0], c[1], c[2], c[3]]).collect()
    };
    for (k, case) in fx["cases"].as_array().unwrap().iter().enumerate() {
        let prob: Vec<f32> = case["prob"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| num(x) as f32)
            .collect();
        let boxes = to4(&case["pred_boxes"]);
        let tboxes = to4(&case["target_boxes"]);
        let labels = usizes(&case["labels"]);
        let pred = Predictions {
            prob: &prob,
            boxes: &boxes,
        };
        let tgt = Targets {
            labels: &labels,
            boxes: &tboxes,
        };
        let cfg = MatcherConfig::default();
        let c = cost_matrix(&pred, &tgt, &cfg).unwrap();
        let want: Vec<f64> = case["cost"].as_array().unwrap().iter().map(num).collect();
        assert_eq!(c.len(), want.len(), "case {k}");
        for (i, (&a, &b)) in c.iter().zip(&want).enumerate() {
            assert!(
                (f64::from(a) - b).abs() <= 2e-6 * (1.0 + b.abs()),
                "case {k} cost {i}: {a} vs {b}"
            );
        }
        let m = match_image(&pred, &tgt, &cfg).unwrap();
        assert_eq!(m.queries, usizes(&case["query_ind"]), "case {k}: queries");
        assert_eq!(m.targets, usizes(&case["target_ind"]), "case {k}: targets");
    }
}
