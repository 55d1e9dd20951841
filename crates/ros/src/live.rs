//! `vservo ros sim`: the embedded world live on ROS 2 (and/or into an MCAP bag).
//!
//! Each step of [`run_sim`] reads the velocity commands that arrived on
//! `topics.velocity_command` (std_msgs/Float64MultiArray, one value per joint, rad/s: what a
//! ros2_control forward velocity controller takes), then publishes the step's messages
//! ([`crate::sim::SimBridge`]) on DDS and/or records them, then sleeps to keep the real-time
//! factor. The simulated arm is thus a ROS 2 robot that `vservo ros servo`, or any other node,
//! can drive.
//!
//! Faults and their defined behaviour (each logged once per occurrence as a warning and counted
//! in the [`SimSummary`]):
//! - a command that does not decode, has the wrong length or a non-finite value: ignored, the
//!   previous command stays;
//! - no command for `command_timeout` seconds of wall time while the arm moves (the commanding
//!   node vanished): the arm holds (zero velocity) until a new command comes;
//! - a sample the DDS layer does not accept: dropped, the run goes on.

use crate::config::RosConfig;
use crate::error::Result;
use crate::msg::std_msgs::Float64MultiArray;
use crate::node::{DdsNode, Subscriber};
use crate::record::{RecordSummary, Recorder};
use crate::sim::{Outgoing, SimBridge, Sink, TopicClass};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use vservo_robot::math::JointVec;
use vservo_sim::World;

/// What [`run_sim`] does.
#[derive(Debug, Clone)]
pub struct SimSpec {
    /// Topics, QoS, domain, rates.
    pub config: RosConfig,
    /// Simulated seconds to run; `None` runs until `stop` is set.
    pub seconds: Option<f64>,
    /// Publish on DDS.
    pub dds: bool,
    /// Record to this MCAP file.
    pub record: Option<PathBuf>,
    /// Wall seconds without a command after which a moving arm holds. Default 0.5.
    pub command_timeout: f64,
}

impl Default for SimSpec {
    fn default() -> Self {
        Self {
            config: RosConfig::default(),
            seconds: Some(10.0),
            dds: true,
            record: None,
            command_timeout: 0.5,
        }
    }
}

/// What a [`run_sim`] did.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SimSummary {
    /// Steps run.
    pub steps: u64,
    /// Simulated time at the end (s).
    pub sim_seconds: f64,
    /// Wall time (s).
    pub wall_seconds: f64,
    /// Messages published or recorded.
    pub messages: u64,
    /// Velocity commands applied.
    pub commands: u64,
    /// Commands rejected (malformed, wrong length, non-finite).
    pub bad_commands: u64,
    /// Times the arm held because commands stopped.
    pub holds: u64,
    /// Samples the DDS layer refused.
    pub dropped: u64,
    /// The recording, if any.
    pub record: Option<RecordSummary>,
}

struct Fanout<'a> {
    node: Option<&'a mut DdsNode>,
    recorder: Option<&'a mut Recorder>,
    messages: u64,
    dropped: u64,
}

impl Sink for Fanout<'_> {
    fn send(&mut self, msg: &Outgoing) -> Result<()> {
        self.messages += 1;
        if let Some(r) = self.recorder.as_deref_mut() {
            r.send(msg)?;
        }
        if let Some(n) = self.node.as_deref_mut()
            && let Err(e) = n.send(msg)
        {
            self.dropped += 1;
            log::warn!("{e}; sample dropped");
        }
        Ok(())
    }
}

fn take_commands(
    sub: &Subscriber<Float64MultiArray>,
    bridge: &mut SimBridge,
    s: &mut SimSummary,
) -> bool {
    let mut got = false;
    loop {
        match sub.try_take() {
            Ok(Some(m)) => {
                if m.data.len() != 6 {
                    s.bad_commands += 1;
                    log::warn!(
                        "{}: {} values, expected 6 joint velocities; ignored",
                        sub.topic(),
                        m.data.len()
                    );
                    continue;
                }
                match bridge.command_velocity(&JointVec::from_column_slice(&m.data)) {
                    Ok(()) => {
                        s.commands += 1;
                        got = true;
                    }
                    Err(e) => {
                        s.bad_commands += 1;
                        log::warn!("{}: {e}; ignored", sub.topic());
                    }
                }
            }
            Ok(None) => return got,
            Err(e) => {
                s.bad_commands += 1;
                log::warn!("{e}; ignored");
            }
        }
    }
}

/// Runs the world live (module doc). `progress(t)` sees the simulated time after each step.
pub fn run_sim(
    world: World,
    spec: &SimSpec,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(f64),
) -> Result<SimSummary> {
    let mut bridge = SimBridge::new(world, spec.config.clone())?;
    let mut node = if spec.dds {
        Some(DdsNode::new("vservo_sim", &spec.config)?)
    } else {
        None
    };
    let commands = match node.as_mut() {
        Some(n) => Some(n.subscribe::<Float64MultiArray>(
            &spec.config.topics.velocity_command,
            TopicClass::Command,
        )?),
        None => None,
    };
    let mut recorder = spec.record.as_ref().map(Recorder::create).transpose()?;
    let mut s = SimSummary {
        steps: 0,
        sim_seconds: 0.0,
        wall_seconds: 0.0,
        messages: 0,
        commands: 0,
        bad_commands: 0,
        holds: 0,
        dropped: 0,
        record: None,
    };
    let start = Instant::now();
    let mut last_command = Instant::now();
    let rtf = spec.config.rates.real_time_factor;
    let dt = bridge.dt();
    loop {
        let t = bridge.world().time();
        if spec.seconds.is_some_and(|end| t >= end - 1e-9) || stop.load(Ordering::Relaxed) {
            break;
        }
        if let Some(sub) = &commands {
            if take_commands(sub, &mut bridge, &mut s) {
                last_command = Instant::now();
            } else if bridge.commanded_velocity() != JointVec::zeros()
                && last_command.elapsed().as_secs_f64() > spec.command_timeout
            {
                log::warn!(
                    "no velocity command for {:.2} s on {}: holding the arm",
                    last_command.elapsed().as_secs_f64(),
                    sub.topic()
                );
                bridge.command_velocity(&JointVec::zeros())?;
                s.holds += 1;
            }
        }
        let mut fan = Fanout {
            node: node.as_mut(),
            recorder: recorder.as_mut(),
            messages: 0,
            dropped: 0,
        };
        bridge.step(&mut fan)?;
        s.messages += fan.messages;
        s.dropped += fan.dropped;
        s.steps += 1;
        progress(bridge.world().time());
        if rtf > 0.0 {
            let due = Duration::from_secs_f64(s.steps as f64 * dt / rtf);
            if let Some(wait) = due.checked_sub(start.elapsed()) {
                std::thread::sleep(wait);
            }
        }
    }
    s.sim_seconds = bridge.world().time();
    s.wall_seconds = start.elapsed().as_secs_f64();
    if let Some(r) = recorder {
        s.record = Some(r.finish()?);
    }
    Ok(s)
}

/// A minimal logger for the CLI: warnings and errors of every crate to stderr, one line each
/// (`warning: …`). Returns false if a logger was already installed.
pub fn log_to_stderr() -> bool {
    struct Stderr;
    impl log::Log for Stderr {
        fn enabled(&self, m: &log::Metadata) -> bool {
            m.level() <= log::Level::Warn && m.target().starts_with("vservo")
        }
        fn log(&self, r: &log::Record) {
            if self.enabled(r.metadata()) {
                let level = if r.level() == log::Level::Error {
                    "error"
                } else {
                    "warning"
                };
                eprintln!("{level}: {}", r.args());
            }
        }
        fn flush(&self) {}
    }
    static LOGGER: Stderr = Stderr;
    let ok = log::set_logger(&LOGGER).is_ok();
    if ok {
        log::set_max_level(log::LevelFilter::Warn);
    }
    ok
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn offline_run_records_a_deterministic_bag() {
        let dir = std::env::temp_dir().join(format!("vservo-ros-live-{}", std::process::id()));
        let mut spec = SimSpec {
            seconds: Some(0.1),
            dds: false,
            ..Default::default()
        };
        spec.config.rates.real_time_factor = 0.0;
        let mut bytes = Vec::new();
        for name in ["a.mcap", "b.mcap"] {
            spec.record = Some(dir.join(name));
            let s = run_sim(
                World::default_world(None).unwrap(),
                &spec,
                &AtomicBool::new(false),
                &mut |_| {},
            )
            .unwrap();
            assert_eq!(s.steps, 3);
            let r = s.record.unwrap();
            assert_eq!(r.messages["/joint_states"], 3);
            assert_eq!(r.messages["/camera/side/depth/image_raw"], 3);
            bytes.push(std::fs::read(dir.join(name)).unwrap());
        }
        assert_eq!(bytes[0], bytes[1], "same run, same bytes");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
