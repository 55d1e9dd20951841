//! The planner's figures: the paper's Figs. 35-37 for one planned trajectory, drawn with
//! `vservo-plot`, written with the trajectory itself as one folder.

use crate::error::Result;
use crate::plan::{PlannedTrajectory, Samples};
use std::path::Path;
use vservo_plot::{Panel, Series, Series3, Style, figure, projection_panels};
use vservo_robot::math::{JointVec, Vec3};

fn joint_panels(samples: &Samples, title: &str) -> [Panel; 3] {
    let mut p = Panel::new(format!("position, {title}"), "t (s)", "q (rad)");
    let mut v = Panel::new(format!("velocity, {title}"), "t (s)", "q̇ (rad/s)");
    let mut a = Panel::new(format!("acceleration, {title}"), "t (s)", "q̈ (rad/s²)");
    for k in 0..6 {
        let col = |x: &[JointVec]| {
            samples
                .t
                .iter()
                .zip(x)
                .map(|(t, q)| (*t, q[k]))
                .collect::<Vec<_>>()
        };
        p = p.with(Series::line(format!("q{}", k + 1), col(&samples.q)));
        v = v.with(Series::line(format!("q{}", k + 1), col(&samples.qd)));
        a = a.with(Series::line(format!("q{}", k + 1), col(&samples.qdd)));
    }
    [p, v, a]
}

/// The files of a trajectory folder ([`write_trajectory_folder`]).
pub const TRAJECTORY_FILES: [&str; 4] = ["trajectory.json", "route.png", "pso.png", "joints.png"];

/// A planned trajectory's folder: `trajectory.json` (the [`PlannedTrajectory`]) and the
/// paper's Figs. 35-37, `route.png` (the flange route in three projections), `pso.png` (the
/// swarm's best cost per iteration, when PSO timed it) and `joints.png` (positions, velocities
/// and accelerations with the equal split and optimised); each file written atomically.
pub fn write_trajectory_folder(dir: &Path, plan: &PlannedTrajectory) -> Result<()> {
    vservo_io::write_atomic(
        &dir.join("trajectory.json"),
        serde_json::to_string_pretty(plan)?.as_bytes(),
    )?;
    let as_array = |v: &[Vec3]| v.iter().map(|p| [p.x, p.y, p.z]).collect::<Vec<_>>();
    let panels = projection_panels(
        &[
            Series3 {
                name: "route".into(),
                points: as_array(&plan.route),
                style: Style::Line,
            },
            Series3 {
                name: "start, vias, end".into(),
                points: as_array(&plan.waypoint_positions),
                style: Style::Points,
            },
        ],
        "m",
    );
    figure(
        &dir.join("route.png"),
        "Planned flange route (Fig. 35)",
        &panels,
        3,
        (480, 460),
    )?;
    if let Some(pso) = &plan.pso {
        let hist = Panel::new(
            "best cost per iteration",
            "iteration",
            "best cost (s, penalised)",
        )
        .with(Series::line(
            "gbest",
            pso.history
                .iter()
                .enumerate()
                .map(|(i, c)| (i as f64, *c))
                .collect(),
        ));
        figure(
            &dir.join("pso.png"),
            "PSO best-cost history (Fig. 36)",
            &[hist],
            1,
            (720, 420),
        )?;
    }
    let before = joint_panels(&plan.before_samples, "equal split");
    let after = joint_panels(&plan.after_samples, "optimised");
    let grid: Vec<Panel> = before
        .into_iter()
        .zip(after)
        .flat_map(|(b, a)| [b, a])
        .collect();
    figure(
        &dir.join("joints.png"),
        "Joints before and after optimisation (Fig. 37)",
        &grid,
        2,
        (620, 360),
    )?;
    Ok(())
}
