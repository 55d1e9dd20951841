#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers may panic
//! End-to-end tests of `vservo robot …`: real output, real files, one-line errors with exit 2.

use std::process::{Command, Output};

fn vservo(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_vservo"))
        .args(args)
        .output()
        .expect("vservo runs")
}

fn json(args: &[&str]) -> serde_json::Value {
    let o = vservo(args);
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).expect("one JSON document")
}

fn fails_cleanly(args: &[&str], needle: &str) {
    let o = vservo(args);
    assert_eq!(o.status.code(), Some(2), "{args:?} should exit 2");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(needle),
        "{args:?}: stderr `{err}` lacks `{needle}`"
    );
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
}

#[test]
fn fk_of_zero_is_the_corrected_flange() {
    let v = json(&["robot", "fk", "--q", "0,0,0,0,0,0", "--json"]);
    let p: Vec<f64> = v["pose"]["position"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert!(
        (p[0] - 1.084).abs() < 1e-12 && p[1].abs() < 1e-12 && (p[2] - 1.43).abs() < 1e-12,
        "{p:?}"
    );
    let v = json(&[
        "robot",
        "fk",
        "--q",
        "0,0,0,0,0,0",
        "--d6",
        "0.124",
        "--json",
    ]);
    assert!((v["pose"]["position"][0].as_f64().unwrap() - 1.104).abs() < 1e-12);
    let v = json(&[
        "robot",
        "fk",
        "--q",
        "0,0,0,0,90,0",
        "--deg",
        "--frame",
        "camera",
        "--links",
        "--json",
    ]);
    assert_eq!(v["links"].as_array().unwrap().len(), 6);
}

#[test]
fn jacobian_rows_and_measures() {
    let v = json(&[
        "robot",
        "jacobian",
        "--q",
        "0.1,0.2,0.3,0.4,0.5,0.6",
        "--json",
    ]);
    let j = v["jacobian"].as_array().unwrap();
    assert_eq!(j.len(), 6);
    // Row wz, column q1: joint 1 turns about the base z axis.
    assert!((j[5][0].as_f64().unwrap() - 1.0).abs() < 1e-12);
    assert!(v["manipulability"].as_f64().unwrap() > 0.0);
    // At the straight wrist the condition number is infinite: reported as null.
    let v = json(&["robot", "jacobian", "--q", "0,0,0,0,0,0", "--json"]);
    assert!(v["condition_number"].is_null() || v["condition_number"].as_f64().unwrap() > 1e12);
}

#[test]
fn ik_round_trip_through_the_cli() {
    let q = "0.3,-0.4,0.6,1.0,-0.8,2.0";
    let fk = json(&["robot", "fk", "--q", q, "--json"]);
    let p = &fk["pose"];
    let pose = format!(
        "{},{},{},{},{},{}",
        p["position"][0], p["position"][1], p["position"][2], p["tu"][0], p["tu"][1], p["tu"][2]
    );
    let all = json(&["robot", "ik", "--pose", &pose, "--all", "--json"]);
    let sols = all["solutions"].as_array().unwrap();
    assert!(sols.len() >= 4);
    for s in sols {
        assert!(s["position_residual"].as_f64().unwrap() < 1e-10);
    }
    let near = json(&[
        "robot",
        "ik",
        "--pose",
        &pose,
        "--seed",
        "0.3,-0.4,0.6,1.0,-0.8,2.0",
        "--json",
    ]);
    let got: Vec<f64> = near["solutions"][0]["q"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let want = [0.3, -0.4, 0.6, 1.0, -0.8, 2.0];
    for (g, w) in got.iter().zip(want) {
        assert!((g - w).abs() < 1e-9, "{got:?}");
    }
    let num = json(&[
        "robot",
        "ik",
        "--pose",
        &pose,
        "--seed",
        "0.2,-0.3,0.5,0.9,-0.7,1.9",
        "--numeric",
        "--json",
    ]);
    assert_eq!(num["solver"], "levenberg-marquardt");
    assert!(num["solutions"][0]["position_residual"].as_f64().unwrap() < 1e-9);
}

#[test]
fn workspace_writes_every_file() {
    let dir = std::env::temp_dir().join(format!("vservo-ws-{}", std::process::id()));
    let d = dir.to_str().unwrap();
    let v = json(&[
        "robot",
        "workspace",
        "--samples",
        "5000",
        "--seed",
        "1",
        "--out",
        d,
        "--json",
    ]);
    assert!(v["max_reach"].as_f64().unwrap() > 1.5);
    for f in [
        "workspace.csv",
        "workspace.ply",
        "workspace.png",
        "workspace.json",
    ] {
        assert!(dir.join(f).metadata().unwrap().len() > 100, "{f}");
    }
    assert_eq!(
        std::fs::read_to_string(dir.join("workspace.csv"))
            .unwrap()
            .lines()
            .count(),
        5001
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn urdf_export_loads_back() {
    let dir = std::env::temp_dir().join(format!("vservo-urdf-{}", std::process::id()));
    let f = dir.join("er20.urdf");
    let o = vservo(&["robot", "urdf", "--out", f.to_str().unwrap()]);
    assert!(o.status.success());
    let a = json(&["robot", "fk", "--q", "0.1,0.2,0.3,0.4,0.5,0.6", "--json"]);
    let b = json(&[
        "robot",
        "fk",
        "--q",
        "0.1,0.2,0.3,0.4,0.5,0.6",
        "--robot",
        f.to_str().unwrap(),
        "--json",
    ]);
    for i in 0..3 {
        let (x, y) = (
            a["pose"]["position"][i].as_f64().unwrap(),
            b["pose"]["position"][i].as_f64().unwrap(),
        );
        assert!((x - y).abs() < 1e-12);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_input_is_one_line_and_exit_2() {
    fails_cleanly(&["robot", "fk", "--q", "0,0,nan,0,0,0"], "finite");
    fails_cleanly(&["robot", "fk", "--q", "0,0,0"], "needs 6");
    fails_cleanly(&["robot", "fk", "--q", "0,0,3,0,0,0"], "joint 3");
    fails_cleanly(
        &[
            "robot",
            "fk",
            "--q",
            "0,0,0,0,0,0",
            "--robot",
            "/no/such.urdf",
        ],
        "/no/such.urdf",
    );
    fails_cleanly(
        &["robot", "fk", "--q", "0,0,0,0,0,0", "--robot", "kuka"],
        "unknown robot preset",
    );
    fails_cleanly(&["robot", "ik", "--pose", "3,0,1,0,0,0"], "unreachable");
    fails_cleanly(
        &["robot", "ik", "--pose", "0,0,0.3,3.14159265,0,0"],
        "joint limit",
    );
    fails_cleanly(
        &["robot", "fk", "--q", "0,0,0,0,0,0", "--d6", "-1"],
        "non-negative",
    );
    fails_cleanly(
        &["robot", "workspace", "--samples", "0", "--out", "/tmp/x"],
        "at least 1",
    );
    let bad = std::env::temp_dir().join(format!("vservo-bad-{}.urdf", std::process::id()));
    std::fs::write(&bad, "<robot name='x'><link name=").unwrap();
    fails_cleanly(
        &[
            "robot",
            "fk",
            "--q",
            "0,0,0,0,0,0",
            "--robot",
            bad.to_str().unwrap(),
        ],
        "URDF",
    );
    std::fs::remove_file(&bad).unwrap();
}

#[test]
fn help_teaches() {
    let o = vservo(&["robot", "ik", "--help"]);
    let h = String::from_utf8_lossy(&o.stdout);
    assert!(
        h.contains("θu") && h.contains("--all") && h.contains("Example"),
        "{h}"
    );
}
