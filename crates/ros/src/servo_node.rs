//! `vservo ros servo`: the servo loop of `vservo run` on a robot reached over ROS 2 (Gazebo, a
//! real arm, or `vservo ros sim`).
//!
//! In: the hand camera's `camera_info` and depth image, `/joint_states`, and either the colour
//! image (a DETR of `crates/detect` runs on it here) or `vision_msgs/Detection2DArray` from a
//! detector node (`/vservo/detections`; `vservo ros sim` publishes its ground truth there, as
//! Gazebo's bounding-box camera does). Out: one command per frame in the form the robot's
//! controller takes (ros2_control's forward velocity controller, its joint trajectory
//! controller, or MoveIt Servo's twist input), the feature error `s − s*` and the camera twist.
//!
//! Each new frame, in order: the target is picked among the detections (the scenario's class,
//! score ≥ threshold, the best overlap with the previous box); its depth is the median of the
//! depth image (the one with the frame's stamp, else the newest) in the box's core; the
//! measurement `(box, Z, w_m_c(q))` goes to [`vservo_run::BoxServo`], the same controller as
//! `vservo run` (IBVS on the box corners through the arm's Jacobian, with the predictor's
//! latency compensation and feed-forward once tracking), and the command is published at once.
//! Phases: *servo* until the RMS corner error stays below `phases.converged_px` for
//! `phases.converged_frames` frames, then *track*.
//!
//! Times: message stamps are the robot's clock (simulation time for `vservo ros sim`); "now" is
//! the newest stamp received plus the wall time since it arrived. Commands are stamped "now";
//! the camera twist of a frame's command carries the frame's stamp (a hold's, "now"), so a
//! subscriber can match outputs to frames ([`crate::bench`]). Timeouts are wall time.
//!
//! Faults, each a logged warning with a defined behaviour, never a panic or a hang:
//! - a message that does not decode, a wrong encoding or size, a joint state without the arm's
//!   joints, an unusable `camera_info`: ignored and counted (`bad_messages`);
//! - no joint state, no frame or no detection of the target for `hold_after` seconds: the arm
//!   is held (a zero command, once per control period);
//! - the same for `stop_after` seconds (a peer that vanished, a topic that never publishes): a
//!   last zero command, and the node stops with the reason in [`ServoSummary::stopped`].
//!
//! Latency is measured in the node, from taking the frame off DDS to publishing its command
//! (median and p99 in [`ServoSummary::latency_ms`]); topics are polled every millisecond.

use crate::config::RosConfig;
use crate::convert::{
    HAND_CAMERA_FRAME, camera_from_info, detection_box, image_to_depth, twist_stamped,
};
use crate::error::{Error, Result};
use crate::msg::builtin_interfaces::{Duration as RosDuration, Time};
use crate::msg::geometry_msgs::TwistStamped;
use crate::msg::sensor_msgs::{CameraInfo, Image, JointState};
use crate::msg::std_msgs::{Float64MultiArray, Header};
use crate::msg::trajectory_msgs::{JointTrajectory, JointTrajectoryPoint};
use crate::msg::vision_msgs::Detection2DArray;
use crate::node::{DdsNode, Subscriber};
use crate::sim::TopicClass;
use serde::Serialize;
use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use vservo_robot::math::JointVec;
use vservo_robot::{Chain, Frame};
use vservo_run::box_servo::median_depth_of;
use vservo_run::closed_loop::pick;
use vservo_run::closed_loop::stages::ConvergenceGate;
use vservo_run::detector::DetrDetector;
use vservo_run::report::StageTimes;
use vservo_run::{
    BoxServo, DesiredView, Detection, Detector, DetectorChoice, Measurement, Observation,
    PredictorChoice, Scenario,
};
use vservo_vision::Intrinsics;

/// Where the detections come from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum NodeDetector {
    /// `vision_msgs/Detection2DArray` on `topics.detections`, from a detector node (or the
    /// simulator's ground truth).
    Topic,
    /// A DETR folder (Hugging Face layout) run here on the colour image.
    Detr(PathBuf),
}

impl NodeDetector {
    /// Parses `--detector`: `topic`, or a DETR (a folder or a committed model's name, found as
    /// [`DetectorChoice::parse`] finds it). The oracle is refused: a robot over ROS 2 has no
    /// ground truth.
    ///
    /// # Errors
    /// [`Error::Config`] for the oracle; the detector's own errors.
    pub fn parse(name: &str, models: Option<&std::path::Path>) -> Result<Self> {
        if name == "topic" {
            return Ok(Self::Topic);
        }
        match DetectorChoice::parse(name, models)? {
            DetectorChoice::Detr(dir) => Ok(Self::Detr(dir)),
            DetectorChoice::Oracle => Err(Error::Config {
                field: "detector".into(),
                reason: "oracle reads the simulator's ground truth, which a robot over ROS 2 does not have: use topic (a detector node's Detection2DArray; `vservo ros sim` publishes its ground truth there) or a DETR folder".into(),
            }),
        }
    }
}

/// The command the node publishes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum CommandKind {
    /// `std_msgs/Float64MultiArray` of joint velocities (rad/s) on `topics.velocity_command`.
    Velocity,
    /// `trajectory_msgs/JointTrajectory` on `topics.trajectory_command`: one point one control
    /// period ahead, `q + q̇ T` with velocities `q̇`.
    Trajectory,
    /// `geometry_msgs/TwistStamped` of the camera (optical frame) on `topics.twist_command`.
    Twist,
}

impl CommandKind {
    /// Parses `velocity`, `trajectory` or `twist`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "velocity" => Ok(Self::Velocity),
            "trajectory" => Ok(Self::Trajectory),
            "twist" => Ok(Self::Twist),
            o => Err(Error::Config {
                field: "command".into(),
                reason: format!("`{o}` is not velocity, trajectory or twist"),
            }),
        }
    }
}

/// The desired view `s*`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DesiredChoice {
    /// The first detection of the target, scaled by `scale` (its depth divided by `scale`) and
    /// moved by whole pixels to the image centre: "centre it, `scale` times as large".
    Centred {
        /// Size factor (> 0).
        scale: f64,
    },
    /// A given box (px, `[u0, v0, u1, v1]`) at depth `z` (m).
    Box {
        /// The box.
        box_px: [f64; 4],
        /// Its depth.
        z: f64,
    },
}

impl DesiredChoice {
    /// The desired view of the flags: a given box at a given depth (both, or neither), else
    /// the first detection centred and scaled by `scale`.
    ///
    /// # Errors
    /// [`Error::Config`] for a depth without a box (the numbers are checked by [`run_servo`]).
    pub fn from_flags(scale: f64, box_px: Option<[f64; 4]>, z: Option<f64>) -> Result<Self> {
        match (box_px, z) {
            (Some(box_px), Some(z)) => Ok(Self::Box { box_px, z }),
            (None, Some(_)) => Err(Error::Config {
                field: "desired depth".into(),
                reason: "needs a desired box".into(),
            }),
            _ => Ok(Self::Centred { scale }),
        }
    }
}

/// What [`run_servo`] does.
#[derive(Debug, Clone)]
pub struct ServoSpec {
    /// Topics, QoS, domain.
    pub config: RosConfig,
    /// The scenario: target class, control law, detection threshold and depth core, phase
    /// thresholds, control period, predictor units (its world is not used).
    pub scenario: Scenario,
    /// Detector.
    pub detector: NodeDetector,
    /// Predictor.
    pub predictor: PredictorChoice,
    /// Desired view.
    pub desired: DesiredChoice,
    /// Command form.
    pub command: CommandKind,
    /// Wall seconds to run; `None` until `stop` is set.
    pub seconds: Option<f64>,
    /// Wall seconds without fresh input after which the arm is held. Default 0.5.
    pub hold_after: f64,
    /// Wall seconds without fresh input after which the node stops. Default 5.
    pub stop_after: f64,
}

impl ServoSpec {
    /// Defaults around `scenario`: detections from the topic, no predictor, centre the target at
    /// its size, velocity commands, 10 s.
    #[must_use]
    pub fn new(scenario: Scenario) -> Self {
        Self {
            config: RosConfig::default(),
            scenario,
            detector: NodeDetector::Topic,
            predictor: PredictorChoice::None,
            desired: DesiredChoice::Centred { scale: 1.0 },
            command: CommandKind::Velocity,
            seconds: Some(10.0),
            hold_after: 0.5,
            stop_after: 5.0,
        }
    }
}

/// Median, 99th percentile and maximum of a latency sample (ms).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Latency {
    /// Samples.
    pub count: usize,
    /// Median (ms).
    pub median_ms: f64,
    /// 99th percentile (nearest rank, ms).
    pub p99_ms: f64,
    /// Maximum (ms).
    pub max_ms: f64,
}

impl Latency {
    /// The statistics of `samples_ms`.
    #[must_use]
    pub fn of(samples_ms: &[f64]) -> Self {
        if samples_ms.is_empty() {
            return Self::default();
        }
        let mut s = samples_ms.to_vec();
        s.sort_by(f64::total_cmp);
        let rank = |p: f64| s[((p * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1];
        Self {
            count: s.len(),
            median_ms: rank(0.5),
            p99_ms: rank(0.99),
            max_ms: s[s.len() - 1],
        }
    }
}

/// What a [`run_servo`] did.
#[derive(Debug, Clone, Default, Serialize)]
pub struct ServoSummary {
    /// Wall time (s).
    pub wall_seconds: f64,
    /// Frames taken (detection arrays or images).
    pub frames: u64,
    /// Frames skipped because a newer one had arrived.
    pub frames_skipped: u64,
    /// Frames in which the target was detected.
    pub detections: u64,
    /// Commands published by the law.
    pub commands: u64,
    /// Zero commands published to hold the arm.
    pub holds: u64,
    /// Control steps in which the law itself held (lost features, singular or
    /// ill-conditioned interaction, joint limit): zero joint velocities published.
    pub law_holds: u64,
    /// Control steps whose predictor failed (the law then ran without feed-forward).
    pub predictor_errors: u64,
    /// Messages ignored (malformed, wrong encoding or size, unusable).
    pub bad_messages: u64,
    /// Samples the DDS layer refused.
    pub dropped: u64,
    /// The desired view (none if the target was never seen).
    pub desired: Option<DesiredView>,
    /// RMS corner error of the first command (px).
    pub first_error_px: Option<f64>,
    /// RMS corner error of the last command (px).
    pub final_error_px: Option<f64>,
    /// Wall seconds from the start to the track phase (the servo converged), if reached.
    pub converged_after_s: Option<f64>,
    /// Frame taken → command published.
    pub latency_ms: Latency,
    /// Why the node stopped early, if it did (a fault, module doc).
    pub stopped: Option<String>,
}

/// A frame's detections, when it was taken off DDS, and its stamp.
struct FrameIn {
    stamp: Time,
    taken: Instant,
    detections: Vec<Detection>,
}

struct DepthIn {
    stamp: Time,
    width: usize,
    height: usize,
    depth: Vec<f32>,
}

/// Counts a repeated fault and warns about the first five, then every hundredth (the #100,
/// #200, ...); true when it warned.
fn throttled(count: &mut u64, message: impl FnOnce() -> String) -> bool {
    *count += 1;
    let warn = *count <= 5 || count.is_multiple_of(100);
    if warn {
        log::warn!("{} (#{count})", message());
    }
    warn
}

/// Warns about a bad message (throttled) and counts it.
fn bad(count: &mut u64, what: &str, e: &dyn std::fmt::Display) {
    throttled(count, || format!("{what}: {e}; ignored"));
}

/// Drains `sub`, counting what does not decode; the messages in arrival order.
fn drain<M: crate::msg::Message + 'static>(sub: &Subscriber<M>, bad_count: &mut u64) -> Vec<M> {
    let mut out = Vec::new();
    loop {
        match sub.try_take() {
            Ok(Some(m)) => out.push(m),
            Ok(None) => return out,
            Err(e) => bad(bad_count, sub.topic(), &e),
        }
    }
}

/// The arm's joint positions in the chain's order from a joint state: by name when it has
/// names, else by position.
fn joints_of(chain: &Chain, js: &JointState) -> std::result::Result<JointVec, String> {
    let names: Vec<&str> = chain.joints().iter().map(|j| j.name.as_str()).collect();
    let mut q = JointVec::zeros();
    if js.name.is_empty() {
        if js.position.len() != 6 {
            return Err(format!(
                "{} positions without names, expected 6",
                js.position.len()
            ));
        }
        q.copy_from_slice(&js.position);
    } else {
        for (i, n) in names.iter().enumerate() {
            let k = js
                .name
                .iter()
                .position(|m| m == n)
                .ok_or_else(|| format!("no joint `{n}` among {:?}", js.name))?;
            q[i] = *js
                .position
                .get(k)
                .ok_or_else(|| format!("joint `{n}` has no position"))?;
        }
    }
    if q.iter().any(|v| !v.is_finite()) {
        return Err(format!("non-finite joint position {:?}", q.as_slice()));
    }
    chain
        .check_configuration(&q)
        .map_err(|e| format!("joint state outside the arm's limits: {e}"))?;
    Ok(q)
}

/// The node's publishers of its outputs.
struct Outputs<'a> {
    node: &'a mut DdsNode,
    config: &'a RosConfig,
    kind: CommandKind,
    joint_names: Vec<String>,
    period: f64,
    dropped: u64,
}

impl Outputs<'_> {
    fn send<M: crate::msg::Message>(&mut self, topic: &str, class: TopicClass, m: &M) {
        if let Err(e) = self.node.publish(topic, class, m) {
            self.dropped += 1;
            log::warn!("{e}; sample dropped");
        }
    }

    /// Publishes the command `q_dot` (zero to hold), stamped `stamp`, and the camera twist it
    /// gives, stamped `source` (the frame it comes from).
    fn command(
        &mut self,
        stamp: Time,
        source: Time,
        q: &JointVec,
        q_dot: &JointVec,
        twist: &[f64; 6],
    ) {
        let t = &self.config.topics;
        match self.kind {
            CommandKind::Velocity => {
                let m = Float64MultiArray {
                    data: q_dot.iter().copied().collect(),
                    ..Default::default()
                };
                let topic = t.velocity_command.clone();
                self.send(&topic, TopicClass::Command, &m);
            }
            CommandKind::Trajectory => {
                let goal = q + q_dot * self.period;
                let m = JointTrajectory {
                    header: Header::new(stamp, ""),
                    joint_names: self.joint_names.clone(),
                    points: vec![JointTrajectoryPoint {
                        positions: goal.iter().copied().collect(),
                        velocities: q_dot.iter().copied().collect(),
                        accelerations: Vec::new(),
                        effort: Vec::new(),
                        time_from_start: RosDuration::from_seconds(self.period),
                    }],
                };
                let topic = t.trajectory_command.clone();
                self.send(&topic, TopicClass::Command, &m);
            }
            CommandKind::Twist => {
                let m = twist_stamped(stamp, HAND_CAMERA_FRAME, twist);
                let topic = t.twist_command.clone();
                self.send(&topic, TopicClass::Command, &m);
            }
        }
        let topic = t.camera_twist.clone();
        self.send(
            &topic,
            TopicClass::State,
            &twist_stamped(source, HAND_CAMERA_FRAME, twist),
        );
    }
}

/// The desired view of `choice` for a first detection `b` at depth `z`.
fn desired_view(choice: DesiredChoice, intr: &Intrinsics, b: &[f64; 4], z: f64) -> DesiredView {
    match choice {
        DesiredChoice::Box { box_px, z } => DesiredView {
            box_px,
            z,
            q: [0.0; 6],
        },
        DesiredChoice::Centred { scale } => {
            let (cu, cv) = (
                f64::from(intr.width_px) / 2.0,
                f64::from(intr.height_px) / 2.0,
            );
            // Scaled about its centre, then moved by whole pixels so that the image centre
            // falls within half a pixel of the box centre: a detector reporting whole-pixel
            // boxes can then match it exactly.
            let (w, h) = ((b[2] - b[0]) * scale, (b[3] - b[1]) * scale);
            let (bu, bv) = ((b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0);
            let (du, dv) = ((cu - bu).round(), (cv - bv).round());
            let (u0, v0) = (bu + du - w / 2.0, bv + dv - h / 2.0);
            DesiredView {
                box_px: [u0, v0, u0 + w, v0 + h],
                z: z / scale,
                q: [0.0; 6],
            }
        }
    }
}

/// Checks the spec's numbers.
fn validate(spec: &ServoSpec) -> Result<()> {
    let cfg = |field: &str, reason: String| Error::Config {
        field: field.into(),
        reason,
    };
    spec.scenario.validate()?;
    if !(spec.hold_after > 0.0 && spec.stop_after >= spec.hold_after && spec.stop_after.is_finite())
    {
        return Err(cfg(
            "hold_after/stop_after",
            format!(
                "need 0 < hold_after ({}) ≤ stop_after ({}) < ∞",
                spec.hold_after, spec.stop_after
            ),
        ));
    }
    if spec.seconds.is_some_and(|s| !(s > 0.0 && s.is_finite())) {
        return Err(cfg("seconds", "must be finite and > 0".into()));
    }
    match spec.desired {
        DesiredChoice::Centred { scale } if !(scale > 0.0 && scale.is_finite()) => {
            return Err(cfg(
                "desired scale",
                format!("{scale} must be finite and > 0"),
            ));
        }
        DesiredChoice::Box { box_px: b, z }
            if !(b.iter().all(|v| v.is_finite()) && b[2] > b[0] && b[3] > b[1] && z > 0.0) =>
        {
            return Err(cfg(
                "desired box",
                format!("{b:?} at {z} m: need u1 > u0, v1 > v0, finite, and a depth > 0"),
            ));
        }
        _ => {}
    }
    Ok(())
}

/// The node's subscriptions: the frame topic (detections, or images for a local detector),
/// then the joint states, camera info and depth.
struct Subs {
    detections: Option<Subscriber<Detection2DArray>>,
    images: Option<Subscriber<Image>>,
    joints: Subscriber<JointState>,
    infos: Subscriber<CameraInfo>,
    depths: Subscriber<Image>,
}

/// Opens the node: subscribes to its inputs and advertises its outputs.
fn open_node(spec: &ServoSpec, local_detector: bool) -> Result<(DdsNode, Subs)> {
    let cfg = &spec.config;
    let t = &cfg.topics;
    let mut node = DdsNode::new("vservo_servo", cfg)?;
    let subs = Subs {
        joints: node.subscribe::<JointState>(&t.joint_states, TopicClass::State)?,
        infos: node.subscribe::<CameraInfo>(&t.hand_camera.camera_info, TopicClass::State)?,
        depths: node.subscribe::<Image>(&t.hand_camera.depth, TopicClass::Image)?,
        images: if local_detector {
            Some(node.subscribe::<Image>(&t.hand_camera.image, TopicClass::Image)?)
        } else {
            None
        },
        detections: if local_detector {
            None
        } else {
            Some(node.subscribe::<Detection2DArray>(&t.detections, TopicClass::State)?)
        },
    };
    let (command_topic, command_def) = match spec.command {
        CommandKind::Velocity => (
            &t.velocity_command,
            &<Float64MultiArray as crate::msg::Message>::DEF,
        ),
        CommandKind::Trajectory => (
            &t.trajectory_command,
            &<JointTrajectory as crate::msg::Message>::DEF,
        ),
        CommandKind::Twist => (
            &t.twist_command,
            &<TwistStamped as crate::msg::Message>::DEF,
        ),
    };
    node.advertise(command_topic, command_def, TopicClass::Command)?;
    node.advertise(
        &t.feature_error,
        <Float64MultiArray as crate::msg::Message>::DEF,
        TopicClass::State,
    )?;
    node.advertise(
        &t.camera_twist,
        <TwistStamped as crate::msg::Message>::DEF,
        TopicClass::State,
    )?;
    Ok((node, subs))
}

/// The robot's clock: the newest stamp received and when it arrived; "now" is that stamp plus
/// the wall time since (module doc).
#[derive(Default)]
struct RobotClock(Option<(f64, Instant)>);

impl RobotClock {
    fn note(&mut self, t: Time) {
        let ts = t.seconds();
        if self.0.is_none_or(|(l, _)| ts > l) {
            self.0 = Some((ts, Instant::now()));
        }
    }

    fn now(&self) -> f64 {
        self.0.map_or(0.0, |(t, at)| t + at.elapsed().as_secs_f64())
    }
}

/// What the node knows of the robot and its camera, from the input topics.
#[derive(Default)]
struct Inputs {
    /// The newest joint positions and when they arrived.
    q: Option<(JointVec, Instant)>,
    intr: Option<Intrinsics>,
    /// The newest depth images (at most 4).
    depths: VecDeque<DepthIn>,
    clock: RobotClock,
}

impl Inputs {
    /// Sense: reads the joint states, camera info and depth images that arrived.
    fn read(&mut self, subs: &Subs, chain: &Chain, bad_messages: &mut u64) {
        for js in drain(&subs.joints, bad_messages) {
            match joints_of(chain, &js) {
                Ok(v) => {
                    self.clock.note(js.header.stamp);
                    self.q = Some((v, Instant::now()));
                }
                Err(e) => bad(bad_messages, subs.joints.topic(), &e),
            }
        }
        if let Some(info) = drain(&subs.infos, bad_messages).pop() {
            match camera_from_info(&info) {
                Ok(c) => self.intr = Some(c.intrinsics),
                Err(e) => bad(bad_messages, subs.infos.topic(), &e),
            }
        }
        for img in drain(&subs.depths, bad_messages) {
            match image_to_depth(&img) {
                Ok((width, height, depth)) => {
                    self.depths.push_back(DepthIn {
                        stamp: img.header.stamp,
                        width,
                        height,
                        depth,
                    });
                    if self.depths.len() > 4 {
                        self.depths.pop_front();
                    }
                }
                Err(e) => bad(bad_messages, subs.depths.topic(), &e),
            }
        }
    }
}

/// The frames that arrived since the last poll, not yet detected in.
enum Pending {
    Arrays(Vec<Detection2DArray>),
    Images(Vec<Image>, String),
}

impl Pending {
    /// Takes the frame topic's messages.
    fn take(subs: &Subs, bad_messages: &mut u64) -> Self {
        match (&subs.detections, &subs.images) {
            (Some(sub), _) => Self::Arrays(drain(sub, bad_messages)),
            (None, Some(sub)) => Self::Images(drain(sub, bad_messages), sub.topic().to_owned()),
            (None, None) => Self::Arrays(Vec::new()),
        }
    }

    /// Detect: the newest frame's detections (older ones are skipped and counted), from the
    /// array or by the local detector on the image.
    fn newest(
        self,
        detector: Option<&mut Box<dyn Detector>>,
        inputs: &Inputs,
        frame_index: &mut u64,
        taken: Instant,
        s: &mut ServoSummary,
    ) -> Option<FrameIn> {
        let count = |s: &mut ServoSummary, n: usize| {
            s.frames += n as u64;
            s.frames_skipped += n.saturating_sub(1) as u64;
        };
        match self {
            Self::Arrays(arrays) => {
                count(s, arrays.len());
                let a = arrays.into_iter().last()?;
                let detections = a
                    .detections
                    .iter()
                    .filter_map(detection_box)
                    .map(|(class, score, box_px)| Detection {
                        class,
                        score,
                        box_px,
                    })
                    .collect();
                Some(FrameIn {
                    stamp: a.header.stamp,
                    taken,
                    detections,
                })
            }
            Self::Images(imgs, topic) => {
                count(s, imgs.len());
                let img = imgs.into_iter().last()?;
                let det = detector?;
                let (w, h, rgb) = crate::convert::image_to_rgb(&img)
                    .map_err(|e| bad(&mut s.bad_messages, &topic, &e))
                    .ok()?;
                let empty = Vec::new();
                let depth = inputs
                    .depths
                    .iter()
                    .rev()
                    .find(|d| d.width == w && d.height == h)
                    .map_or(&empty, |d| &d.depth);
                let obs = Observation {
                    width: w,
                    height: h,
                    rgb: &rgb,
                    depth,
                    truth_ids: None,
                    frame_index: *frame_index,
                    region: vservo_run::detector::Region::Full,
                    resize: None,
                };
                *frame_index += 1;
                let detections = det
                    .detect(&obs)
                    .map_err(|e| bad(&mut s.bad_messages, "detector", &e))
                    .ok()?;
                Some(FrameIn {
                    stamp: img.header.stamp,
                    taken,
                    detections,
                })
            }
        }
    }
}

/// The servo half of the node: the target's track, the law (made at the first detection), the
/// phase gate and the node's latencies.
struct Control {
    /// The target's class.
    class: String,
    servo: Option<BoxServo>,
    predictor: Option<Box<dyn vservo_run::Predictor>>,
    prev_box: Option<[f64; 4]>,
    last_z: Option<f64>,
    last_target: Option<Instant>,
    track: bool,
    gate: ConvergenceGate,
    times: StageTimes,
    latencies: Vec<f64>,
}

impl Control {
    /// Measure: the target among the frame's detections and its depth (the depth image of the
    /// frame's stamp, else the newest; else the last depth).
    fn measure(
        &mut self,
        f: &FrameIn,
        inputs: &Inputs,
        sc: &Scenario,
        s: &mut ServoSummary,
    ) -> Option<([f64; 4], f64)> {
        let (target, invalid) = pick(
            &f.detections,
            &self.class,
            sc.detection.threshold,
            self.prev_box.as_ref(),
        );
        s.bad_messages += invalid as u64;
        let depth = inputs
            .depths
            .iter()
            .rev()
            .find(|d| d.stamp == f.stamp)
            .or_else(|| inputs.depths.back());
        let z = target.and_then(|d| {
            depth.and_then(|dd| {
                median_depth_of(
                    &dd.depth,
                    dd.width,
                    dd.height,
                    &d.box_px,
                    sc.detection.depth_core,
                )
            })
        });
        let (d, z) = (target?, z.or(self.last_z)?);
        s.detections += 1;
        self.last_z = Some(z);
        self.prev_box = Some(d.box_px);
        self.last_target = Some(Instant::now());
        Some((d.box_px, z))
    }

    /// The law, made on the first detection: the desired view from it, the predictor's
    /// compensation, the servo phase started at `ts`.
    fn law(
        &mut self,
        spec: &ServoSpec,
        chain: &Chain,
        intr: Intrinsics,
        (box_px, z): ([f64; 4], f64),
        ts: f64,
        s: &mut ServoSummary,
    ) -> Result<&mut BoxServo> {
        let bs = match self.servo.take() {
            Some(bs) => bs,
            None => {
                let sc = &spec.scenario;
                let desired = desired_view(spec.desired, &intr, &box_px, z);
                let period = sc.clocks.control_period;
                let mut bs = BoxServo::new(chain.clone(), intr, desired, &sc.control, period)?;
                if spec.predictor.compensates() {
                    bs = bs.with_prediction(self.predictor.take(), sc.units());
                }
                bs.start_servo(ts);
                s.desired = Some(desired);
                bs
            }
        };
        Ok(self.servo.insert(bs))
    }
}

/// Control and publish: the frame's measurement through the law, its command and feature
/// error published at once, the phase gate updated. `started` is the node's start.
#[allow(clippy::too_many_arguments)]
fn serve_frame(
    ctl: &mut Control,
    f: &FrameIn,
    inputs: &mut Inputs,
    spec: &ServoSpec,
    chain: &Chain,
    out: &mut Outputs<'_>,
    watch: &mut Watchdog,
    s: &mut ServoSummary,
) -> Result<()> {
    let (Some(intr), Some((qv, _))) = (inputs.intr, inputs.q) else {
        return Ok(());
    };
    inputs.clock.note(f.stamp);
    let Some(target) = ctl.measure(f, inputs, &spec.scenario, s) else {
        return Ok(());
    };
    let ts = f.stamp.seconds();
    let track = ctl.track;
    let mut times = std::mem::take(&mut ctl.times);
    let bs = ctl.law(spec, chain, intr, target, ts, s)?;
    let w_m_c = chain.fk_frame(&qv, Frame::Camera);
    bs.push(Measurement::new(&intr, ts, target.0, target.1, w_m_c));
    let now = inputs.clock.now();
    let step = bs.step(now, &qv, track, &mut times)?;
    ctl.times = times;
    let Some(step) = step else {
        return Ok(());
    };
    let q_dot = if step.hold.is_none() {
        step.q_dot
    } else {
        JointVec::zeros()
    };
    if let Some(h) = &step.hold {
        throttled(&mut s.law_holds, || format!("servo: {h:?}; holding"));
    }
    out.command(
        Time::from_seconds(now),
        f.stamp,
        &qv,
        &q_dot,
        &step.camera_twist,
    );
    let fe = Float64MultiArray {
        data: step.feature_error.clone(),
        ..Default::default()
    };
    let topic = spec.config.topics.feature_error.clone();
    out.send(&topic, TopicClass::State, &fe);
    ctl.latencies.push(f.taken.elapsed().as_secs_f64() * 1e3);
    watch.commanded();
    s.commands += 1;
    s.first_error_px.get_or_insert(step.error_px);
    s.final_error_px = Some(step.error_px);
    if let Some(e) = &step.predictor_error {
        throttled(&mut s.predictor_errors, || {
            format!("predictor: {e}; no feed-forward")
        });
    }
    if !ctl.track && ctl.gate.update(step.error_px) {
        ctl.track = true;
        if let Some(bs) = ctl.servo.as_mut() {
            bs.start_track();
        }
        s.converged_after_s = Some(watch.start.elapsed().as_secs_f64());
    }
    Ok(())
}

/// The faults' clock (module doc): holds the arm on stale input, stops the node on input stale
/// for longer.
struct Watchdog {
    start: Instant,
    last_command: Instant,
    held: bool,
}

impl Watchdog {
    fn commanded(&mut self) {
        self.last_command = Instant::now();
        self.held = false;
    }

    /// On the first stale input (joint states first): a zero command once per control period,
    /// and after `stop_after` the reason to stop.
    fn check(
        &mut self,
        spec: &ServoSpec,
        inputs: &Inputs,
        last_target: Option<Instant>,
        out: &mut Outputs<'_>,
        s: &mut ServoSummary,
    ) -> Option<String> {
        let stale = [
            ("joint states", inputs.q.map(|(_, at)| at)),
            ("detections of the target", last_target),
        ]
        .into_iter()
        .map(|(what, at)| {
            let age = at.map_or(self.start.elapsed(), |a| a.elapsed());
            (what, age.as_secs_f64())
        })
        .find(|(_, age)| *age > spec.hold_after);
        let (what, age) = stale?;
        if self.last_command.elapsed().as_secs_f64() >= spec.scenario.clocks.control_period {
            if !self.held {
                log::warn!("no {what} for {age:.2} s: holding the arm");
            }
            let qh = inputs.q.map_or_else(JointVec::zeros, |(v, _)| v);
            let now = Time::from_seconds(inputs.clock.now());
            out.command(now, now, &qh, &JointVec::zeros(), &[0.0; 6]);
            self.commanded();
            self.held = true;
            s.holds += 1;
        }
        (age > spec.stop_after).then(|| format!("no {what} for {age:.1} s"))
    }
}

/// Runs the servo node (module doc) until `spec.seconds` pass, `stop` is set, or a fault stops
/// it. Errors only for what makes starting impossible (settings, DDS, the detector's or the
/// predictor's files).
pub fn run_servo(spec: &ServoSpec, stop: &AtomicBool) -> Result<ServoSummary> {
    validate(spec)?;
    let sc = &spec.scenario;
    let class = sc.target_class()?;
    let robot = sc.scene()?.robot;
    let chain = Chain::preset(&robot.preset, robot.d6)?;
    let mut detector: Option<Box<dyn Detector>> = match &spec.detector {
        NodeDetector::Topic => None,
        NodeDetector::Detr(dir) => {
            let d = DetrDetector::load_for_class(dir, sc.detection.threshold, &class)?;
            // refined on the depth image when one of the frame's size has arrived
            Some(Box::new(vservo_run::detector::Refined::new(
                d,
                sc.detection.refine,
            )?))
        }
    };
    let (mut node, subs) = open_node(spec, detector.is_some())?;
    let mut out = Outputs {
        node: &mut node,
        config: &spec.config,
        kind: spec.command,
        joint_names: chain.joints().iter().map(|j| j.name.clone()).collect(),
        period: sc.clocks.control_period,
        dropped: 0,
    };
    let mut ctl = Control {
        class,
        servo: None,
        predictor: spec.predictor.build(None)?,
        prev_box: None,
        last_z: None,
        last_target: None,
        track: false,
        gate: ConvergenceGate::new(sc.phases.converged_px, sc.phases.converged_frames),
        times: StageTimes::default(),
        latencies: Vec::new(),
    };
    let mut s = ServoSummary::default();
    let start = Instant::now();
    let mut watch = Watchdog {
        start,
        last_command: start,
        held: false,
    };
    let mut inputs = Inputs::default();
    let mut frame_index = 0u64;
    loop {
        let wall = start.elapsed().as_secs_f64();
        if spec.seconds.is_some_and(|end| wall >= end) || stop.load(Ordering::Relaxed) {
            break;
        }
        // The frame topic first, so that the latency counts the other inputs' decoding too.
        let pending = Pending::take(&subs, &mut s.bad_messages);
        let taken = Instant::now();
        inputs.read(&subs, &chain, &mut s.bad_messages);
        let frame = pending.newest(detector.as_mut(), &inputs, &mut frame_index, taken, &mut s);
        if let Some(f) = frame {
            serve_frame(
                &mut ctl,
                &f,
                &mut inputs,
                spec,
                &chain,
                &mut out,
                &mut watch,
                &mut s,
            )?;
        }
        if let Some(why) = watch.check(spec, &inputs, ctl.last_target, &mut out, &mut s) {
            s.stopped = Some(why);
            break;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    s.dropped = out.dropped;
    s.wall_seconds = start.elapsed().as_secs_f64();
    s.latency_ms = Latency::of(&ctl.latencies);
    Ok(s)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn repeated_faults_warn_five_times_then_every_hundredth() {
        let mut count = 0;
        let warned: Vec<u64> = (1..=1000)
            .filter(|_| throttled(&mut count, || "fault".into()))
            .collect();
        assert_eq!(count, 1000, "every fault counted");
        let want: Vec<u64> = (1..=5).chain((100..=1000).step_by(100)).collect();
        assert_eq!(warned, want);
    }

    #[test]
    fn latency_statistics_by_nearest_rank() {
        let l = Latency::of(&(1..=100).map(f64::from).collect::<Vec<_>>());
        assert_eq!(
            (l.count, l.median_ms, l.p99_ms, l.max_ms),
            (100, 50.0, 99.0, 100.0)
        );
        assert_eq!(Latency::of(&[]).count, 0);
    }

    #[test]
    fn joint_states_by_name_or_position() {
        let chain = Chain::preset("er20-1780", 0.104).unwrap();
        let q = JointVec::new(0.1, -0.2, 0.3, 0.0, -1.0, 0.2);
        let mut js = crate::convert::joint_state(&chain, Time::default(), &q, None);
        js.name.reverse();
        js.position.reverse();
        assert_eq!(joints_of(&chain, &js).unwrap(), q);
        // Without names the positions are read in the chain's order: here the reversed ones.
        js.name.clear();
        assert_eq!(
            joints_of(&chain, &js).unwrap(),
            JointVec::new(0.2, -1.0, 0.0, 0.3, -0.2, 0.1)
        );
        js.position.pop();
        assert!(joints_of(&chain, &js).unwrap_err().contains("5 positions"));
        let mut js = crate::convert::joint_state(&chain, Time::default(), &q, None);
        js.name[2] = "elbow".into();
        assert!(joints_of(&chain, &js).unwrap_err().contains("no joint"));
        js.name = Vec::new();
        js.position = vec![f64::NAN; 6];
        assert!(joints_of(&chain, &js).unwrap_err().contains("non-finite"));
    }

    #[test]
    fn centred_desired_view_keeps_or_scales_the_size() {
        let intr = Intrinsics::try_new(500.0, 500.0, 320.0, 240.0, 640, 480).unwrap();
        let d = desired_view(
            DesiredChoice::Centred { scale: 2.0 },
            &intr,
            &[10.0, 20.0, 60.0, 120.0],
            1.0,
        );
        assert_eq!(d.box_px, [270.0, 140.0, 370.0, 340.0]);
        assert_eq!(d.z, 0.5);
        let d = desired_view(
            DesiredChoice::Centred { scale: 1.0 },
            &intr,
            &[224.0, 113.0, 327.0, 225.0],
            0.5,
        );
        assert_eq!(
            d.box_px,
            [269.0, 184.0, 372.0, 296.0],
            "moved by whole pixels"
        );
    }

    #[test]
    fn bad_settings_are_refused() {
        let mut spec = ServoSpec::new(Scenario::preset("static").unwrap());
        spec.desired = DesiredChoice::Centred { scale: 0.0 };
        assert!(validate(&spec).unwrap_err().to_string().contains("scale"));
        spec.desired = DesiredChoice::Box {
            box_px: [10.0, 10.0, 5.0, 20.0],
            z: 1.0,
        };
        assert!(validate(&spec).unwrap_err().to_string().contains("u1 > u0"));
        spec.desired = DesiredChoice::Centred { scale: 1.0 };
        spec.stop_after = 0.1;
        assert!(validate(&spec).is_err());
        assert!(CommandKind::parse("effort").is_err());
        assert_eq!(CommandKind::parse("twist").unwrap(), CommandKind::Twist);
    }
}
