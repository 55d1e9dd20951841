//! Network input is untrusted (issue 32 item 11): any participant on the DDS domain can publish
//! any bytes under the node's type names. Property tests (proptest) feed random byte strings and
//! mutated valid payloads to the CDR decoder of every message type the bridge and the servo node
//! read, and random images to the image and depth converters: each returns a value or an error,
//! never panics, and what it accepts is consistent (an image's buffer is `width × height` pixels).
#![allow(clippy::unwrap_used)]

use proptest::prelude::*;
use vservo_ros::cdr;
use vservo_ros::convert::{camera_from_info, image_to_depth, image_to_rgb};
use vservo_ros::msg::builtin_interfaces::Time;
use vservo_ros::msg::geometry_msgs::{Twist, TwistStamped};
use vservo_ros::msg::sensor_msgs::{CameraInfo, Image, JointState};
use vservo_ros::msg::std_msgs::{Float64MultiArray, Header};
use vservo_ros::msg::tf2_msgs::TFMessage;
use vservo_ros::msg::trajectory_msgs::{JointTrajectory, JointTrajectoryPoint};
use vservo_ros::msg::vision_msgs::Detection2DArray;

/// Decodes `bytes` as every message type; only panics fail.
fn decode_all(bytes: &[u8]) {
    let _ = cdr::decode::<JointState>(bytes);
    let _ = cdr::decode::<TwistStamped>(bytes);
    let _ = cdr::decode::<Float64MultiArray>(bytes);
    let _ = cdr::decode::<JointTrajectory>(bytes);
    let _ = cdr::decode::<TFMessage>(bytes);
    let _ = cdr::decode::<Detection2DArray>(bytes);
    if let Ok(info) = cdr::decode::<CameraInfo>(bytes) {
        let _ = camera_from_info(&info);
    }
    if let Ok(img) = cdr::decode::<Image>(bytes) {
        check_image(&img);
    }
}

/// The converters on `img`: an accepted image has exactly its pixels.
fn check_image(img: &Image) {
    if let Ok((w, h, rgb)) = image_to_rgb(img) {
        assert_eq!(rgb.len(), w * h * 3);
        assert_eq!((w, h), (img.width as usize, img.height as usize));
    }
    if let Ok((w, h, z)) = image_to_depth(img) {
        assert_eq!(z.len(), w * h);
    }
}

/// Valid payloads of the types the node subscribes to, to mutate.
fn valid_payloads() -> Vec<Vec<u8>> {
    let header = Header::new(Time::from_seconds(1.5), "hand_camera_optical_frame");
    let image = Image {
        header: header.clone(),
        height: 2,
        width: 3,
        encoding: "rgb8".into(),
        is_bigendian: 0,
        step: 9,
        data: (0..18).collect(),
    };
    let depth = Image {
        encoding: "32FC1".into(),
        step: 12,
        data: [1.5f32; 6].iter().flat_map(|z| z.to_le_bytes()).collect(),
        ..image.clone()
    };
    vec![
        cdr::encode(&JointState {
            header: header.clone(),
            name: (1..=6).map(|i| format!("joint_{i}")).collect(),
            position: vec![0.1; 6],
            velocity: vec![0.0; 6],
            effort: Vec::new(),
        })
        .unwrap(),
        cdr::encode(&image).unwrap(),
        cdr::encode(&depth).unwrap(),
        cdr::encode(&TwistStamped {
            header: header.clone(),
            twist: Twist::from_vector(&nalgebra::Vector6::new(0.1, 0.2, 0.3, 0.0, 0.1, 0.2)),
        })
        .unwrap(),
        cdr::encode(&Float64MultiArray {
            layout: Default::default(),
            data: vec![0.5; 6],
        })
        .unwrap(),
        cdr::encode(&JointTrajectory {
            header,
            joint_names: vec!["joint_1".into()],
            points: vec![JointTrajectoryPoint::default()],
        })
        .unwrap(),
        cdr::encode(&CameraInfo::default()).unwrap(),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic_a_decoder(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        decode_all(&bytes);
        // with a valid little-endian CDR encapsulation header, so the body is parsed
        let mut b = vec![0x00, 0x01, 0x00, 0x00];
        b.extend_from_slice(&bytes);
        decode_all(&b);
    }

    #[test]
    fn mutated_payloads_never_panic_a_decoder(
        which in 0usize..7,
        flips in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
        cut in any::<prop::sample::Index>(),
        tail in proptest::collection::vec(any::<u8>(), 0..16),
    ) {
        let mut p = valid_payloads().swap_remove(which);
        for (i, v) in &flips {
            let k = i.index(p.len());
            p[k] = *v;
        }
        decode_all(&p);
        p.truncate(cut.index(p.len() + 1));
        decode_all(&p);
        p.extend_from_slice(&tail);
        decode_all(&p);
    }

    #[test]
    fn random_images_never_panic_the_converters(
        width in prop_oneof![0u32..8, any::<u32>()],
        height in prop_oneof![0u32..8, any::<u32>()],
        step in prop_oneof![0u32..40, any::<u32>()],
        big in 0u8..3,
        encoding in prop::sample::select(vec!["rgb8", "bgr8", "rgba8", "mono8", "32FC1", "16UC1", "", "rgb8\0"]),
        data in proptest::collection::vec(any::<u8>(), 0..256),
    ) {
        let img = Image {
            header: Header::default(),
            height,
            width,
            encoding: encoding.into(),
            is_bigendian: big,
            step,
            data,
        };
        check_image(&img);
    }
}

/// The largest sizes a header can claim: the size check itself must not overflow.
#[test]
fn the_largest_claimed_sizes_are_refused_not_overflowed() {
    for encoding in ["rgb8", "rgba8", "32FC1", "16UC1"] {
        let img = Image {
            header: Header::default(),
            height: u32::MAX,
            width: u32::MAX,
            encoding: encoding.into(),
            is_bigendian: 0,
            step: u32::MAX,
            data: vec![0; 64],
        };
        assert!(image_to_rgb(&img).is_err() && image_to_depth(&img).is_err());
    }
}
