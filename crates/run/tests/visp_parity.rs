//! ViSP parity: vservo replays the six reference runs of `tools/visp/ibvs_4pts.cpp` (ViSP 3.5,
//! `tutorial-ibvs-4pts`) and matches, at every iteration, the error `e`, the features `s`, the
//! law's twist `v`, the applied (saturated) twist `vs`, the gain, the camera pose, and the first
//! iteration with `‖e‖ < 1e-6`, to 1e-9.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

use std::collections::HashMap;
use std::path::PathBuf;
use vservo_run::experiments::four_points::{VispVariant, run_four_points};

const TOL: f64 = 1e-9;

struct Fixture {
    header: String,
    columns: HashMap<String, usize>,
    rows: Vec<Vec<f64>>,
}

impl Fixture {
    fn load(name: &str) -> Self {
        let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures")
            .join(format!("visp_ibvs_4pts_{name}.csv"));
        let text = std::fs::read_to_string(&path).unwrap();
        let mut lines = text.lines();
        let header = lines.next().unwrap().to_owned();
        assert!(header.starts_with('#'));
        let columns = lines
            .next()
            .unwrap()
            .split(',')
            .enumerate()
            .map(|(i, c)| (c.to_owned(), i))
            .collect();
        let rows = lines
            .filter(|l| !l.trim().is_empty())
            .map(|l| l.split(',').map(|x| x.parse::<f64>().unwrap()).collect())
            .collect();
        Self {
            header,
            columns,
            rows,
        }
    }

    fn get(&self, row: usize, col: &str) -> f64 {
        self.rows[row][self.columns[col]]
    }

    fn header_value(&self, key: &str) -> String {
        self.header
            .split(';')
            .find_map(|part| part.trim().strip_prefix(&format!("{key}=")))
            .unwrap()
            .trim()
            .to_owned()
    }
}

fn check(variant: VispVariant) {
    let fx = Fixture::load(variant.name());
    let run = run_four_points(&variant.config()).unwrap();
    assert_eq!(
        run.records.len(),
        fx.rows.len(),
        "{variant:?}: iteration count"
    );
    let mut worst: f64 = 0.0;
    for (k, r) in run.records.iter().enumerate() {
        let mut cmp = |what: &str, ours: f64, col: &str| {
            let theirs = fx.get(k, col);
            let d = (ours - theirs).abs();
            worst = worst.max(d);
            assert!(
                d <= TOL,
                "{variant:?} iteration {k}: {what} ({col}) vservo {ours:.17e} vs ViSP {theirs:.17e}"
            );
        };
        assert_eq!(fx.get(k, "iter") as usize, k);
        cmp("t", r.t, "t");
        let (f, law) = (r.features.as_ref().unwrap(), r.law.as_ref().unwrap());
        let (sat, cam) = (r.saturation.as_ref().unwrap(), r.camera.as_ref().unwrap());
        for i in 0..8 {
            cmp("error", f.e[i], &format!("e{i}"));
        }
        for i in 0..4 {
            cmp("feature x", f.s[2 * i], &format!("x{i}"));
            cmp("feature y", f.s[2 * i + 1], &format!("y{i}"));
        }
        for i in 0..6 {
            cmp("law velocity", r.camera_twist[i], &format!("v{i}"));
            cmp(
                "applied velocity",
                sat.camera_twist_applied[i],
                &format!("vs{i}"),
            );
        }
        cmp("‖e‖", f.norm_e, "norm_e");
        cmp("gain", law.lambda, "lambda");
        for (i, axis) in ["x", "y", "z"].iter().enumerate() {
            cmp("camera position", cam.w_t_c[i], &format!("wMc_t{axis}"));
            cmp("camera θu", cam.w_tu_c[i], &format!("wMc_tu{axis}"));
        }
    }
    // ‖e‖ < 1e-6 is first reached at the same iteration, per the header and per the column.
    let visp_first: i64 = fx
        .header_value("first_iter_norm_e_below_1e-6")
        .parse()
        .unwrap();
    let column_first = (0..fx.rows.len()).find(|&k| fx.get(k, "norm_e") < 1e-6);
    assert_eq!(column_first.map(|k| k as i64), Some(visp_first));
    assert_eq!(
        run.first_converged.map(|k| k as i64),
        Some(visp_first),
        "{variant:?}"
    );
    let visp_saturated: usize = fx.header_value("saturated_iters").parse().unwrap();
    assert_eq!(run.saturated_iterations, visp_saturated, "{variant:?}");
    eprintln!("{variant:?}: worst deviation {worst:.2e}, converged at {visp_first}");
}

#[test]
fn parity_current() {
    check(VispVariant::Current);
}
#[test]
fn parity_desired() {
    check(VispVariant::Desired);
}
#[test]
fn parity_mean() {
    check(VispVariant::Mean);
}
#[test]
fn parity_continuous() {
    check(VispVariant::Continuous);
}
#[test]
fn parity_adaptive() {
    check(VispVariant::Adaptive);
}
#[test]
fn parity_saturated() {
    check(VispVariant::Saturated);
}
