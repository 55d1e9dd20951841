//! `sensor_msgs`: joint states, images and camera calibration.
//!
//! Images follow REP 118: colour as `rgb8` (3 bytes per pixel, row-major, `step = 3 width`),
//! depth as `32FC1` in metres (`step = 4 width`), +∞ where nothing is within range. All images
//! here are little-endian (`is_bigendian = 0`).

use super::message;
use super::std_msgs::Header;
use serde::{Deserialize, Serialize};

/// `sensor_msgs/msg/RegionOfInterest`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct RegionOfInterest {
    /// Leftmost pixel of the region (px).
    pub x_offset: u32,
    /// Topmost pixel (px).
    pub y_offset: u32,
    /// Height (px); 0 means the full image.
    pub height: u32,
    /// Width (px); 0 means the full image.
    pub width: u32,
    /// Whether a rectified region should be computed.
    pub do_rectify: bool,
}
message!(
    RegionOfInterest,
    "sensor_msgs",
    "RegionOfInterest",
    "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n",
    []
);

/// `sensor_msgs/msg/JointState`: positions (rad), velocities (rad/s), efforts (N m) by name;
/// any of the three may be empty.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct JointState {
    /// Stamp; frame unused.
    pub header: Header,
    /// Joint names.
    pub name: Vec<String>,
    /// Positions (rad).
    pub position: Vec<f64>,
    /// Velocities (rad/s).
    pub velocity: Vec<f64>,
    /// Efforts (N m).
    pub effort: Vec<f64>,
}
message!(
    JointState,
    "sensor_msgs",
    "JointState",
    "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
    [Header]
);

/// `sensor_msgs/msg/Image`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Image {
    /// Stamp and the camera's optical frame.
    pub header: Header,
    /// Rows (px).
    pub height: u32,
    /// Columns (px).
    pub width: u32,
    /// Pixel encoding, e.g. `rgb8`, `32FC1`.
    pub encoding: String,
    /// 1 if multi-byte pixels are big-endian.
    pub is_bigendian: u8,
    /// Bytes per row.
    pub step: u32,
    /// `step × height` bytes.
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}
message!(
    Image,
    "sensor_msgs",
    "Image",
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n",
    [Header]
);

/// `sensor_msgs/msg/CameraInfo`: calibration in OpenCV's conventions (pixel centres at integer
/// coordinates); see [`crate::convert::camera_info`].
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct CameraInfo {
    /// Stamp and the camera's optical frame.
    pub header: Header,
    /// Rows (px).
    pub height: u32,
    /// Columns (px).
    pub width: u32,
    /// `plumb_bob` (D = [k1, k2, p1, p2, k3]) or another model name.
    pub distortion_model: String,
    /// Distortion coefficients.
    pub d: Vec<f64>,
    /// Row-major 3×3 intrinsic matrix `[fx 0 cx; 0 fy cy; 0 0 1]` (px).
    pub k: [f64; 9],
    /// Row-major 3×3 rectification rotation (identity for a monocular camera).
    pub r: [f64; 9],
    /// Row-major 3×4 projection matrix of the rectified image (px).
    pub p: [f64; 12],
    /// Horizontal binning (0 or 1: none).
    pub binning_x: u32,
    /// Vertical binning.
    pub binning_y: u32,
    /// Region of interest (all zero: the full image).
    pub roi: RegionOfInterest,
}
message!(
    CameraInfo,
    "sensor_msgs",
    "CameraInfo",
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nsensor_msgs/RegionOfInterest roi\n",
    [Header, RegionOfInterest]
);
