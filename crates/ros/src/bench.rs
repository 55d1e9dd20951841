//! End-to-end latency of the servo node over DDS: frame published → detection → command
//! published, measured by the peer that publishes the frames.
//!
//! [`latency_bench`] runs two DDS participants in one process, talking only through DDS: a
//! camera-and-robot (the embedded world through [`crate::sim::SimBridge`]: joint states, the
//! hand camera's image, depth, camera info and ground-truth detections, `rate_hz` frames per
//! second) and the servo node of [`crate::servo_node`]. For each frame the peer notes the wall
//! instant it published the message the node's detector starts from (the colour image for a
//! DETR, the detection array for `topic`) and the instant the node's `/vservo/camera_twist`
//! with that frame's stamp comes back; the camera twist is published right after the command.
//! The arm does not move (commands are not applied), so every frame costs the same. Frames
//! go out until the node first answers (discovery), then `frames` are measured.
//!
//! What the figure includes: CDR encoding, DDS over loopback both ways (with fragmentation of
//! the 1.2 MB depth image, and of the 0.9 MB colour image for a DETR), the node's polling (1 ms),
//! decoding, detection, the law. What it does not:
//! rendering (done before the publish instant).

use crate::config::RosConfig;
use crate::error::{Error, Result};
use crate::msg::geometry_msgs::TwistStamped;
use crate::node::{DdsNode, Subscriber};
use crate::servo_node::{Latency, NodeDetector, ServoSpec, ServoSummary, run_servo};
use crate::sim::{Outgoing, SimBridge, Sink, TopicClass};
use serde::Serialize;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use vservo_sim::World;

/// What [`latency_bench`] measured.
#[derive(Debug, Clone, Serialize)]
pub struct LatencyReport {
    /// Frames published.
    pub frames: u64,
    /// Frames whose camera twist came back.
    pub answered: u64,
    /// Frame published → camera twist received (ms).
    pub end_to_end: Latency,
    /// The node's own figure: frame taken off DDS → command published (ms).
    pub in_node: Latency,
    /// The node's summary.
    pub servo: ServoSummary,
}

/// Collects one step's messages to publish them in order.
struct Collect(Vec<Outgoing>);

impl Sink for Collect {
    fn send(&mut self, msg: &Outgoing) -> Result<()> {
        self.0.push(msg.clone());
        Ok(())
    }
}

/// The bench's frames, rendered beforehand (only what the node reads), so that rendering does
/// not compete with the node for the CPU: `frames + 1` steps, the first for discovery, each
/// with the trigger topic last (the node has the frame's depth and joints when it comes).
fn prerender(
    world: World,
    config: &RosConfig,
    frames: u64,
    trigger: &str,
) -> Result<Vec<Vec<Outgoing>>> {
    let mut bridge = SimBridge::new(world, config.clone())?;
    let wanted = [
        config.topics.joint_states.as_str(),
        config.topics.hand_camera.camera_info.as_str(),
        config.topics.hand_camera.depth.as_str(),
        trigger,
    ];
    let mut steps = Vec::with_capacity(frames as usize + 1);
    for _ in 0..=frames {
        let mut step = Collect(Vec::new());
        bridge.step(&mut step)?;
        step.0.retain(|m| wanted.contains(&m.topic.as_str()));
        step.0.sort_by_key(|m| m.topic == trigger);
        steps.push(step.0);
    }
    Ok(steps)
}

/// The stamp of a step's trigger message.
fn stamp_of(step: &[Outgoing], trigger: &str) -> Option<(i32, u32)> {
    step.iter()
        .find(|m| m.topic == trigger)
        .map(|m| (m.stamp.sec, m.stamp.nanosec))
}

fn send(node: &mut DdsNode, step: &[Outgoing]) {
    for m in step {
        if let Err(e) = node.send(m) {
            log::warn!("{e}; sample dropped");
        }
    }
}

/// Discovery (ros2-client counts matched readers only with a spinner, which this node does not
/// run): the first frame goes out until its camera twist comes back (a hold's twist, stamped
/// "now", does not count); an error after 10 s or when the node ends.
fn discover(
    node: &mut DdsNode,
    twists: &Subscriber<TwistStamped>,
    first: &[Outgoing],
    trigger: &str,
    node_ended: &dyn Fn() -> bool,
) -> Result<()> {
    let stamp = stamp_of(first, trigger);
    let t0 = Instant::now();
    loop {
        send(node, first);
        std::thread::sleep(Duration::from_millis(100));
        while let Ok(Some(t)) = twists.try_take() {
            if Some((t.header.stamp.sec, t.header.stamp.nanosec)) == stamp {
                return Ok(());
            }
        }
        if t0.elapsed() > Duration::from_secs(10) || node_ended() {
            return Err(Error::Dds(
                "the servo node did not answer within 10 s (no DDS discovery, or its detector never finds the target)".into(),
            ));
        }
    }
}

/// Sends `steps` at `rate_hz` while a second thread takes the camera twists that come back;
/// the round trip (ms) of every frame answered.
fn round_trips(
    node: &mut DdsNode,
    twists: &Subscriber<TwistStamped>,
    steps: &[Vec<Outgoing>],
    trigger: &str,
    rate_hz: f64,
) -> Vec<f64> {
    let received = std::sync::Mutex::new(Vec::<((i32, u32), Instant)>::new());
    let done = AtomicBool::new(false);
    let mut sent: BTreeMap<(i32, u32), Instant> = BTreeMap::new();
    std::thread::scope(|inner| {
        inner.spawn(|| {
            while !done.load(Ordering::Relaxed) {
                while let Ok(Some(t)) = twists.try_take() {
                    let s = t.header.stamp;
                    if let Ok(mut r) = received.lock() {
                        r.push(((s.sec, s.nanosec), Instant::now()));
                    }
                }
                std::thread::sleep(Duration::from_micros(100));
            }
        });
        let period = Duration::from_secs_f64(1.0 / rate_hz);
        let start = Instant::now();
        for (k, step) in steps.iter().enumerate() {
            if let Some(stamp) = stamp_of(step, trigger) {
                sent.insert(stamp, Instant::now());
            }
            send(node, step);
            let due = start + period * (k as u32 + 1);
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
        }
        std::thread::sleep(Duration::from_millis(500));
        done.store(true, Ordering::Relaxed);
    });
    let mut samples = Vec::new();
    for (stamp, at) in received.into_inner().unwrap_or_default() {
        if let Some(t) = sent.remove(&stamp) {
            samples.push(at.duration_since(t).as_secs_f64() * 1e3);
        }
    }
    samples
}

/// Publishes `frames` frames of `world` at `rate_hz` to a servo node run with `servo` (its
/// `config` is used by both sides; its `seconds` is ignored) and measures the round trip
/// (module doc). Waits up to 10 s for the node's first answer.
pub fn latency_bench(
    world: World,
    servo: &ServoSpec,
    frames: u64,
    rate_hz: f64,
) -> Result<LatencyReport> {
    if frames == 0 || !(rate_hz > 0.0 && rate_hz <= 1000.0) {
        return Err(Error::Config {
            field: "bench".into(),
            reason: format!(
                "need frames ≥ 1 and a rate in (0, 1000] Hz, not {frames} at {rate_hz}"
            ),
        });
    }
    let mut spec = servo.clone();
    spec.seconds = None;
    let mut config = spec.config.clone();
    config.rates.step_hz = rate_hz;
    config.rates.image_every = 1;
    let trigger = match spec.detector {
        NodeDetector::Topic => config.topics.detections.clone(),
        NodeDetector::Detr(_) => config.topics.hand_camera.image.clone(),
    };
    let steps = prerender(world, &config, frames, &trigger)?;
    let mut node = DdsNode::new("vservo_bench", &config)?;
    let twists = node.subscribe::<TwistStamped>(&config.topics.camera_twist, TopicClass::State)?;
    let stop = AtomicBool::new(false);
    std::thread::scope(|scope| {
        let handle = scope.spawn(|| run_servo(&spec, &stop));
        let ended = || handle.is_finished();
        let result = discover(&mut node, &twists, &steps[0], &trigger, &ended)
            .map(|()| round_trips(&mut node, &twists, &steps[1..], &trigger, rate_hz));
        stop.store(true, Ordering::Relaxed);
        let servo = handle
            .join()
            .map_err(|_| Error::Dds("the servo node panicked".into()))??;
        let samples = result?;
        Ok(LatencyReport {
            frames,
            answered: samples.len() as u64,
            end_to_end: Latency::of(&samples),
            in_node: servo.latency_ms,
            servo,
        })
    })
}
