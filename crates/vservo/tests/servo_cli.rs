#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers may panic

//! End-to-end tests of `vservo servo …`.

use std::process::{Command, Output};

fn vservo(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_vservo"))
        .args(args)
        .output()
        .expect("vservo runs")
}

fn json_lines(o: &Output) -> Vec<serde_json::Value> {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn four_points_converges_where_visp_does() {
    let lines = json_lines(&vservo(&[
        "servo",
        "four-points",
        "--until",
        "1e-6",
        "--json",
    ]));
    let summary = lines.last().unwrap();
    // ViSP 3.5's tutorial-ibvs-4pts first reaches ‖e‖ < 1e-6 at iteration 647 (fixture).
    assert_eq!(summary["first_converged"], 647);
    assert_eq!(
        lines.len() - 1,
        648,
        "one line per iteration, then the summary"
    );
    assert!(
        lines[0]["e"].as_array().unwrap().len() == 8
            && lines[0]["camera_twist"].as_array().unwrap().len() == 6
    );
    let desired = json_lines(&vservo(&[
        "servo",
        "four-points",
        "--interaction",
        "desired",
        "--until",
        "1e-6",
        "--json",
    ]));
    assert_eq!(desired.last().unwrap()["first_converged"], 667);
}

#[test]
fn arm_converges_and_plots() {
    let dir = std::env::temp_dir().join(format!("vservo-servo-{}", std::process::id()));
    let o = vservo(&[
        "servo",
        "arm",
        "--seed",
        "2",
        "--plot",
        dir.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("converged after"));
    for f in ["image_plane.png", "error.png", "velocity.png", "joints.png"] {
        assert!(dir.join(f).is_file(), "{f}");
    }
    let c = json_lines(&vservo(&["servo", "arm", "--runs", "5", "--json"]));
    assert_eq!(c[0]["converged"], 5);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_law_settings_are_rejected() {
    for args in [
        vec!["servo", "four-points", "--lambda", "-1"],
        vec!["servo", "four-points", "--adaptive", "4,nan,30"],
        vec![
            "servo",
            "four-points",
            "--cMo",
            "0,0,-1,0,0,0",
            "--iterations",
            "2",
        ],
        vec!["servo", "arm", "--q", "0,0,9,0,0,0"],
    ] {
        let o = vservo(&args);
        assert_eq!(
            o.status.code(),
            Some(2),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stdout)
        );
        let e = String::from_utf8_lossy(&o.stderr);
        assert_eq!(e.trim_end().lines().count(), 1, "{args:?}: {e}");
        assert!(!e.contains("panicked"));
    }
}
