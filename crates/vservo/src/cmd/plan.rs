//! `vservo plan …`: 3-5-3 trajectories with PSO-timed segments, and the trajectory dataset.

use crate::args::positive;
use crate::out;
use anyhow::bail;
use clap::{Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use vservo_plan::dataset::{self, DatasetConfig};
use vservo_plan::figures::{TRAJECTORY_FILES, write_trajectory_folder};
use vservo_plan::plan::{PlanConfig, Solver};
use vservo_plan::pso::PsoConfig;
use vservo_robot::Chain;

/// Who sets the segment durations.
#[derive(Copy, Clone, Debug, ValueEnum)]
pub enum SolverArg {
    /// The paper's particle swarm (Table 7).
    Pso,
    /// The exact 2-D search over duration ratios.
    Ratio,
}

impl From<SolverArg> for Solver {
    fn from(s: SolverArg) -> Self {
        match s {
            SolverArg::Pso => Solver::Pso,
            SolverArg::Ratio => Solver::RatioSearch,
        }
    }
}

/// `vservo plan` subcommands.
#[derive(Subcommand)]
pub enum PlanCommand {
    /// Plans one random 3-5-3 trajectory (start, two vias, end) and draws the paper's
    /// Figs. 35-37: the route, the PSO best-cost history, joints before and after optimisation.
    ///
    /// Example: vservo plan trajectory --seed 7 --out out/traj
    Trajectory {
        /// Random seed of the waypoints and of the swarm.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output folder: trajectory.json, route.png, pso.png, joints.png.
        #[arg(long)]
        out: PathBuf,
        /// Duration solver.
        #[arg(long, value_enum, default_value = "pso")]
        solver: SolverArg,
        /// PSO with Table 7's c1 = c2 = 4 as printed (outside the stable region; default 2).
        #[arg(long)]
        table7_as_printed: bool,
        /// Scale of the joint speed limits (accelerations by its square), in (0, 1].
        #[arg(long, default_value_t = 1.0, value_parser = positive)]
        speed_scale: f64,
        /// Flange offset d6 (m).
        #[arg(long, default_value_t = 0.104, value_parser = positive)]
        d6: f64,
        /// Print the summary as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Generates the motion-prediction dataset: N random trajectories sampled every 0.05 s.
    ///
    /// Columns traj_id, step, t, x, y, z (flange, m; with --joints also q, q̇, q̈). The default
    /// (1000 trajectories, speed scale 0.4) gives about 280,000 rows, as the paper's.
    /// Example: vservo plan dataset --trajectories 1000 --seed 0 --out data/traj.parquet
    Dataset {
        /// Number of trajectories.
        #[arg(long, default_value_t = 1000)]
        trajectories: usize,
        /// Random seed (identical output for any thread count).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output file: .parquet (or .pq) for Parquet, anything else CSV.
        #[arg(long)]
        out: PathBuf,
        /// Also write joint positions, velocities and accelerations.
        #[arg(long)]
        joints: bool,
        /// Scale of the joint speed limits (accelerations by its square).
        #[arg(long, value_parser = positive)]
        speed_scale: Option<f64>,
        /// Duration solver.
        #[arg(long, value_enum, default_value = "pso")]
        solver: SolverArg,
    },
}

/// Runs one `vservo plan` command.
pub fn run(cmd: PlanCommand) -> anyhow::Result<()> {
    match cmd {
        PlanCommand::Trajectory {
            seed,
            out: dir,
            solver,
            table7_as_printed,
            speed_scale,
            d6,
            json,
        } => {
            let chain = Chain::er20_1780(d6)?;
            let cfg = PlanConfig {
                solver: solver.into(),
                pso: if table7_as_printed {
                    PsoConfig::table7_as_printed()
                } else {
                    PsoConfig::table7()
                },
                ..PlanConfig::default()
            };
            let (plan, rejections) =
                vservo_plan::plan::plan_random_scaled(&chain, speed_scale, &cfg, seed)?;
            write_trajectory_folder(&dir, &plan)?;
            if json {
                #[derive(serde::Serialize)]
                struct S<'a> {
                    seed: u64,
                    before: [f64; 3],
                    after: [f64; 3],
                    exact: Option<[f64; 3]>,
                    gap_to_exact: Option<f64>,
                    reference_total: Option<f64>,
                    reference_ratio: Option<f64>,
                    rejections: &'a vservo_plan::waypoints::Rejections,
                }
                return out::json(&S {
                    seed,
                    before: plan.before,
                    after: plan.after,
                    exact: plan.exact.as_ref().map(|e| e.durations),
                    gap_to_exact: plan.gap_to_exact,
                    reference_total: plan.reference.as_ref().map(|r| r.total),
                    reference_ratio: plan.reference_ratio,
                    rejections: &rejections,
                });
            }
            let total = |d: &[f64; 3]| d.iter().sum::<f64>();
            let mut s = format!(
                "3-5-3 trajectory, seed {seed} ({} waypoint draws rejected)\n  equal split meeting the limits: {:.3} + {:.3} + {:.3} = {:.3} s\n  {:<30} {:.3} + {:.3} + {:.3} = {:.3} s\n",
                rejections.total(),
                plan.before[0],
                plan.before[1],
                plan.before[2],
                total(&plan.before),
                match solver {
                    SolverArg::Pso => "after PSO (rescaled to limits):",
                    SolverArg::Ratio => "after the exact ratio search:",
                },
                plan.after[0],
                plan.after[1],
                plan.after[2],
                total(&plan.after)
            );
            if let (Some(e), Some(g)) = (&plan.exact, plan.gap_to_exact) {
                s += &format!("  exact optimum {:.3} s; gap {:+.3}%\n", e.total, 100.0 * g);
            }
            if let (Some(r), Some(ratio)) = (&plan.reference, plan.reference_ratio) {
                s += &format!(
                    "  time-optimal rest-to-rest reference (rsruckig) {:.3} s; 3-5-3 takes {:.2}× as long\n",
                    r.total, ratio
                );
            }
            s += &format!(
                "wrote {}/{{{}}}\n",
                dir.display(),
                TRAJECTORY_FILES.join(", ")
            );
            out::text(&s)
        }
        PlanCommand::Dataset {
            trajectories,
            seed,
            out: path,
            joints,
            speed_scale,
            solver,
        } => {
            if trajectories == 0 {
                bail!("--trajectories must be at least 1");
            }
            let chain = Chain::er20_1780(0.104)?;
            let mut cfg = DatasetConfig {
                trajectories,
                seed,
                joint_columns: joints,
                solver: solver.into(),
                ..DatasetConfig::default()
            };
            if let Some(s) = speed_scale {
                cfg.speed_scale = s;
            }
            let bar = ProgressBar::new(trajectories as u64).with_style(
                ProgressStyle::with_template("{spinner} planning {pos}/{len} trajectories [{elapsed_precise}, eta {eta}] {wide_bar}")
                    .unwrap_or_else(|_| ProgressStyle::default_bar()),
            );
            let start = std::time::Instant::now();
            let data = dataset::generate(&chain, &cfg, &|done| bar.set_position(done as u64))?;
            bar.finish_and_clear();
            data.write(&path)?;
            let m = &data.meta;
            out::text(&format!(
                "wrote {} rows of {} trajectories to {} in {:.1} s (rows 0.05 s apart; mean duration {:.2} s, {:.2} s with the equal split; {} waypoint draws rejected)\n",
                m.rows,
                trajectories,
                path.display(),
                start.elapsed().as_secs_f64(),
                m.mean_duration,
                m.mean_duration_before,
                m.rejections.total()
            ))
        }
    }
}
