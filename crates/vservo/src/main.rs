//! `vservo`: the command-line front of the vservo workspace. It parses flags, turns them into
//! library configs, calls the library and prints the result; no domain logic lives here.
//!
//! Exit codes: 0 success; 2 bad input or a failed job (one line on stderr says which and why).

use clap::{Parser, Subcommand};
use std::process::ExitCode;

mod args;
mod cmd;
mod out;

/// mimalloc, not glibc's malloc: glibc returns the training step's multi-MB tensors to the
/// kernel and faults them in again every step (workspace `Cargo.toml`).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Image-based visual servoing of a 6-DOF arm: kinematics, planning, prediction, detection and the
/// closed loop, from Hao et al., Electronics 2024, 13, 3487.
///
/// Units are SI (m, rad, s); angles on the command line are radians unless `--deg`. Poses are
/// `x,y,z,tux,tuy,tuz`: a translation and a θu rotation vector, as ViSP writes them.
/// Exit codes: 0 success, 2 bad input or failed job.
#[derive(Parser)]
#[command(name = "vservo", version, max_term_width = 100)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The arm: forward and inverse kinematics, Jacobians, workspace, URDF.
    #[command(subcommand)]
    Robot(cmd::robot::RobotCommand),
    /// Trajectory planning: 3-5-3 splines timed by PSO, and the prediction dataset.
    #[command(subcommand)]
    Plan(cmd::plan::PlanCommand),
    /// Motion prediction: train, evaluate and benchmark the eight predictors and the baselines.
    #[command(subcommand)]
    Learn(cmd::learn::LearnCommand),
    /// Image-based visual servoing: ViSP's four-point scene, free-flying or on the arm.
    #[command(subcommand)]
    Servo(cmd::servo::ServoCommand),
    /// The embedded simulator: rendered RGB-D views, scenes, synthetic VOC detection data.
    #[command(subcommand)]
    Sim(cmd::sim::SimCommand),
    /// Object detection: DETR and the PASCAL VOC devkit metric.
    #[command(subcommand)]
    Detect(cmd::detect::DetectCommand),
    /// The closed loop (the main job): camera → detector → IBVS → joints, with prediction.
    Run(cmd::run::RunArgs),
    /// ROS 2 bridge: the simulator on DDS (no ROS installation needed) and MCAP bags.
    #[command(subcommand)]
    Ros(cmd::ros::RosCommand),
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Robot(c) => cmd::robot::run(c),
        Command::Learn(c) => cmd::learn::run(c),
        Command::Plan(c) => cmd::plan::run(c),
        Command::Servo(c) => cmd::servo::run(c),
        Command::Sim(c) => cmd::sim::run(c),
        Command::Detect(c) => cmd::detect::run(c),
        Command::Run(a) => cmd::run::run(a),
        Command::Ros(c) => cmd::ros::run(c),
    }
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            use clap::error::ErrorKind::*;
            if matches!(
                e.kind(),
                DisplayHelp | DisplayVersion | DisplayHelpOnMissingArgumentOrSubcommand
            ) {
                let _ = e.print();
                return ExitCode::from(if e.kind() == DisplayHelpOnMissingArgumentOrSubcommand {
                    2
                } else {
                    0
                });
            }
            // clap's message is several lines (usage, tips); the first says what is wrong.
            let msg = e.to_string();
            let first = msg
                .lines()
                .find(|l| !l.trim().is_empty())
                .unwrap_or("invalid arguments");
            eprintln!("{} (see --help)", first.trim_end());
            return ExitCode::from(2);
        }
    };
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if out::is_broken_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            // One line: each cause once (library errors often already quote their source).
            let mut line = String::new();
            for cause in e.chain().map(ToString::to_string) {
                if !line.contains(&cause) {
                    if !line.is_empty() {
                        line.push_str(": ");
                    }
                    line.push_str(&cause);
                }
            }
            eprintln!("error: {line}");
            ExitCode::from(2)
        }
    }
}
