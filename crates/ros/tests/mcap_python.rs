//! The MCAP bag read back by an independent implementation: PyPI `mcap` + `mcap-ros2-support`
//! (`tools/ros/check_mcap.py`) must decode every recorded message to the values of the
//! message as built (the structs the bridge and the test made, never vservo's own decoding).
//!
//! Needs the Python venv, so it is ignored by default; `.ci/run` runs it with
//! `VSERVO_ROS_PYTHON=tools/.venv-ros/bin/python cargo test -p vservo-ros --test mcap_python --
//! --ignored`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use serde_json::{Value, json};
use std::path::PathBuf;
use vservo_robot::math::JointVec;
use vservo_ros::config::RosConfig;
use vservo_ros::config::Topics;
use vservo_ros::msg::builtin_interfaces::{Duration, Time};
use vservo_ros::msg::geometry_msgs::{Twist, TwistStamped};
use vservo_ros::msg::std_msgs::{Float64MultiArray, Header};
use vservo_ros::msg::trajectory_msgs::{JointTrajectory, JointTrajectoryPoint};
use vservo_ros::record::Recorder;
use vservo_ros::sim::{Outgoing, SimBridge, Sink, StepMessages, TopicClass};
use vservo_sim::{CameraId, World};

fn fnv1a64(data: &[u8]) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in data {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// Long integer arrays → {"len", "fnv1a64"}, as the Python side does.
fn reduce(v: Value) -> Value {
    match v {
        Value::Array(items) => {
            if items.len() > 64 && items.iter().all(Value::is_u64) {
                let bytes: Vec<u8> = items.iter().map(|x| x.as_u64().unwrap() as u8).collect();
                json!({"len": items.len(), "fnv1a64": fnv1a64(&bytes)})
            } else {
                Value::Array(items.into_iter().map(reduce).collect())
            }
        }
        Value::Object(m) => Value::Object(m.into_iter().map(|(k, v)| (k, reduce(v))).collect()),
        other => other,
    }
}

/// A message as built, in the manifest's form.
fn value<M: serde::Serialize>(msg: &M) -> Value {
    reduce(serde_json::to_value(msg).unwrap())
}

/// The step's messages as the bridge built them, in `StepMessages::encode`'s order (its doc),
/// each with the topic it must go to: the expected values come from the structs, not from
/// decoding what vservo encoded.
fn as_built(step: &StepMessages, t: &Topics) -> Vec<(String, Value)> {
    let mut out = vec![
        (t.joint_states.clone(), value(&step.joint_state)),
        (t.tf.clone(), value(&step.tf)),
    ];
    for c in &step.cameras {
        let ct = match c.camera {
            CameraId::Hand => &t.hand_camera,
            CameraId::Side => &t.side_camera,
        };
        out.push((ct.image.clone(), value(&c.image)));
        out.push((ct.camera_info.clone(), value(&c.info)));
        out.push((ct.depth.clone(), value(&c.depth)));
        out.push((ct.depth_camera_info.clone(), value(&c.info)));
        if let Some(d) = &c.detections {
            out.push((t.detections.clone(), value(d)));
        }
    }
    out
}

/// Records every message and remembers it with its value as built.
struct Both {
    recorder: Recorder,
    manifest: Vec<Value>,
}

impl Both {
    fn send(&mut self, m: &Outgoing, built: Value) {
        self.recorder.send(m).unwrap();
        self.manifest.push(json!({
            "topic": m.topic,
            "type": m.def.type_name(),
            "log_time": m.stamp.nanos(),
            "value": built,
        }));
    }
}

#[test]
#[ignore = "needs tools/.venv-ros (mcap, mcap-ros2-support); run by .ci/run"]
fn python_mcap_reads_back_every_message() {
    let python = std::env::var("VSERVO_ROS_PYTHON")
        .unwrap_or_else(|_| "../../tools/.venv-ros/bin/python".into());
    let dir = std::env::temp_dir().join(format!("vservo-ros-mcap-py-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (bag, manifest) = (dir.join("sim.mcap"), dir.join("manifest.json"));
    let mut sink = Both {
        recorder: Recorder::create(&bag).unwrap(),
        manifest: Vec::new(),
    };
    let mut config = RosConfig::default();
    config.rates.image_every = 3;
    let mut bridge = SimBridge::new(World::default_world(None).unwrap(), config).unwrap();
    bridge
        .command_velocity(&JointVec::new(0.2, -0.1, 0.05, 0.3, -0.2, 0.1))
        .unwrap();
    for k in 0..7 {
        let built = bridge.build().unwrap();
        let out = built.encode(&bridge.config().topics).unwrap();
        let want = as_built(&built, &bridge.config().topics);
        assert_eq!(out.len(), want.len());
        for (m, (topic, v)) in out.iter().zip(want) {
            assert_eq!(m.topic, topic);
            sink.send(m, v);
        }
        bridge.advance().unwrap();
        // The servo's outputs and the three command forms, as `vservo ros servo` publishes them.
        let stamp = Time::from_seconds(f64::from(k) / 30.0);
        let q_dot = vec![0.125 * f64::from(k), -0.5, 0.25, 0.0, 1.0, -2.0];
        let twist = TwistStamped {
            header: Header::new(stamp, "hand_camera_optical_frame"),
            twist: Twist::from_vector(&nalgebra::Vector6::new(0.1, 0.2, -0.3, 0.01, 0.02, 0.03)),
        };
        let velocity = Float64MultiArray {
            layout: Default::default(),
            data: q_dot.clone(),
        };
        let trajectory = JointTrajectory {
            header: Header::new(stamp, ""),
            joint_names: (1..=6).map(|i| format!("joint_{i}")).collect(),
            points: vec![JointTrajectoryPoint {
                positions: vec![0.0; 6],
                velocities: q_dot,
                accelerations: Vec::new(),
                effort: Vec::new(),
                time_from_start: Duration::from_seconds(1.0 / 30.0),
            }],
        };
        let t = &bridge.config().topics;
        for (m, v) in [
            (
                Outgoing::new(&t.camera_twist, TopicClass::State, stamp, &twist).unwrap(),
                value(&twist),
            ),
            (
                Outgoing::new(&t.velocity_command, TopicClass::Command, stamp, &velocity).unwrap(),
                value(&velocity),
            ),
            (
                Outgoing::new(
                    &t.trajectory_command,
                    TopicClass::Command,
                    stamp,
                    &trajectory,
                )
                .unwrap(),
                value(&trajectory),
            ),
        ] {
            sink.send(&m, v);
        }
    }
    let summary = sink.recorder.finish().unwrap();
    assert_eq!(summary.messages["/camera/hand/image_raw"], 3);
    std::fs::write(
        &manifest,
        serde_json::to_vec(&json!({ "messages": sink.manifest })).unwrap(),
    )
    .unwrap();
    let script: PathBuf = [env!("CARGO_MANIFEST_DIR"), "../../tools/ros/check_mcap.py"]
        .iter()
        .collect();
    let out = std::process::Command::new(&python)
        .arg(&script)
        .arg(&bag)
        .arg(&manifest)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {python}: {e}"));
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    println!("{text}");
    assert!(out.status.success(), "check_mcap.py failed:\n{text}");
    assert!(text.contains("decode to what was published"));
    std::fs::remove_dir_all(&dir).unwrap();
}
