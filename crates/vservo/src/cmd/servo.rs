//! `vservo servo …`: the IBVS law on ViSP's four-point scene, free-flying or on the arm.

use crate::args::{floats, positive};
use crate::out;
use anyhow::bail;
use clap::{Args, Subcommand, ValueEnum};
use std::path::{Path, PathBuf};
use vservo_robot::math::JointVec;
use vservo_run::StepRecord;
use vservo_run::experiments::PoseSpec;
use vservo_run::experiments::arm::{
    ArmRun, ArmScenarioConfig, run_arm, run_arm_seeded, run_campaign,
};
use vservo_run::experiments::figures::write_step_figures;
use vservo_run::experiments::four_points::{FourPointsConfig, FourPointsRun, run_four_points};
use vservo_servo::gain::Gain;
use vservo_servo::task::{InteractionKind, LawConfig};

/// Interaction matrix choice.
#[derive(Copy, Clone, Debug, ValueEnum)]
pub enum InteractionArg {
    /// L(s), from the current features.
    Current,
    /// L(s*), from the desired features (ViSP's default).
    Desired,
    /// ½(L(s) + L(s*)).
    Mean,
}

impl From<InteractionArg> for InteractionKind {
    fn from(i: InteractionArg) -> Self {
        match i {
            InteractionArg::Current => InteractionKind::Current,
            InteractionArg::Desired => InteractionKind::Desired,
            InteractionArg::Mean => InteractionKind::Mean,
        }
    }
}

/// The law's settings, shared by both scenes.
#[derive(Args, Debug, Clone)]
pub struct LawArgs {
    /// Interaction matrix: current (the ViSP tutorial's), desired or mean.
    #[arg(long, value_enum)]
    interaction: Option<InteractionArg>,
    /// Constant gain λ (1/s).
    #[arg(long, value_parser = positive, conflicts_with = "adaptive", allow_negative_numbers = true)]
    lambda: Option<f64>,
    /// ViSP's adaptive gain λ0,λ∞,λ'0 (e.g. 4,0.4,30).
    #[arg(long, value_name = "L0,LINF,SLOPE0")]
    adaptive: Option<String>,
    /// Continuous start (Mansard): subtract λ L⁺e(0) e^(−μt), with this μ (1/s).
    #[arg(long, value_parser = positive, value_name = "MU")]
    continuous: Option<f64>,
    /// Iterations: how many to run (four-points, default 700) or the most to run (arm, which
    /// stops at convergence: default 1500); with --until, the most to run (default 100000).
    #[arg(long)]
    iterations: Option<usize>,
    /// Converged once ‖e‖₂ < EPS, and stop there (both scenes; arm's default is 1e-5).
    #[arg(long, value_parser = positive, value_name = "EPS")]
    until: Option<f64>,
    /// Per iteration, one line of JSON; then a summary line.
    #[arg(long)]
    json: bool,
    /// Write PNG plots (image-plane trajectories, ‖e‖, v) into this folder.
    #[arg(long, value_name = "DIR")]
    plot: Option<PathBuf>,
}

/// The iteration budget of a scene, which `--iterations` and `--until` set.
struct Budget<'a> {
    iterations: &'a mut usize,
    converged_below: &'a mut f64,
    stop_when_converged: &'a mut bool,
}

impl LawArgs {
    /// The one mapping of the law flags onto a scene's settings, the same for both scenes:
    /// `--until EPS` sets the threshold and stops there, with `--iterations` (default 100,000)
    /// as the cap; `--iterations` alone sets the scene's count or cap.
    fn apply(&self, law: &mut LawConfig, budget: Budget<'_>) -> anyhow::Result<()> {
        if let Some(i) = self.interaction {
            law.interaction = i.into();
        }
        if let Some(g) = self.gain()? {
            law.gain = g;
        }
        law.continuous_mu = self.continuous;
        if let Some(eps) = self.until {
            *budget.converged_below = eps;
            *budget.stop_when_converged = true;
            *budget.iterations = self.iterations.unwrap_or(100_000);
        } else if let Some(n) = self.iterations {
            *budget.iterations = n;
        }
        if *budget.iterations == 0 {
            bail!("--iterations must be at least 1");
        }
        Ok(())
    }

    fn gain(&self) -> anyhow::Result<Option<Gain>> {
        if let Some(a) = &self.adaptive {
            let v = floats(a, 3, "--adaptive")?;
            let g = Gain::adaptive(v[0], v[1], v[2]);
            g.validate()?;
            return Ok(Some(g));
        }
        Ok(self.lambda.map(|lambda| Gain::Constant { lambda }))
    }
}

/// `vservo servo` subcommands.
#[derive(Subcommand)]
pub enum ServoCommand {
    /// ViSP's tutorial-ibvs-4pts on a free-flying camera: prints ‖e‖, e and v per iteration.
    ///
    /// Defaults are the tutorial's: current interaction matrix, λ = 0.5, Δt = 0.04 s,
    /// cMo = 0.15,-0.1,1,10,-10,50 and cdMo = 0,0,0.75,0,0,0 (θu in degrees).
    /// Example: vservo servo four-points --until 1e-6 --plot out/4pts
    FourPoints {
        #[command(flatten)]
        law: LawArgs,
        /// Initial object pose in the camera frame tx,ty,tz,tux,tuy,tuz (m, degrees).
        #[arg(long = "cMo", allow_hyphen_values = true, value_name = "POSE")]
        c_m_o: Option<String>,
        /// Desired object pose in the camera frame (m, degrees).
        #[arg(long = "cdMo", allow_hyphen_values = true, value_name = "POSE")]
        cd_m_o: Option<String>,
        /// Sampling period (s).
        #[arg(long, value_parser = positive, default_value_t = 0.04, allow_negative_numbers = true)]
        dt: f64,
    },
    /// The same four points seen by the camera on the ER20 flange, servoed through joint
    /// velocities (limits, singularity slow-down). Reports convergence, limits and κ(J).
    ///
    /// Example: vservo servo arm --seed 3 --plot out/arm;  vservo servo arm --runs 100
    Arm {
        #[command(flatten)]
        law: LawArgs,
        /// Seed of the random feasible start.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Start configuration q1,…,q6 (rad) instead of a random one.
        #[arg(long, allow_hyphen_values = true, value_name = "Q")]
        q: Option<String>,
        /// Run this many seeded starts (seed, seed+1, …) and print one summary.
        #[arg(long)]
        runs: Option<usize>,
    },
}

fn pose_spec(s: &str, what: &str) -> anyhow::Result<PoseSpec> {
    let v = floats(s, 6, what)?;
    Ok(PoseSpec::from_deg([v[0], v[1], v[2]], [v[3], v[4], v[5]]))
}

fn fmt_vec(v: &[f64]) -> String {
    v.iter()
        .map(|x| format!("{x:>10.6}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Runs one `vservo servo` command.
pub fn run(cmd: ServoCommand) -> anyhow::Result<()> {
    match cmd {
        ServoCommand::FourPoints {
            law,
            c_m_o,
            cd_m_o,
            dt,
        } => {
            let mut cfg = FourPointsConfig::default();
            law.apply(
                &mut cfg.law,
                Budget {
                    iterations: &mut cfg.iterations,
                    converged_below: &mut cfg.converged_below,
                    stop_when_converged: &mut cfg.stop_when_converged,
                },
            )?;
            cfg.robot.dt = dt;
            if let Some(p) = &c_m_o {
                cfg.c_m_o = pose_spec(p, "--cMo")?;
            }
            if let Some(p) = &cd_m_o {
                cfg.cd_m_o = pose_spec(p, "--cdMo")?;
            }
            let run = run_four_points(&cfg)?;
            print_four_points(&run, law.json)?;
            if let Some(dir) = &law.plot {
                plots(dir, &run.records, "free-flying camera")?;
            }
            Ok(())
        }
        ServoCommand::Arm { law, seed, q, runs } => {
            let mut cfg = ArmScenarioConfig::default();
            law.apply(
                &mut cfg.law,
                Budget {
                    iterations: &mut cfg.iterations,
                    converged_below: &mut cfg.converged_below,
                    stop_when_converged: &mut cfg.stop_when_converged,
                },
            )?;
            if let Some(n) = runs {
                let c = run_campaign(&cfg, seed, n)?;
                return if law.json {
                    out::json(&c)
                } else {
                    out::text(&format!("{c}\n"))
                };
            }
            let run = match &q {
                Some(q) => run_arm(&cfg, &JointVec::from_column_slice(&floats(q, 6, "--q")?))?,
                None => run_arm_seeded(&cfg, seed)?,
            };
            print_arm(&run, law.json)?;
            if let Some(dir) = &law.plot {
                plots(dir, &run.records, "eye-in-hand ER20")?;
            }
            Ok(())
        }
    }
}

fn print_four_points(run: &FourPointsRun, json: bool) -> anyhow::Result<()> {
    let summary = run.summary();
    if json {
        return out::json_lines(&run.records, &summary);
    }
    let mut s = String::new();
    s += "iter      ‖e‖  e (x0 y0 … x3 y3) | v (vx vy vz wx wy wz, m/s rad/s)\n";
    for r in &run.records {
        let (norm_e, e) = r
            .features
            .as_ref()
            .map_or((f64::NAN, &[][..]), |f| (f.norm_e, &f.e[..]));
        s += &format!(
            "{:>4} {:.3e}  {} | {}\n",
            r.iter,
            norm_e,
            fmt_vec(e),
            fmt_vec(&r.camera_twist)
        );
    }
    s += &format!(
        "{} iterations; {}; final ‖e‖ = {:.3e}; {} saturated\n",
        summary.iterations,
        summary
            .first_converged
            .map_or("‖e‖ threshold not reached".into(), |k| format!(
                "‖e‖ below the threshold first at iteration {k}"
            )),
        summary.final_norm_e,
        summary.saturated_iterations
    );
    out::text(&s)
}

fn plots(dir: &Path, records: &[StepRecord], what: &str) -> anyhow::Result<()> {
    write_step_figures(dir, records, what)?;
    out::text(&format!("plots in {}\n", dir.display()))
}

fn print_arm(run: &ArmRun, json: bool) -> anyhow::Result<()> {
    let summary = run.summary();
    if json {
        return out::json_lines(&run.records, &summary);
    }
    let mut s = String::new();
    s += "iter      ‖e‖    κ(J)  q̇ (rad/s)\n";
    for r in &run.records {
        let kappa = r
            .joints
            .as_ref()
            .and_then(|j| j.stages.as_ref())
            .map_or(f64::NAN, |s| s.condition);
        let q_dot = r.joints.as_ref().map_or([f64::NAN; 6], |j| j.q_dot);
        s += &format!(
            "{:>4} {:.3e} {:>7.2}  {}\n",
            r.iter,
            r.norm_e().unwrap_or(f64::NAN),
            kappa,
            fmt_vec(&q_dot)
        );
    }
    s += &format!(
        "start q = [{}]\n{} after {} iterations (final ‖e‖ = {:.3e}); command scaled by joint limits in {} iterations, by the singularity stage in {}; κ(J) {:.2} … {:.2}; points {} visible\n",
        fmt_vec(&run.q_start),
        if run.converged {
            "converged"
        } else {
            "NOT converged"
        },
        run.iterations,
        run.final_norm_e,
        run.limit_scaled_iterations,
        run.singularity_scaled_iterations,
        run.min_condition,
        run.max_condition,
        if run.always_visible {
            "always"
        } else {
            "not always"
        }
    );
    out::text(&s)
}
