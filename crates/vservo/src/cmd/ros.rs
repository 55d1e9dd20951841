//! `vservo ros …`: the ROS 2 bridge (DDS without a ROS installation, MCAP bags).

use crate::out;
use clap::Subcommand;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use vservo_ros::config::RosConfig;
use vservo_ros::live::{SimSpec, run_sim};
use vservo_ros::servo_node::{CommandKind, DesiredChoice, NodeDetector, ServoSpec, run_servo};
use vservo_run::{PredictorChoice, Scenario};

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
    /// Servoes a robot reached over ROS 2 (Gazebo, a real arm, `vservo ros sim`): the
    /// controller of `vservo run` on its camera and joint states.
    ///
    /// In: the hand camera's camera_info and depth image, /joint_states, and the colour image
    /// (for a DETR run here) or vision_msgs/Detection2DArray from a detector node (--detector
    /// topic; `vservo ros sim` publishes its ground truth on /vservo/detections). Out: a command
    /// per frame (--command velocity: std_msgs/Float64MultiArray for a ros2_control forward
    /// velocity controller; trajectory: trajectory_msgs/JointTrajectory; twist:
    /// geometry_msgs/TwistStamped for MoveIt Servo), /vservo/feature_error and
    /// /vservo/camera_twist. The desired view: the first detection of the target, moved to the
    /// image centre (--desired-scale times as large), or --desired-box at --desired-depth.
    ///
    /// Faults hold the arm (zero command) after --hold-after seconds without joint states or a
    /// detection of the target, and stop the node after --stop-after (exit code 2).
    ///
    /// Examples:
    ///   vservo ros sim --seconds 0 &                     # the simulated robot, live
    ///   vservo ros servo --seconds 20                    # centre its target, then track it
    ///   vservo ros servo --detector small-detr --predictor kalman --command trajectory
    ///   vservo ros servo --image-topic /cam/color/image_raw \
    ///       --depth-topic /cam/depth/image_raw --joint-topic /arm/joint_states
    #[command(verbatim_doc_comment)]
    Servo(Box<ServoArgs>),
    /// Measures the servo node's latency over DDS: frame published → detection → command
    /// published, median and p99.
    ///
    /// Two DDS participants in this process, talking only through DDS (loopback): a camera and
    /// robot publishing the embedded world's frames at --rate (joint states, the hand camera's
    /// camera_info, depth and image or ground-truth detections, rendered beforehand) and the
    /// servo node. Each frame's latency runs from publishing the message the detector starts
    /// from (the image for a DETR, the Detection2DArray for topic) to receiving the node's
    /// /vservo/camera_twist stamped with that frame.
    ///
    /// Examples:
    ///   vservo ros bench                                 # 300 frames at 30 Hz, detections in
    ///   vservo ros bench --detector small-detr --frames 100
    #[command(verbatim_doc_comment)]
    Bench {
        /// Scenario (preset or TOML) of the servo node.
        #[arg(long, default_value = "static")]
        scenario: String,
        /// Detector of the node: topic, small-detr, or a DETR folder.
        #[arg(long, default_value = "topic")]
        detector: String,
        /// Score threshold of the node's detections (overrides the scenario).
        #[arg(long)]
        threshold: Option<f64>,
        /// Frames measured.
        #[arg(long, default_value_t = 300)]
        frames: u64,
        /// Frames per second.
        #[arg(long, default_value_t = 30.0)]
        rate: f64,
        /// DDS domain id.
        #[arg(long, default_value_t = 0)]
        domain: u16,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
    },
}

/// Arguments of `vservo ros servo`.
#[derive(clap::Args)]
pub struct ServoArgs {
    /// Scenario (preset or TOML): target class, law, thresholds, control period.
    #[arg(long, default_value = "static")]
    scenario: String,
    /// Detector: topic (Detection2DArray from a detector node), small-detr, or a DETR folder
    /// in Hugging Face layout.
    #[arg(long, default_value = "topic")]
    detector: String,
    /// Predictor: none, hold, const-vel, const-acc, kalman, ridge, bilstm-kan, a model folder.
    #[arg(long, default_value = "none")]
    predictor: String,
    /// Folder to look for named models in first (small-detr, bilstm-kan, …); then
    /// $VSERVO_MODELS, then the copies built into vservo.
    #[arg(long)]
    models: Option<PathBuf>,
    /// Command form: velocity, trajectory or twist.
    #[arg(long, default_value = "velocity")]
    command: String,
    /// Desired box size relative to the first detection (centred).
    #[arg(long, default_value_t = 1.0)]
    desired_scale: f64,
    /// Desired box u0,v0,u1,v1 (px) instead of the centred first detection.
    #[arg(long, value_delimiter = ',', num_args = 4, requires = "desired_depth")]
    desired_box: Option<Vec<f64>>,
    /// Depth of the desired box (m).
    #[arg(long)]
    desired_depth: Option<f64>,
    /// Colour image topic; camera_info and the depth image are looked for beside it when it
    /// ends in /image_raw (NS/camera_info, NS/depth/image_raw).
    #[arg(long)]
    image_topic: Option<String>,
    /// Depth image topic (32FC1 m or 16UC1 mm).
    #[arg(long)]
    depth_topic: Option<String>,
    /// Camera info topic.
    #[arg(long)]
    camera_info_topic: Option<String>,
    /// Joint state topic.
    #[arg(long)]
    joint_topic: Option<String>,
    /// Detection topic (for --detector topic).
    #[arg(long)]
    detections_topic: Option<String>,
    /// TOML file with a [ros] section (topics, qos, domain_id); default: the scenario file's
    /// own [ros] section, if it has one.
    #[arg(long)]
    config: Option<PathBuf>,
    /// DDS domain id (overrides the config; ROS_DOMAIN_ID).
    #[arg(long)]
    domain: Option<u16>,
    /// Wall seconds to run; 0 runs until interrupted or stopped by a fault.
    #[arg(long, default_value_t = 30.0)]
    seconds: f64,
    /// Seconds without fresh input before the arm is held.
    #[arg(long, default_value_t = 0.5)]
    hold_after: f64,
    /// Seconds without fresh input before the node stops.
    #[arg(long, default_value_t = 5.0)]
    stop_after: f64,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

/// Runs the command.
pub fn run(c: RosCommand) -> anyhow::Result<()> {
    match c {
        RosCommand::Bench {
            scenario,
            detector,
            threshold,
            frames,
            rate,
            domain,
            json,
        } => {
            let mut sc = Scenario::load(&scenario)?;
            if let Some(t) = threshold {
                sc.detection.threshold = t;
            }
            let mut spec = ServoSpec::new(sc);
            spec.config.domain_id = domain;
            spec.detector = NodeDetector::parse(&detector, None)?;
            vservo_ros::live::log_to_stderr();
            let world = vservo_run::target::load_world(None)?;
            let r = vservo_ros::bench::latency_bench(world, &spec, frames, rate)?;
            if json {
                return out::json(&r);
            }
            let (e, n) = (&r.end_to_end, &r.in_node);
            out::text(&format!(
                "{} frames at {rate} Hz, {} answered (detector {detector})\n  frame published → command published: median {:.2} ms, p99 {:.2} ms, max {:.2} ms\n  of which in the node (taken → published): median {:.2} ms, p99 {:.2} ms\n",
                r.frames, r.answered, e.median_ms, e.p99_ms, e.max_ms, n.median_ms, n.p99_ms
            ))
        }
        RosCommand::Servo(a) => {
            let ServoArgs {
                scenario,
                detector,
                predictor,
                models,
                command,
                desired_scale,
                desired_box,
                desired_depth,
                image_topic,
                depth_topic,
                camera_info_topic,
                joint_topic,
                detections_topic,
                config,
                domain,
                seconds,
                hold_after,
                stop_after,
                json,
            } = *a;
            let sc = Scenario::load(&scenario)?;
            let mut cfg =
                RosConfig::for_scenario(config.as_deref(), Path::new(&scenario), sc.ros.is_some())?;
            if let Some(d) = domain {
                cfg.domain_id = d;
            }
            vservo_ros::config::TopicOverrides {
                image: image_topic,
                depth: depth_topic,
                camera_info: camera_info_topic,
                joint_states: joint_topic,
                detections: detections_topic,
            }
            .apply(&mut cfg.topics);
            cfg.validate()?;
            let detector = NodeDetector::parse(&detector, models.as_deref())?;
            let desired = DesiredChoice::from_flags(
                desired_scale,
                desired_box.map(|b| [b[0], b[1], b[2], b[3]]),
                desired_depth,
            )?;
            let spec = ServoSpec {
                config: cfg,
                scenario: sc,
                detector,
                predictor: PredictorChoice::parse(&predictor, models.as_deref())?,
                desired,
                command: CommandKind::parse(&command)?,
                seconds: (seconds > 0.0).then_some(seconds),
                hold_after,
                stop_after,
            };
            vservo_ros::live::log_to_stderr();
            let s = run_servo(&spec, &AtomicBool::new(false))?;
            if json {
                out::json(&s)?;
            } else {
                let opt = |v: Option<f64>| v.map_or_else(|| "-".to_string(), |v| format!("{v:.2}"));
                out::text(&format!(
                    "{:.1} s: {} frames ({} skipped), target in {}; {} commands ({} held by the law, {} without feed-forward), {} holds, {} bad messages\n  corner error {} px → {} px; track phase after {} s\n  latency frame taken → command published: median {:.2} ms, p99 {:.2} ms ({} commands)\n",
                    s.wall_seconds,
                    s.frames,
                    s.frames_skipped,
                    s.detections,
                    s.commands,
                    s.law_holds,
                    s.predictor_errors,
                    s.holds,
                    s.bad_messages,
                    opt(s.first_error_px),
                    opt(s.final_error_px),
                    opt(s.converged_after_s),
                    s.latency_ms.median_ms,
                    s.latency_ms.p99_ms,
                    s.latency_ms.count
                ))?;
            }
            if let Some(why) = s.stopped {
                anyhow::bail!("stopped: {why}; the arm was held");
            }
            Ok(())
        }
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
            let world = vservo_run::target::load_world(scene.as_deref())?;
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
