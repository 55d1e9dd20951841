//! The PNG figures of the geometric experiments, drawn from their [`StepRecord`]s (the paper's
//! Figs. 18-20 style: image-plane paths, error norm, camera velocity, and for the arm its
//! joints and the camera Jacobian's condition number).
//!
//! Files: `image_plane.png` (each point's path, ○ start, × end), `error.png` (`‖e‖₂`, log
//! scale), `velocity.png` (the commanded camera twist), and, when the records carry joints,
//! `joints.png` (angles, velocities and, with the arm's safety stages, κ(c_J)).

use std::path::{Path, PathBuf};

use vservo_plot::{Panel, Series, figure};

use crate::error::{Error, Result};
use crate::record::StepRecord;

/// Draws the experiment figures of `records` into `dir` (created if needed); `what` names the
/// set-up in the titles. Returns the files written.
pub fn write_step_figures(dir: &Path, records: &[StepRecord], what: &str) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(|e| Error::Io {
        path: dir.to_path_buf(),
        source: e,
    })?;
    let mut files = Vec::new();
    let feats: Vec<_> = records
        .iter()
        .filter_map(|r| r.features.as_ref().map(|f| (r.t, f)))
        .collect();
    let n_points = feats.first().map_or(0, |(_, f)| f.pixels.len());
    let mut image = Panel::new(
        "image-plane trajectories (○ start, × end)",
        "u (px)",
        "v (px)",
    )
    .equal_axes()
    .flip_y();
    for k in 0..n_points {
        image = image.with(Series::path(
            format!("point {k}"),
            feats
                .iter()
                .filter_map(|(_, f)| f.pixels.get(k).map(|p| (p[0], p[1])))
                .collect(),
        ));
    }
    let p = dir.join("image_plane.png");
    figure(
        &p,
        &format!("IBVS, {what}: image plane"),
        &[image],
        1,
        (720, 560),
    )?;
    files.push(p);
    let err = Panel::new("‖e‖ (log scale)", "t (s)", "‖e‖")
        .with(Series::line(
            "‖e‖",
            feats.iter().map(|(t, f)| (*t, f.norm_e)).collect(),
        ))
        .log_y();
    let p = dir.join("error.png");
    figure(
        &p,
        &format!("IBVS, {what}: error norm"),
        &[err],
        1,
        (720, 420),
    )?;
    files.push(p);
    let names = [
        "vx (m/s)",
        "vy (m/s)",
        "vz (m/s)",
        "ωx (rad/s)",
        "ωy (rad/s)",
        "ωz (rad/s)",
    ];
    let mut lin = Panel::new("translational velocity", "t (s)", "m/s");
    let mut ang = Panel::new("rotational velocity", "t (s)", "rad/s");
    for (k, name) in names.iter().enumerate() {
        let series = Series::line(
            *name,
            records.iter().map(|r| (r.t, r.camera_twist[k])).collect(),
        );
        if k < 3 {
            lin = lin.with(series);
        } else {
            ang = ang.with(series);
        }
    }
    let p = dir.join("velocity.png");
    figure(
        &p,
        &format!("IBVS, {what}: camera velocity"),
        &[lin, ang],
        2,
        (640, 420),
    )?;
    files.push(p);
    let joints: Vec<_> = records
        .iter()
        .filter_map(|r| r.joints.as_ref().map(|j| (r.t, j)))
        .collect();
    if !joints.is_empty() {
        let mut q = Panel::new("joint positions", "t (s)", "rad");
        let mut qd = Panel::new("joint velocities", "t (s)", "rad/s");
        for k in 0..6 {
            q = q.with(Series::line(
                format!("q{}", k + 1),
                joints.iter().map(|(t, j)| (*t, j.q[k])).collect(),
            ));
            qd = qd.with(Series::line(
                format!("q̇{}", k + 1),
                joints.iter().map(|(t, j)| (*t, j.q_dot[k])).collect(),
            ));
        }
        let mut panels = vec![q, qd];
        let kappa: Vec<(f64, f64)> = joints
            .iter()
            .filter_map(|(t, j)| j.stages.as_ref().map(|s| (*t, s.condition)))
            .collect();
        if !kappa.is_empty() {
            panels.push(
                Panel::new("condition number of the camera Jacobian", "t (s)", "κ")
                    .with(Series::line("κ(J)", kappa)),
            );
        }
        let p = dir.join("joints.png");
        let n = panels.len();
        figure(&p, &format!("IBVS, {what}: joints"), &panels, n, (560, 420))?;
        files.push(p);
    }
    Ok(files)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::experiments::four_points::{FourPointsConfig, run_four_points};

    #[test]
    fn the_four_point_replay_draws_its_three_figures_and_no_joints() {
        let run = run_four_points(&FourPointsConfig::default()).unwrap();
        let dir = std::env::temp_dir().join(format!("vservo-step-figs-{}", std::process::id()));
        let files = write_step_figures(&dir, &run.records, "test").unwrap();
        let names: Vec<_> = files
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, ["image_plane.png", "error.png", "velocity.png"]);
        // (file, size: panels × panel size plus the 40 px title, series drawn in its panels)
        let want = [(720, 600, 4), (720, 460, 1), (1280, 460, 3)];
        for (f, (w, h, series)) in files.iter().zip(want) {
            let img = image::open(f).unwrap().to_rgb8();
            assert_eq!(img.dimensions(), (w, h), "{}", f.display());
            // Each series' colour covers more than its legend swatch (19 × 3 px per panel):
            // a 2 px line across a panel several hundred pixels wide.
            for i in 0..series {
                let c = vservo_plot::palette(i);
                let n = img.pixels().filter(|p| p.0 == [c.0, c.1, c.2]).count();
                assert!(n > 300, "{}: {n} pixels of series {i}", f.display());
            }
        }
        std::fs::remove_dir_all(&dir).ok();
    }
}
