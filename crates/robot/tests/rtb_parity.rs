#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers may panic
//! FK, Jacobians, link frames and manipulability against Peter Corke's roboticstoolbox-python
//! (DHRobot with the same corrected table). The fixture comes from `tools/rtb/make_fixture.sh`.

use serde_json::Value;
use vservo_robot::{Chain, Frame, math::JointVec};

fn matrix(v: &Value) -> Vec<Vec<f64>> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect()
        })
        .collect()
}

fn assert_close(what: &str, name: &str, ours: impl Fn(usize, usize) -> f64, theirs: &[Vec<f64>]) {
    for (i, row) in theirs.iter().enumerate() {
        for (j, &t) in row.iter().enumerate() {
            let o = ours(i, j);
            assert!(
                (o - t).abs() <= 1e-12,
                "{name}: {what}[{i}][{j}] = {o:e}, roboticstoolbox {t:e}"
            );
        }
    }
}

#[test]
fn fk_jacobians_and_frames_equal_roboticstoolbox() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/rtb_er20.json"
    ))
    .unwrap();
    let fixture: Value = serde_json::from_str(&text).unwrap();
    let chain = Chain::er20_1780(0.104).unwrap();
    let samples = fixture["samples"].as_array().unwrap();
    assert!(samples.len() >= 20);
    for s in samples {
        let name = s["name"].as_str().unwrap();
        let q: Vec<f64> = s["q"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        let q = JointVec::from_column_slice(&q);
        let t = chain.fk(&q).to_homogeneous();
        assert_close("T", name, |i, j| t[(i, j)], &matrix(&s["T"]));
        let j0 = chain.jacobian(&q);
        assert_close("J0", name, |i, j| j0[(i, j)], &matrix(&s["J0"]));
        let je = chain.jacobian_local(&q, Frame::Flange);
        assert_close("Je", name, |i, j| je[(i, j)], &matrix(&s["Je"]));
        let links = chain.fk_links(&q);
        for (k, f) in s["frames"].as_array().unwrap().iter().enumerate() {
            let m = links[k].to_homogeneous();
            assert_close(
                &format!("frame {}", k + 1),
                name,
                |i, j| m[(i, j)],
                &matrix(f),
            );
        }
        let w = s["manipulability"].as_f64().unwrap();
        assert!(
            (chain.manipulability(&q) - w).abs() < 1e-12,
            "{name}: manipulability {} vs {w}",
            chain.manipulability(&q)
        );
    }
}
