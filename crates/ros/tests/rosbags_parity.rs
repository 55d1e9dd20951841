//! CDR bytes and `ros2msg` definitions against PyPI `rosbags` (fixture from
//! `tools/ros/make_fixture.sh`): for every message type, the definition is identical, every
//! sample encodes to rosbags' bytes exactly, and rosbags' bytes decode to the sample.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use serde_json::Value;
use vservo_ros::Message;
use vservo_ros::msg::{
    builtin_interfaces as bi, geometry_msgs as gm, sensor_msgs as sm, std_msgs as st, tf2_msgs,
    trajectory_msgs as tm, vision_msgs as vm,
};
use vservo_ros::{MsgDef, cdr};

const FIXTURE: &str = include_str!("fixtures/rosbags_cdr.json");

fn hex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

/// Checks one sample of type `M`: JSON value → CDR equals rosbags; rosbags' CDR → value.
fn check<M: Message + PartialEq + std::fmt::Debug>(value: &Value, cdr_hex: &str) {
    let name = M::DEF.type_name();
    let msg: M = serde_json::from_value(value.clone())
        .unwrap_or_else(|e| panic!("{name}: sample does not parse: {e}"));
    let expected = hex(cdr_hex);
    let ours = cdr::encode(&msg).unwrap();
    assert_eq!(ours, expected, "{name}: CDR bytes differ for {value}");
    let back: M = cdr::decode(&expected).unwrap();
    assert_eq!(back, msg, "{name}: decoding rosbags' bytes");
}

fn def_of(name: &str) -> Option<&'static MsgDef> {
    vservo_ros::msg::all()
        .into_iter()
        .find(|d| d.type_name() == name)
}

macro_rules! dispatch {
    ($name:expr, $value:expr, $hex:expr, [$($ty:ty),* $(,)?]) => {{
        let mut done = false;
        $(
            if $name == <$ty as Message>::DEF.type_name() {
                check::<$ty>($value, $hex);
                done = true;
            }
        )*
        assert!(done, "no Rust type for {}", $name);
    }};
}

#[test]
fn every_type_matches_rosbags() {
    let fixture: Value = serde_json::from_str(FIXTURE).unwrap();
    let types = fixture["types"].as_array().unwrap();
    assert_eq!(types.len(), vservo_ros::msg::all().len());
    let mut samples = 0;
    for t in types {
        let name = t["name"].as_str().unwrap();
        let def = def_of(name).unwrap_or_else(|| panic!("{name} is not defined in Rust"));
        assert_eq!(
            def.definition(),
            t["definition"].as_str().unwrap(),
            "{name}: ros2msg definition"
        );
        for s in t["samples"].as_array().unwrap() {
            let (v, h) = (&s["value"], s["cdr_hex"].as_str().unwrap());
            dispatch!(
                name,
                v,
                h,
                [
                    bi::Time,
                    bi::Duration,
                    st::Header,
                    st::MultiArrayDimension,
                    st::MultiArrayLayout,
                    st::Float64MultiArray,
                    gm::Vector3,
                    gm::Point,
                    gm::Quaternion,
                    gm::Pose,
                    gm::PoseStamped,
                    gm::PoseWithCovariance,
                    gm::Transform,
                    gm::TransformStamped,
                    gm::Twist,
                    gm::TwistStamped,
                    sm::RegionOfInterest,
                    sm::JointState,
                    sm::Image,
                    sm::CameraInfo,
                    tf2_msgs::TFMessage,
                    vm::Point2D,
                    vm::Pose2D,
                    vm::BoundingBox2D,
                    vm::ObjectHypothesis,
                    vm::ObjectHypothesisWithPose,
                    vm::Detection2D,
                    vm::Detection2DArray,
                    tm::JointTrajectoryPoint,
                    tm::JointTrajectory,
                ]
            );
            samples += 1;
        }
    }
    assert!(samples >= 4 * types.len());
}

/// The paper camera's `CameraInfo` equals the one computed in Python from fx = 320/tan(0.52) and
/// the pixel-centre principal point (319.5, 239.5).
#[test]
fn paper_camera_info_matches_the_reference() {
    let fixture: Value = serde_json::from_str(FIXTURE).unwrap();
    let r = &fixture["paper_camera_info"];
    let info =
        vservo_ros::convert::camera_info(&vservo_vision::Camera::default(), st::Header::default());
    let floats = |v: &Value| -> Vec<f64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    for (ours, theirs) in [
        (info.k.to_vec(), floats(&r["k"])),
        (info.p.to_vec(), floats(&r["p"])),
        (info.d.clone(), floats(&r["d"])),
    ] {
        assert_eq!(ours.len(), theirs.len());
        for (a, b) in ours.iter().zip(&theirs) {
            assert!((a - b).abs() <= 1e-12 * b.abs().max(1.0), "{a} vs {b}");
        }
    }
    assert_eq!(u64::from(info.width), r["width"].as_u64().unwrap());
    assert_eq!(u64::from(info.height), r["height"].as_u64().unwrap());
    assert_eq!(info.distortion_model, "plumb_bob");
}
