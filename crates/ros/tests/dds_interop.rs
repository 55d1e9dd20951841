//! Interoperability with a real DDS peer: Eclipse Cyclone DDS through PyPI `cyclonedds`
//! (`tools/ros/dds_peer.py`), both ways, field by field.
//!
//! The peer publishes joint states (reliable) and 640×480 rgb8 images (best effort, fragmented)
//! and subscribes to the velocity command topic; this side subscribes to both and publishes the
//! commands. Every joint state must arrive, once, equal to the peer's formula; every image that
//! arrives must be equal and at least one must; the peer checks every command likewise.
//!
//! DDS discovery needs multicast, which only works on loopback in a private network namespace
//! here, so the test is ignored by default and `.ci/run` runs it inside `unshare -n` (lo up,
//! multicast on, 224.0.0.0/4 routed to lo) with `VSERVO_ROS_PYTHON` set to the venv's python.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use vservo_ros::config::RosConfig;
use vservo_ros::msg::sensor_msgs::{Image, JointState};
use vservo_ros::msg::std_msgs::Float64MultiArray;
use vservo_ros::node::DdsNode;
use vservo_ros::sim::TopicClass;

const COUNT: usize = 300;
const IMAGES: usize = 20;

fn expected_joint_state(i: usize) -> JointState {
    let f = i as f64;
    JointState {
        header: vservo_ros::msg::std_msgs::Header::new(
            vservo_ros::msg::builtin_interfaces::Time {
                sec: i as i32,
                nanosec: 1000 * i as u32,
            },
            "peer",
        ),
        name: (1..=6).map(|j| format!("joint_{j}")).collect(),
        position: (0..6).map(|j| f * 0.001 + j as f64 * 0.25).collect(),
        velocity: (0..6).map(|j| -(j as f64) * 0.5).collect(),
        effort: Vec::new(),
    }
}

fn check_image(img: &Image) -> Result<(), String> {
    let i = img.header.stamp.sec as usize;
    let ok_meta = (
        img.width,
        img.height,
        img.encoding.as_str(),
        img.step,
        img.is_bigendian,
    ) == (640, 480, "rgb8", 1920, 0)
        && img.header.frame_id == "peer_camera"
        && img.header.stamp.nanosec == 0;
    if !ok_meta || img.data.len() != 640 * 480 * 3 {
        return Err(format!(
            "image {i}: {}×{} {} step {} frame {:?}, {} bytes",
            img.width,
            img.height,
            img.encoding,
            img.step,
            img.header.frame_id,
            img.data.len()
        ));
    }
    for (k, &b) in img.data.iter().enumerate() {
        if b != ((7 * k + i) % 256) as u8 {
            return Err(format!("image {i}: byte {k} is {b}"));
        }
    }
    Ok(())
}

#[test]
#[ignore = "needs a network namespace with multicast on lo and tools/.venv-ros; run by .ci/run"]
fn cyclonedds_peer_both_ways() {
    let python = std::env::var("VSERVO_ROS_PYTHON")
        .unwrap_or_else(|_| "../../tools/.venv-ros/bin/python".into());
    let domain: u16 = std::env::var("VSERVO_ROS_DOMAIN")
        .ok()
        .and_then(|d| d.parse().ok())
        .unwrap_or(42);
    let mut config = RosConfig {
        domain_id: domain,
        ..Default::default()
    };
    config.qos.depth = COUNT as u32;
    let mut node = DdsNode::new("vservo_interop", &config).unwrap();
    let t = config.topics.clone();
    let js = node
        .subscribe::<JointState>(&t.joint_states, TopicClass::State)
        .unwrap();
    let img = node
        .subscribe::<Image>(&t.hand_camera.image, TopicClass::Image)
        .unwrap();
    node.advertise(
        &t.velocity_command,
        <Float64MultiArray as vservo_ros::Message>::DEF,
        TopicClass::Command,
    )
    .unwrap();

    let script: PathBuf = [env!("CARGO_MANIFEST_DIR"), "../../tools/ros/dds_peer.py"]
        .iter()
        .collect();
    let peer = Command::new(&python)
        .arg(&script)
        .args(["--domain", &domain.to_string()])
        .args([
            "--count",
            &COUNT.to_string(),
            "--images",
            &IMAGES.to_string(),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {python}: {e}"));

    let deadline = Instant::now() + Duration::from_secs(60);
    let (mut states, mut images, mut errors) = (Vec::new(), 0usize, Vec::new());
    let drain = |states: &mut Vec<JointState>, images: &mut usize, errors: &mut Vec<String>| {
        while let Some(m) = js.try_take().unwrap() {
            states.push(m);
        }
        while let Some(m) = img.try_take().unwrap() {
            *images += 1;
            if let Err(e) = check_image(&m) {
                errors.push(e);
            }
        }
    };
    // The peer publishes only once its writer and command reader have matched us, so the
    // first joint state means discovery is done (ros2-client's subscription_count needs a
    // running spinner, which this node does not have).
    while states.is_empty() {
        assert!(Instant::now() < deadline, "the peer never matched");
        drain(&mut states, &mut images, &mut errors);
        std::thread::sleep(Duration::from_millis(10));
    }
    std::thread::sleep(Duration::from_millis(500));
    for i in 0..COUNT {
        let cmd = Float64MultiArray {
            layout: Default::default(),
            data: (0..6).map(|j| i as f64 + 0.5 * j as f64).collect(),
        };
        node.publish(&t.velocity_command, TopicClass::Command, &cmd)
            .unwrap();
        drain(&mut states, &mut images, &mut errors);
        std::thread::sleep(Duration::from_millis(3));
    }
    while states.len() < COUNT && Instant::now() < deadline {
        drain(&mut states, &mut images, &mut errors);
        std::thread::sleep(Duration::from_millis(10));
    }
    let out = peer.wait_with_output().unwrap();
    drain(&mut states, &mut images, &mut errors);
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("peer: {stdout}{}", String::from_utf8_lossy(&out.stderr));
    println!(
        "received {} joint states, {images} images (of {IMAGES} sent best effort)",
        states.len()
    );

    // This side: nothing lost on the reliable topic, in order, equal field by field.
    assert_eq!(states.len(), COUNT, "joint states lost on a reliable topic");
    for (i, s) in states.iter().enumerate() {
        assert_eq!(*s, expected_joint_state(i), "joint state {i}");
    }
    assert!(errors.is_empty(), "{errors:?}");
    assert!(images >= 1, "no fragmented image arrived");
    // The peer's side.
    let report: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(report["commands"], COUNT, "{report}");
    assert_eq!(
        report["command_errors"].as_array().unwrap().len(),
        0,
        "{report}"
    );
    assert!(out.status.success(), "{report}");
}
