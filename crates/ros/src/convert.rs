//! vservo's data as ROS 2 messages and back: camera calibration, images, joint states, frames.
//!
//! # Camera calibration and the half-pixel shift
//!
//! vservo's pixel coordinates (`vservo_vision::pinhole`) are continuous with pixel `(i, j)`
//! covering `[i, i + 1) × [j, j + 1)`: the centre of the top-left pixel is `(0.5, 0.5)` and a
//! centred principal point of a 640×480 camera is `(320, 240)`. ROS's `CameraInfo` follows
//! OpenCV, where pixel centres sit at integer coordinates (the top-left pixel's centre is
//! `(0, 0)`), so the same ray lands at `u_ros = u − ½`, `v_ros = v − ½`, and
//!
//! `K = [fx 0 cx−½; 0 fy cy−½; 0 0 1]`, `P = [K | 0]`, `R = I`,
//!
//! with `D = [k1, k2, p1, p2, k3]` under the `plumb_bob` model: the same Brown–Conrady model
//! on normalised coordinates that `vservo_vision::distortion` implements. [`camera_from_info`]
//! undoes the shift. Detection boxes (`vision_msgs/BoundingBox2D`) are in the same ROS pixel
//! convention: a box over pixel columns `x0..=x1` has centre `(x0 + x1)/2` and size `x1 − x0 + 1`.
//!
//! # Frames (REP 103, REP 105)
//!
//! `/tf` carries `world → base_link` (the arm's mount), `base_link → link1 → … → link5 →
//! flange` (DH frames 1…6, frame 6 being the flange), `flange → hand_camera_optical_frame`
//! (the eye-in-hand camera, z along the optical axis, x right, y down),
//! `world → side_camera_optical_frame` and `world → <object name>` for each target.
//!
//! # Images (REP 118)
//!
//! Colour as `rgb8`; depth as `32FC1`, metres along the optical axis, `+∞` where nothing lies
//! within the far clip (as vservo's renderer reports it).

use crate::error::{Error, Result};
use crate::msg::builtin_interfaces::Time;
use crate::msg::geometry_msgs::{Transform, TransformStamped, Twist, TwistStamped};
use crate::msg::sensor_msgs::{CameraInfo, Image, JointState, RegionOfInterest};
use crate::msg::std_msgs::Header;
use crate::msg::tf2_msgs::TFMessage;
use crate::msg::vision_msgs::{
    BoundingBox2D, Detection2D, Detection2DArray, ObjectHypothesis, ObjectHypothesisWithPose,
    Point2D, Pose2D,
};
use vservo_robot::Chain;
use vservo_robot::math::{JointVec, Pose};
use vservo_vision::distortion::BrownConrady;
use vservo_vision::{Camera, Intrinsics};

/// The world frame.
pub const WORLD_FRAME: &str = "world";
/// The arm's base frame.
pub const BASE_FRAME: &str = "base_link";
/// The flange (DH frame 6).
pub const FLANGE_FRAME: &str = "flange";
/// The eye-in-hand camera's optical frame.
pub const HAND_CAMERA_FRAME: &str = "hand_camera_optical_frame";
/// The side camera's optical frame.
pub const SIDE_CAMERA_FRAME: &str = "side_camera_optical_frame";

/// The offset from vservo's pixel coordinates to ROS's: `u_ros = u + PIXEL_SHIFT` (px).
pub const PIXEL_SHIFT: f64 = -0.5;

/// The `CameraInfo` of a vservo camera (module doc: `plumb_bob`, principal point shifted by
/// −½ px).
#[must_use]
pub fn camera_info(camera: &Camera, header: Header) -> CameraInfo {
    let k = &camera.intrinsics;
    let d = &camera.distortion;
    let (cx, cy) = (k.cx_px + PIXEL_SHIFT, k.cy_px + PIXEL_SHIFT);
    CameraInfo {
        header,
        height: k.height_px,
        width: k.width_px,
        distortion_model: "plumb_bob".into(),
        d: vec![d.k1, d.k2, d.p1, d.p2, d.k3],
        k: [k.fx_px, 0.0, cx, 0.0, k.fy_px, cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [
            k.fx_px, 0.0, cx, 0.0, 0.0, k.fy_px, cy, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
        binning_x: 0,
        binning_y: 0,
        roi: RegionOfInterest::default(),
    }
}

fn bad(reason: String) -> Error {
    Error::BadMessage {
        type_name: "sensor_msgs/msg/CameraInfo",
        reason,
    }
}

/// The vservo camera of a `CameraInfo` (the inverse of [`camera_info`]). Accepts `plumb_bob`
/// with 4 to 5 coefficients (k3 = 0 if absent), or no distortion model with an empty or zero
/// `D`; rejects skew, a `K` whose last row is not `[0 0 1]`, binning and ROIs.
pub fn camera_from_info(info: &CameraInfo) -> Result<Camera> {
    let k = &info.k;
    if k[1] != 0.0 || k[3] != 0.0 || k[6] != 0.0 || k[7] != 0.0 || k[8] != 1.0 {
        return Err(bad(format!(
            "K = {k:?} is not [fx 0 cx; 0 fy cy; 0 0 1] (skew or a wrong last row)"
        )));
    }
    if info.binning_x > 1 || info.binning_y > 1 {
        return Err(bad(format!(
            "binning {}×{} is not supported",
            info.binning_x, info.binning_y
        )));
    }
    if info.roi != RegionOfInterest::default() {
        return Err(bad(format!(
            "a region of interest {:?} is not supported",
            info.roi
        )));
    }
    let d = &info.d;
    let distortion = match info.distortion_model.as_str() {
        "plumb_bob" | "rational_polynomial" if d.len() >= 4 => {
            if d.len() > 5 && d[5..].iter().any(|&c| c != 0.0) {
                return Err(bad(format!(
                    "distortion model {} with D = {d:?}: only k1, k2, p1, p2, k3 are supported",
                    info.distortion_model
                )));
            }
            BrownConrady {
                k1: d[0],
                k2: d[1],
                p1: d[2],
                p2: d[3],
                k3: d.get(4).copied().unwrap_or(0.0),
            }
        }
        _ if d.iter().all(|&c| c == 0.0) => BrownConrady::default(),
        m => {
            return Err(bad(format!(
                "distortion model `{m}` with D = {d:?} is not supported (use plumb_bob)"
            )));
        }
    };
    let intrinsics = Intrinsics::try_new(
        k[0],
        k[4],
        k[2] - PIXEL_SHIFT,
        k[5] - PIXEL_SHIFT,
        info.width,
        info.height,
    )?;
    let camera = Camera::pinhole(intrinsics).with_distortion(distortion);
    camera.validate()?;
    Ok(camera)
}

/// An `rgb8` image of `width × height` pixels from row-major RGB bytes.
pub fn rgb8_image(header: Header, width: usize, height: usize, rgb: &[u8]) -> Result<Image> {
    if rgb.len() != width * height * 3 {
        return Err(Error::BadMessage {
            type_name: "sensor_msgs/msg/Image",
            reason: format!(
                "{} RGB bytes for a {width}×{height} image (expected {})",
                rgb.len(),
                width * height * 3
            ),
        });
    }
    Ok(Image {
        header,
        height: dim(height)?,
        width: dim(width)?,
        encoding: "rgb8".into(),
        is_bigendian: 0,
        step: dim(width * 3)?,
        data: rgb.to_vec(),
    })
}

/// A `32FC1` depth image (m, little-endian) from row-major depths.
pub fn depth_image(header: Header, width: usize, height: usize, depth: &[f32]) -> Result<Image> {
    if depth.len() != width * height {
        return Err(Error::BadMessage {
            type_name: "sensor_msgs/msg/Image",
            reason: format!(
                "{} depths for a {width}×{height} image (expected {})",
                depth.len(),
                width * height
            ),
        });
    }
    let mut data = Vec::with_capacity(depth.len() * 4);
    for z in depth {
        data.extend_from_slice(&z.to_le_bytes());
    }
    Ok(Image {
        header,
        height: dim(height)?,
        width: dim(width)?,
        encoding: "32FC1".into(),
        is_bigendian: 0,
        step: dim(width * 4)?,
        data,
    })
}

fn dim(n: usize) -> Result<u32> {
    u32::try_from(n).map_err(|_| Error::BadMessage {
        type_name: "sensor_msgs/msg/Image",
        reason: format!("size {n} does not fit in uint32"),
    })
}

/// Row-major RGB bytes of an `rgb8`, `bgr8`, `rgba8` or `bgra8` image, as `(width, height,
/// rgb)`. Errors name the encoding or the sizes that disagree.
pub fn image_to_rgb(img: &Image) -> Result<(usize, usize, Vec<u8>)> {
    let bad = |reason: String| Error::BadMessage {
        type_name: "sensor_msgs/msg/Image",
        reason,
    };
    let (channels, bgr) = match img.encoding.as_str() {
        "rgb8" => (3, false),
        "bgr8" => (3, true),
        "rgba8" => (4, false),
        "bgra8" => (4, true),
        e => {
            return Err(bad(format!(
                "encoding `{e}` is not a colour encoding vservo reads (rgb8, bgr8, rgba8, bgra8)"
            )));
        }
    };
    let (w, h, step) = (img.width as usize, img.height as usize, img.step as usize);
    if w == 0 || h == 0 {
        return Err(bad(format!("empty image {w}×{h}")));
    }
    if step < w * channels || img.data.len() < step * (h - 1) + w * channels {
        return Err(bad(format!(
            "{}×{} {} image with step {} needs {} bytes, has {}",
            w,
            h,
            img.encoding,
            step,
            step * h,
            img.data.len()
        )));
    }
    let mut rgb = Vec::with_capacity(w * h * 3);
    for row in 0..h {
        let line = &img.data[row * step..row * step + w * channels];
        for px in line.chunks_exact(channels) {
            if bgr {
                rgb.extend_from_slice(&[px[2], px[1], px[0]]);
            } else {
                rgb.extend_from_slice(&px[..3]);
            }
        }
    }
    Ok((w, h, rgb))
}

/// Metric depth (m) of a `32FC1` (metres) or `16UC1` (millimetres, 0 = no return) depth
/// image, as `(width, height, depth)`; pixels without a return are NaN.
pub fn image_to_depth(img: &Image) -> Result<(usize, usize, Vec<f32>)> {
    let bad = |reason: String| Error::BadMessage {
        type_name: "sensor_msgs/msg/Image",
        reason,
    };
    let bytes = match img.encoding.as_str() {
        "32FC1" => 4,
        "16UC1" | "mono16" => 2,
        e => {
            return Err(bad(format!(
                "encoding `{e}` is not a depth encoding vservo reads (32FC1 in m, 16UC1 in mm)"
            )));
        }
    };
    let (w, h, step) = (img.width as usize, img.height as usize, img.step as usize);
    if w == 0 || h == 0 {
        return Err(bad(format!("empty depth image {w}×{h}")));
    }
    if step < w * bytes || img.data.len() < step * (h - 1) + w * bytes {
        return Err(bad(format!(
            "{w}×{h} {} image with step {step} needs {} bytes, has {}",
            img.encoding,
            step * h,
            img.data.len()
        )));
    }
    let big = img.is_bigendian != 0;
    let mut depth = Vec::with_capacity(w * h);
    for row in 0..h {
        let line = &img.data[row * step..row * step + w * bytes];
        for px in line.chunks_exact(bytes) {
            let z = if bytes == 4 {
                let b = [px[0], px[1], px[2], px[3]];
                if big {
                    f32::from_be_bytes(b)
                } else {
                    f32::from_le_bytes(b)
                }
            } else {
                let b = [px[0], px[1]];
                let mm = if big {
                    u16::from_be_bytes(b)
                } else {
                    u16::from_le_bytes(b)
                };
                if mm == 0 {
                    f32::NAN
                } else {
                    f32::from(mm) / 1000.0
                }
            };
            depth.push(if z.is_finite() && z > 0.0 {
                z
            } else {
                f32::NAN
            });
        }
    }
    Ok((w, h, depth))
}

/// The joint state of the arm: names from the chain, positions (rad) and, when given,
/// velocities (rad/s).
#[must_use]
pub fn joint_state(
    chain: &Chain,
    stamp: Time,
    q: &JointVec,
    q_dot: Option<&JointVec>,
) -> JointState {
    JointState {
        header: Header::new(stamp, ""),
        name: chain.joints().iter().map(|j| j.name.clone()).collect(),
        position: q.iter().copied().collect(),
        velocity: q_dot
            .map(|v| v.iter().copied().collect())
            .unwrap_or_default(),
        effort: Vec::new(),
    }
}

/// One `parent → child` transform: `p_m_c` is the pose of the child in the parent.
#[must_use]
pub fn transform(stamp: Time, parent: &str, child: &str, p_m_c: &Pose) -> TransformStamped {
    TransformStamped {
        header: Header::new(stamp, parent),
        child_frame_id: child.into(),
        transform: Transform::from(*p_m_c),
    }
}

/// The link frame names below `base_link`: `link1` … `link5`, then `flange` (DH frame 6).
#[must_use]
pub fn link_frames() -> [&'static str; 6] {
    ["link1", "link2", "link3", "link4", "link5", FLANGE_FRAME]
}

/// The arm's transforms at `q`: `world → base_link → link1 → … → flange →
/// hand_camera_optical_frame`.
#[must_use]
pub fn arm_transforms(chain: &Chain, stamp: Time, q: &JointVec) -> Vec<TransformStamped> {
    let w_m_b = *chain.base();
    let mut out = vec![transform(stamp, WORLD_FRAME, BASE_FRAME, &w_m_b)];
    let links = chain.fk_links(q);
    let mut parent = (BASE_FRAME, w_m_b);
    for (name, w_m_l) in link_frames().into_iter().zip(links) {
        out.push(transform(
            stamp,
            parent.0,
            name,
            &(parent.1.inverse() * w_m_l),
        ));
        parent = (name, w_m_l);
    }
    out.push(transform(
        stamp,
        FLANGE_FRAME,
        HAND_CAMERA_FRAME,
        chain.e_m_c(),
    ));
    out
}

/// A `TFMessage` of the given transforms.
#[must_use]
pub fn tf_message(transforms: Vec<TransformStamped>) -> TFMessage {
    TFMessage { transforms }
}

/// One detection: class, score in [0, 1], and a box over the inclusive pixel indices
/// `[x_min, y_min, x_max, y_max]` (converted to ROS's centred box, module doc).
#[must_use]
pub fn detection(header: Header, class: &str, score: f64, bbox: [usize; 4]) -> Detection2D {
    let [x0, y0, x1, y1] = bbox.map(|v| v as f64);
    Detection2D {
        header,
        results: vec![ObjectHypothesisWithPose {
            hypothesis: ObjectHypothesis {
                class_id: class.into(),
                score,
            },
            pose: Default::default(),
        }],
        bbox: BoundingBox2D {
            center: Pose2D {
                position: Point2D {
                    x: 0.5 * (x0 + x1),
                    y: 0.5 * (y0 + y1),
                },
                theta: 0.0,
            },
            size_x: x1 - x0 + 1.0,
            size_y: y1 - y0 + 1.0,
        },
        id: String::new(),
    }
}

/// Class, score and box `[u0, v0, u1, v1]` (vservo's continuous pixel coordinates) of the
/// best hypothesis of a detection (the inverse of [`detection`]); `None` without hypotheses.
#[must_use]
pub fn detection_box(d: &Detection2D) -> Option<(String, f64, [f64; 4])> {
    let best = d
        .results
        .iter()
        .max_by(|a, b| a.hypothesis.score.total_cmp(&b.hypothesis.score))?;
    let c = &d.bbox.center.position;
    let (hx, hy) = (d.bbox.size_x / 2.0, d.bbox.size_y / 2.0);
    Some((
        best.hypothesis.class_id.clone(),
        best.hypothesis.score,
        [
            c.x - hx - PIXEL_SHIFT,
            c.y - hy - PIXEL_SHIFT,
            c.x + hx - PIXEL_SHIFT,
            c.y + hy - PIXEL_SHIFT,
        ],
    ))
}

/// A twist `[vx, vy, vz, ωx, ωy, ωz]` (m/s, rad/s) expressed in `frame`.
#[must_use]
pub fn twist_stamped(stamp: Time, frame: &str, v: &[f64; 6]) -> TwistStamped {
    TwistStamped {
        header: Header::new(stamp, frame),
        twist: Twist::from_vector(&nalgebra::Vector6::from(*v)),
    }
}

/// A `Detection2DArray` of detections in the same header.
#[must_use]
pub fn detections(header: Header, detections: Vec<Detection2D>) -> Detection2DArray {
    Detection2DArray { header, detections }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use nalgebra::{Point2, Vector3};

    fn distorted() -> Camera {
        Camera::default().with_distortion(BrownConrady {
            k1: -0.2,
            k2: 0.05,
            k3: 0.01,
            p1: 5e-4,
            p2: 1e-3,
        })
    }

    #[test]
    fn camera_info_round_trip_and_half_pixel_shift() {
        let cam = distorted();
        let info = camera_info(&cam, Header::default());
        assert_eq!(info.k[2], 319.5);
        assert_eq!(info.k[5], 239.5);
        assert_eq!(info.d, [-0.2, 0.05, 5e-4, 1e-3, 0.01]);
        assert_eq!(camera_from_info(&info).unwrap(), cam);
    }

    /// The shift is right: project a point with OpenCV's formulas on the ROS calibration and
    /// compare with vservo's pixel minus ½.
    #[test]
    fn ros_calibration_projects_to_the_same_ray() {
        let cam = distorted();
        let info = camera_info(&cam, Header::default());
        let c_p = Vector3::new(0.3, -0.2, 1.7);
        let (x, y) = (c_p.x / c_p.z, c_p.y / c_p.z);
        let [k1, k2, p1, p2, k3] = [info.d[0], info.d[1], info.d[2], info.d[3], info.d[4]];
        let r2 = x * x + y * y;
        let radial = 1.0 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2;
        let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        let u_ros = info.k[0] * xd + info.k[2];
        let v_ros = info.k[4] * yd + info.k[5];
        let ours = cam.project(&c_p).unwrap().pixel;
        assert_relative_eq!(
            Point2::new(u_ros, v_ros),
            Point2::new(ours.x - 0.5, ours.y - 0.5),
            epsilon = 1e-9
        );
    }

    #[test]
    fn unsupported_calibrations_are_named() {
        let mut info = camera_info(&Camera::default(), Header::default());
        info.k[1] = 0.1;
        assert!(
            camera_from_info(&info)
                .unwrap_err()
                .to_string()
                .contains("skew")
        );
        let mut info = camera_info(&Camera::default(), Header::default());
        info.distortion_model = "equidistant".into();
        info.d = vec![0.1, 0.0, 0.0, 0.0];
        assert!(
            camera_from_info(&info)
                .unwrap_err()
                .to_string()
                .contains("equidistant")
        );
        info.d.clear();
        assert!(camera_from_info(&info).is_ok());
    }

    #[test]
    fn images_check_their_sizes_and_encodings() {
        let img = rgb8_image(Header::default(), 2, 1, &[1, 2, 3, 4, 5, 6]).unwrap();
        assert_eq!(image_to_rgb(&img).unwrap(), (2, 1, vec![1, 2, 3, 4, 5, 6]));
        let mut bgr = img.clone();
        bgr.encoding = "bgr8".into();
        assert_eq!(image_to_rgb(&bgr).unwrap().2, [3, 2, 1, 6, 5, 4]);
        let mut mono = img.clone();
        mono.encoding = "mono16".into();
        assert!(
            image_to_rgb(&mono)
                .unwrap_err()
                .to_string()
                .contains("mono16")
        );
        let mut short = img;
        short.data.pop();
        assert!(image_to_rgb(&short).is_err());
        assert!(rgb8_image(Header::default(), 2, 2, &[0; 6]).is_err());
        let d = depth_image(Header::default(), 1, 1, &[1.5]).unwrap();
        assert_eq!(d.data, 1.5f32.to_le_bytes());
    }

    #[test]
    fn arm_transforms_compose_to_the_camera_pose() {
        let chain = Chain::preset("er20-1780", 0.104).unwrap();
        let q = JointVec::new(0.1, -0.4, 0.3, 0.2, 0.9, -0.5);
        let tfs = arm_transforms(&chain, Time::default(), &q);
        let mut w_m = Pose::identity();
        for t in &tfs {
            w_m *= t.transform.try_isometry().unwrap();
        }
        assert_eq!(tfs.last().unwrap().child_frame_id, HAND_CAMERA_FRAME);
        assert_relative_eq!(
            w_m,
            chain.fk_frame(&q, vservo_robot::Frame::Camera),
            epsilon = 1e-12
        );
    }

    #[test]
    fn detection_boxes_use_pixel_centres() {
        let d = detection(Header::default(), "bottle", 0.9, [10, 20, 19, 29]);
        assert_eq!(d.bbox.center.position, Point2D { x: 14.5, y: 24.5 });
        assert_eq!((d.bbox.size_x, d.bbox.size_y), (10.0, 10.0));
        let (class, score, b) = detection_box(&d).unwrap();
        assert_eq!((class.as_str(), score), ("bottle", 0.9));
        assert_eq!(b, [10.0, 20.0, 20.0, 30.0], "columns 10…19 span [10, 20)");
        let empty = Detection2D {
            results: Vec::new(),
            ..d
        };
        assert!(detection_box(&empty).is_none());
    }

    #[test]
    fn depth_images_in_metres_and_millimetres() {
        let d = depth_image(Header::default(), 2, 1, &[1.5, f32::INFINITY]).unwrap();
        let (w, h, z) = image_to_depth(&d).unwrap();
        assert_eq!((w, h, z[0]), (2, 1, 1.5));
        assert!(z[1].is_nan(), "no return is NaN");
        let mm = Image {
            encoding: "16UC1".into(),
            step: 4,
            data: [1234u16.to_le_bytes(), 0u16.to_le_bytes()].concat(),
            ..d.clone()
        };
        let (_, _, z) = image_to_depth(&mm).unwrap();
        assert!((z[0] - 1.234).abs() < 1e-6 && z[1].is_nan());
        let rgb = Image {
            encoding: "rgb8".into(),
            ..d.clone()
        };
        assert!(
            image_to_depth(&rgb)
                .unwrap_err()
                .to_string()
                .contains("rgb8")
        );
        let short = Image {
            data: vec![0; 5],
            ..d
        };
        assert!(image_to_depth(&short).is_err());
    }
}
