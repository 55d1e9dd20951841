//! `vservo ros …`: the ROS 2 bridge (DDS without a ROS installation, MCAP bags).

use crate::out;
use clap::Subcommand;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use vservo_ros::config::RosConfig;
use vservo_ros::live::{SimSpec, run_sim};
use vservo_sim::{SceneConfig, World};

/// `vservo ros` subcommands.
#[derive(Subcommand)]
pub enum RosCommand {
    /// Runs the embedded world live on ROS 2 (RViz, Foxglove, `ros2 topic echo` can watch), and
    /// takes joint velocity commands on /forward_velocity_controller/commands.
    ///
    /// Publishes /joint_states, /tf, /camera/{hand,side}/image_raw (rgb8), …/depth/image_raw
    /// (32FC1, m), …/camera_info and /vservo/detections (the simulator's ground-truth boxes).
    /// Topic names, QoS, domain id and rates come from the [ros] section of --config.
    ///
    /// Examples:
    ///   vservo ros sim --seconds 30                       # live on DDS domain 0
    ///   vservo ros sim --no-dds --seconds 5 --record out/sim.mcap   # a ROS 2 bag, as fast as it renders
    ///   vservo ros sim --print-config > ros.toml          # the settings to edit
    #[command(verbatim_doc_comment)]
    Sim {
        /// Scene file (TOML; `vservo sim scene --out FILE` writes the default).
        #[arg(long)]
        scene: Option<PathBuf>,
        /// TOML file with a [ros] section (topics, qos, domain_id, rates).
        #[arg(long)]
        config: Option<PathBuf>,
        /// DDS domain id (overrides the config; ROS_DOMAIN_ID).
        #[arg(long)]
        domain: Option<u16>,
        /// Simulated seconds; 0 runs until interrupted.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Real-time factor (1 = wall clock, 0 = as fast as possible; overrides the config).
        #[arg(long)]
        real_time_factor: Option<f64>,
        /// Also record every message to this MCAP file (ROS 2 bag).
        #[arg(long)]
        record: Option<PathBuf>,
        /// Do not start DDS (record only).
        #[arg(long)]
        no_dds: bool,
        /// Print the summary as JSON.
        #[arg(long)]
        json: bool,
        /// Print the effective [ros] settings as TOML and exit.
        #[arg(long)]
        print_config: bool,
    },
}

/// Runs the command.
pub fn run(c: RosCommand) -> anyhow::Result<()> {
    match c {
        RosCommand::Sim {
            scene,
            config,
            domain,
            seconds,
            real_time_factor,
            record,
            no_dds,
            json,
            print_config,
        } => {
            let mut cfg = match &config {
                Some(p) => RosConfig::from_file(p)?,
                None => RosConfig::default(),
            };
            if let Some(d) = domain {
                cfg.domain_id = d;
            }
            if let Some(r) = real_time_factor {
                cfg.rates.real_time_factor = r;
            }
            cfg.validate()?;
            if print_config {
                return out::text(&cfg.to_toml()?);
            }
            if !(seconds >= 0.0 && seconds.is_finite()) {
                anyhow::bail!("--seconds {seconds} must be finite and ≥ 0");
            }
            if no_dds && record.is_none() {
                anyhow::bail!("--no-dds without --record would do nothing");
            }
            let trajectories = crate::cmd::plan_source();
            let world = match &scene {
                Some(p) => World::new(SceneConfig::from_file(p)?, p, Some(&trajectories))?,
                None => World::default_world(Some(&trajectories))?,
            };
            vservo_ros::live::log_to_stderr();
            let spec = SimSpec {
                config: cfg,
                seconds: (seconds > 0.0).then_some(seconds),
                dds: !no_dds,
                record,
                ..SimSpec::default()
            };
            let pb = ProgressBar::new((seconds * 10.0).round() as u64).with_style(
                ProgressStyle::with_template("{bar:40} {pos}/{len} × 0.1 s simulated ({elapsed})")
                    .unwrap_or_else(|_| ProgressStyle::default_bar()),
            );
            if std::env::var_os("CI").is_some() || json {
                pb.set_draw_target(indicatif::ProgressDrawTarget::hidden());
            }
            let stop = AtomicBool::new(false);
            let s = run_sim(world, &spec, &stop, &mut |t| {
                pb.set_position((t * 10.0) as u64);
            })?;
            pb.finish_and_clear();
            if json {
                return out::json(&s);
            }
            let mut text = format!(
                "{} steps, {:.2} s simulated in {:.2} s; {} messages; {} commands applied, {} rejected, {} holds, {} samples dropped\n",
                s.steps,
                s.sim_seconds,
                s.wall_seconds,
                s.messages,
                s.commands,
                s.bad_commands,
                s.holds,
                s.dropped
            );
            if let Some(r) = &s.record {
                text.push_str(&format!(
                    "  recorded {} topics, {} bytes to {}\n",
                    r.messages.len(),
                    r.bytes,
                    r.path.display()
                ));
            }
            out::text(&text)
        }
    }
}
