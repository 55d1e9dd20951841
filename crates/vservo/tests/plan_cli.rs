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

/// The header names and the numeric rows of a dataset CSV, read as a plain CSV reader does:
/// the first line is the header, every other line a row (a comment line fails).
fn read_csv(text: &str) -> (Vec<String>, Vec<Vec<f64>>) {
    let mut lines = text.lines();
    let names: Vec<String> = lines
        .next()
        .unwrap()
        .split(',')
        .map(str::to_owned)
        .collect();
    let rows: Vec<Vec<f64>> = lines
        .map(|l| {
            let r: Vec<f64> = l.split(',').map(|v| v.parse().unwrap()).collect();
            assert_eq!(r.len(), names.len(), "{l}");
            r
        })
        .collect();
    (names, rows)
}

/// The row count in `wrote N rows of …`.
fn reported_rows(o: &Output) -> usize {
    let out = String::from_utf8_lossy(&o.stdout);
    let after = out.split("wrote ").nth(1).unwrap();
    after.split_whitespace().next().unwrap().parse().unwrap()
}

#[test]
fn dataset_parquet_reads_back_with_the_csv_rows_and_columns() {
    use parquet::file::reader::{FileReader, SerializedFileReader};
    use parquet::record::Field;
    let dir = std::env::temp_dir().join(format!("vservo-planpq-{}", std::process::id()));
    let (csv, pq) = (dir.join("d.csv"), dir.join("d.parquet"));
    for f in [&csv, &pq] {
        let o = vservo(&[
            "plan",
            "dataset",
            "--trajectories",
            "3",
            "--seed",
            "4",
            "--out",
            f.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let (names, rows) = read_csv(&std::fs::read_to_string(&csv).unwrap());
    let reader = SerializedFileReader::new(std::fs::File::open(&pq).unwrap()).unwrap();
    let meta = reader.metadata().file_metadata();
    assert_eq!(meta.num_rows() as usize, rows.len(), "same rows as the CSV");
    let pq_names: Vec<String> = meta
        .schema_descr()
        .columns()
        .iter()
        .map(|c| c.name().to_owned())
        .collect();
    assert_eq!(pq_names, names, "same columns, same order");
    // Every value equals the CSV's (the CSV prints shortest round-trip decimals).
    let mut n = 0;
    for (row, want) in reader.get_row_iter(None).unwrap().zip(&rows) {
        let row = row.unwrap();
        for ((_, field), w) in row.get_column_iter().zip(want) {
            let v = match field {
                Field::Long(v) => *v as f64,
                Field::Int(v) => f64::from(*v),
                Field::ULong(v) => *v as f64,
                Field::UInt(v) => f64::from(*v),
                Field::Double(v) => *v,
                Field::Float(v) => f64::from(*v),
                other => panic!("unexpected column type {other:?}"),
            };
            assert!((v - w).abs() <= 1e-12 * w.abs().max(1.0), "{v} vs {w}");
        }
        n += 1;
    }
    assert_eq!(n, rows.len());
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
    assert!(
        text.starts_with("traj_id,"),
        "plain CSV: the header row first"
    );
    assert!(dir.join("d.csv.json").is_file(), "metadata in the sidecar");
    let header = text.lines().next().unwrap();
    assert!(
        header.starts_with("traj_id,step,t,x,y,z") && header.contains("q1"),
        "{header}"
    );
    let (names, rows) = read_csv(&text);
    assert_eq!(
        rows.len(),
        reported_rows(&o),
        "the CSV holds the rows the CLI reports"
    );
    // Each trajectory is one run of steps 0, 1, 2, … with t = step · dt, trajectories in order.
    let col = |n: &str| names.iter().position(|c| c == n).unwrap();
    let (id, step, t) = (col("traj_id"), col("step"), col("t"));
    let mut expect = (0.0, 0.0);
    for r in &rows {
        if r[step] == 0.0 && r[id] != expect.0 {
            assert_eq!(r[id], expect.0 + 1.0, "trajectories follow each other");
            expect = (r[id], 0.0);
        }
        assert_eq!((r[id], r[step]), expect, "contiguous steps");
        expect.1 += 1.0;
    }
    assert_eq!(expect.0, 5.0, "6 trajectories");
    let dt = rows[1][t] - rows[0][t];
    assert!(dt > 0.0);
    for r in &rows {
        assert!((r[t] - r[step] * dt).abs() < 1e-9, "t = step · dt");
    }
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
