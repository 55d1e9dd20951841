#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers may panic

//! End-to-end tests of `vservo plan …`.

use std::process::{Command, Output};

fn vservo(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_vservo"))
        .args(args)
        .output()
        .expect("vservo runs")
}

#[test]
fn trajectory_writes_the_figures_and_meets_the_optimum() {
    let dir = std::env::temp_dir().join(format!("vservo-plan-{}", std::process::id()));
    let o = vservo(&[
        "plan",
        "trajectory",
        "--seed",
        "3",
        "--out",
        dir.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let total = |k: &str| {
        v[k].as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .sum::<f64>()
    };
    assert!(
        total("after") <= total("before") + 1e-9,
        "optimised is never slower than the equal split"
    );
    assert!(
        v["gap_to_exact"].as_f64().unwrap().abs() < 0.005,
        "PSO within 0.5% of the exact optimum"
    );
    assert!(
        v["reference_ratio"].as_f64().unwrap() >= 1.0,
        "no 3-5-3 beats the time-optimal reference"
    );
    for f in ["trajectory.json", "route.png", "pso.png", "joints.png"] {
        assert!(dir.join(f).is_file(), "{f}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn small_dataset_csv_has_the_columns_and_metadata() {
    let dir = std::env::temp_dir().join(format!("vservo-plands-{}", std::process::id()));
    let f = dir.join("d.csv");
    let o = vservo(&[
        "plan",
        "dataset",
        "--trajectories",
        "6",
        "--seed",
        "1",
        "--out",
        f.to_str().unwrap(),
        "--joints",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&f).unwrap();
    assert!(text.starts_with('#'), "metadata as # comment lines");
    let header = text.lines().find(|l| !l.starts_with('#')).unwrap();
    assert!(
        header.starts_with("traj_id,step,t,x,y,z") && header.contains("q1"),
        "{header}"
    );
    let rows = text.lines().filter(|l| !l.starts_with('#')).count() - 1;
    // ≈ 280 rows per trajectory at the default speed scale (±15% over 1000 trajectories; a few
    // trajectories vary more).
    assert!(rows > 6 * 150 && rows < 6 * 450, "{rows} rows");
    let pq = dir.join("d.parquet");
    assert!(
        vservo(&[
            "plan",
            "dataset",
            "--trajectories",
            "2",
            "--out",
            pq.to_str().unwrap()
        ])
        .status
        .success()
    );
    assert_eq!(&std::fs::read(&pq).unwrap()[..4], b"PAR1");
    let bad = vservo(&[
        "plan",
        "dataset",
        "--trajectories",
        "0",
        "--out",
        f.to_str().unwrap(),
    ]);
    assert_eq!(bad.status.code(), Some(2));
    std::fs::remove_dir_all(&dir).unwrap();
}
