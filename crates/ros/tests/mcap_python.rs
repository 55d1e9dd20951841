//! The MCAP bag read back by an independent implementation: PyPI `mcap` + `mcap-ros2-support`
//! (`tools/ros/check_mcap.py`) must decode every recorded message to the published values.
//!
//! Needs the Python venv, so it is ignored by default; `.ci/run` runs it with
//! `VSERVO_ROS_PYTHON=tools/.venv-ros/bin/python cargo test -p vservo-ros --test mcap_python --
//! --ignored`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use serde_json::{Value, json};
use std::path::PathBuf;
use vservo_robot::math::JointVec;
use vservo_ros::config::RosConfig;
use vservo_ros::msg::builtin_interfaces::{Duration, Time};
use vservo_ros::msg::geometry_msgs::{Twist, TwistStamped};
use vservo_ros::msg::sensor_msgs::{CameraInfo, Image, JointState};
use vservo_ros::msg::std_msgs::{Float64MultiArray, Header};
use vservo_ros::msg::tf2_msgs::TFMessage;
use vservo_ros::msg::trajectory_msgs::{JointTrajectory, JointTrajectoryPoint};
use vservo_ros::msg::vision_msgs::Detection2DArray;
use vservo_ros::record::Recorder;
use vservo_ros::sim::{Outgoing, SimBridge, Sink, TopicClass};
use vservo_ros::{Message, cdr};
use vservo_sim::World;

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

fn value<M: Message + serde::Serialize>(payload: &[u8]) -> Value {
    reduce(serde_json::to_value(cdr::decode::<M>(payload).unwrap()).unwrap())
}

fn decoded(m: &Outgoing) -> Value {
    let p = &m.payload;
    match m.def.type_name().as_str() {
        "sensor_msgs/msg/JointState" => value::<JointState>(p),
        "sensor_msgs/msg/Image" => value::<Image>(p),
        "sensor_msgs/msg/CameraInfo" => value::<CameraInfo>(p),
        "tf2_msgs/msg/TFMessage" => value::<TFMessage>(p),
        "vision_msgs/msg/Detection2DArray" => value::<Detection2DArray>(p),
        "geometry_msgs/msg/TwistStamped" => value::<TwistStamped>(p),
        "std_msgs/msg/Float64MultiArray" => value::<Float64MultiArray>(p),
        "trajectory_msgs/msg/JointTrajectory" => value::<JointTrajectory>(p),
        t => panic!("no decoder for {t}"),
    }
}

/// Records and remembers every message.
struct Both {
    recorder: Recorder,
    manifest: Vec<Value>,
}

impl Sink for Both {
    fn send(&mut self, m: &Outgoing) -> vservo_ros::Result<()> {
        self.recorder.send(m)?;
        self.manifest.push(json!({
            "topic": m.topic,
            "type": m.def.type_name(),
            "log_time": m.stamp.nanos(),
            "value": decoded(m),
        }));
        Ok(())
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
        bridge.step(&mut sink).unwrap();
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
        for m in [
            Outgoing::new(&t.camera_twist, TopicClass::State, stamp, &twist).unwrap(),
            Outgoing::new(&t.velocity_command, TopicClass::Command, stamp, &velocity).unwrap(),
            Outgoing::new(
                &t.trajectory_command,
                TopicClass::Command,
                stamp,
                &trajectory,
            )
            .unwrap(),
        ] {
            sink.send(&m).unwrap();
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
