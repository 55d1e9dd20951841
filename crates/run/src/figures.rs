//! The run folder: `report.json`, `trace.json`, the PNG figures and the animation.
//!
//! Figures (crates/plot): `error.png` (true and measured RMS corner error, px, log scale),
//! `twist.png` (the commanded camera twist), `joints.png` (joint angles and velocities),
//! `image_paths.png` (the four corners in the image plane, with the desired corners),
//! `prediction.png` (predicted, measured and true target position per axis). `hand_side.png` is an
//! animated PNG of the hand view (desired box red, detection green) beside the side view.

use crate::closed_loop::{RunOutput, box_corners};
use crate::error::{Error, Result};
use crate::record::Trace;
use std::path::Path;
use vservo_plot::{Panel, Series, figure};

fn write_json<T: serde::Serialize>(path: &Path, v: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(v).map_err(|e| Error::Json {
        what: path.display().to_string(),
        source: e,
    })?;
    vservo_io::write_atomic(path, text.as_bytes())?;
    Ok(())
}

/// Writes the run folder `dir` (created if needed): report, trace, figures and, when the run kept
/// frames, the animation. Returns the files written.
pub fn write_run(out: &RunOutput, dir: &Path) -> Result<Vec<std::path::PathBuf>> {
    std::fs::create_dir_all(dir).map_err(|e| Error::Io {
        path: dir.to_path_buf(),
        source: e,
    })?;
    let mut files = Vec::new();
    let p = dir.join("report.json");
    write_json(&p, &out.report)?;
    files.push(p);
    let p = dir.join("trace.json");
    write_json(&p, &out.trace)?;
    files.push(p);
    files.extend(write_figures(out, dir)?);
    if !out.animation.is_empty() {
        let p = dir.join("hand_side.png");
        let (w, h) = out.animation_size;
        let fps = (30 / out.animation_every.max(1)).max(1) as u16;
        vservo_sim::output::write_apng(&p, w, h, &out.animation, fps)?;
        files.push(p);
    }
    Ok(files)
}

/// Writes the PNG figures of a run into `dir`: the corner error, the camera twist, the joints,
/// the corners' paths in the image and the target's predicted position.
pub fn write_figures(out: &RunOutput, dir: &Path) -> Result<Vec<std::path::PathBuf>> {
    let tr = &out.trace;
    let r = &out.report;
    let title = format!(
        "{} · seed {} · {} · predictor {} · latency {}",
        r.scenario, r.seed, r.detector, r.predictor, r.latency_frames
    );
    let figures = [
        ("error.png", vec![error_panel(tr)], 1, (900, 420)),
        ("twist.png", twist_panels(tr), 2, (600, 400)),
        ("joints.png", joint_panels(tr), 2, (600, 400)),
        (
            "image_paths.png",
            vec![image_path_panel(tr, &r.desired_box_px)],
            1,
            (700, 560),
        ),
        ("prediction.png", prediction_panels(tr), 3, (520, 380)),
    ];
    let mut files = Vec::new();
    for (name, panels, columns, size) in figures {
        let p = dir.join(name);
        figure(&p, &title, &panels, columns, size)?;
        files.push(p);
    }
    Ok(files)
}

/// The RMS corner error of the true box and of the features the law used (log scale).
fn error_panel(tr: &Trace) -> Panel {
    let truth: Vec<(f64, f64)> = tr
        .frames
        .iter()
        .filter_map(|f| f.error_px.map(|e| (f.t, e.max(1e-3))))
        .collect();
    let measured: Vec<(f64, f64)> = tr
        .control
        .iter()
        .filter_map(|c| {
            c.features
                .as_ref()
                .and_then(|f| f.error_px)
                .map(|e| (c.t, e.max(1e-3)))
        })
        .collect();
    Panel::new("RMS corner error", "t (s)", "px")
        .with(Series::line("true box", truth))
        .with(Series::line("features used by the law", measured))
        .log_y()
}

/// The commanded camera twist: translation and rotation.
fn twist_panels(tr: &Trace) -> Vec<Panel> {
    let names = ["vx", "vy", "vz", "ωx", "ωy", "ωz"];
    let mut lin = Panel::new("camera translation", "t (s)", "m/s");
    let mut ang = Panel::new("camera rotation", "t (s)", "rad/s");
    for (i, n) in names.iter().enumerate() {
        let s = Series::line(
            *n,
            tr.control
                .iter()
                .map(|c| (c.t, c.camera_twist[i]))
                .collect(),
        );
        if i < 3 {
            lin = lin.with(s);
        } else {
            ang = ang.with(s);
        }
    }
    vec![lin, ang]
}

/// Joint angles and commanded joint velocities.
fn joint_panels(tr: &Trace) -> Vec<Panel> {
    let mut qp = Panel::new("joint angles", "t (s)", "rad");
    let mut vp = Panel::new("joint velocities (commanded)", "t (s)", "rad/s");
    for j in 0..6 {
        qp = qp.with(Series::line(
            format!("q{}", j + 1),
            tr.control
                .iter()
                .filter_map(|c| c.joints.as_ref().map(|x| (c.t, x.q[j])))
                .collect(),
        ));
        vp = vp.with(Series::line(
            format!("q̇{}", j + 1),
            tr.control
                .iter()
                .filter_map(|c| c.joints.as_ref().map(|x| (c.t, x.q_dot[j])))
                .collect(),
        ));
    }
    vec![qp, vp]
}

/// The four corners' paths in the image and the desired corners.
fn image_path_panel(tr: &Trace, desired_box_px: &[f64; 4]) -> Panel {
    let mut ip = Panel::new("corners in the image", "u (px)", "v (px)")
        .equal_axes()
        .flip_y();
    for k in 0..4 {
        ip = ip.with(Series::path(
            format!("P{k}"),
            tr.control
                .iter()
                .filter_map(|c| {
                    c.features
                        .as_ref()
                        .map(|f| (f.pixels[k][0], f.pixels[k][1]))
                })
                .collect(),
        ));
    }
    let d = box_corners(desired_box_px);
    ip.with(Series::points(
        "desired",
        d.iter().map(|p| (p[0], p[1])).collect(),
    ))
}

/// The target's true, measured and predicted position, per axis.
fn prediction_panels(tr: &Trace) -> Vec<Panel> {
    let mut panels = Vec::new();
    for (i, a) in ["x", "y", "z"].iter().enumerate() {
        let mut pn = Panel::new(format!("target {a}"), "t (s)", "m");
        pn = pn.with(Series::line(
            "true (object frame)",
            tr.frames.iter().map(|f| (f.t, f.true_target[i])).collect(),
        ));
        pn = pn.with(Series::points(
            "measured",
            tr.frames
                .iter()
                .filter_map(|f| f.estimated_target.map(|e| (f.t, e[i])))
                .collect(),
        ));
        let pred: Vec<(f64, f64)> = tr
            .control
            .iter()
            .filter_map(|c| {
                c.target
                    .as_ref()
                    .and_then(|x| x.predicted_target)
                    .map(|e| (c.t, e[i]))
            })
            .collect();
        if !pred.is_empty() {
            pn = pn.with(Series::line("predicted (now)", pred));
        }
        panels.push(pn);
    }
    panels
}

/// Runs `spec` and writes its folder `dir` (the one call behind `vservo run`); `progress` gets
/// the simulated time and the duration.
pub fn run_to_folder(
    spec: &crate::closed_loop::RunSpec,
    dir: &Path,
    progress: &mut dyn FnMut(f64, f64),
) -> Result<(crate::report::Report, Vec<std::path::PathBuf>)> {
    run_to_folder_observed(spec, dir, progress, &mut crate::observer::NoObserver)
}

/// [`run_to_folder`] with an [`Observer`](crate::observer::Observer) of every hand-camera frame.
pub fn run_to_folder_observed(
    spec: &crate::closed_loop::RunSpec,
    dir: &Path,
    progress: &mut dyn FnMut(f64, f64),
    observer: &mut dyn crate::observer::Observer,
) -> Result<(crate::report::Report, Vec<std::path::PathBuf>)> {
    let out = crate::closed_loop::run_observed(spec, None, progress, observer)?;
    let files = write_run(&out, dir)?;
    Ok((out.report, files))
}
