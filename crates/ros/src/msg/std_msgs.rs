//! `std_msgs`: the message header and multi-dimensional arrays.
//!
//! [`Float64MultiArray`] is what ros2_control's `forward_command_controller` (and so the
//! `JointGroupVelocityController`) takes: one value per joint in the controller's joint order,
//! with an empty layout.

use super::builtin_interfaces::Time;
use super::message;
use serde::{Deserialize, Serialize};

/// `std_msgs/msg/Header`: when (`stamp`) and in which frame (`frame_id`) data was taken.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Header {
    /// Acquisition time.
    pub stamp: Time,
    /// Frame the data is expressed in (a tf frame name).
    pub frame_id: String,
}
message!(
    Header,
    "std_msgs",
    "Header",
    "builtin_interfaces/Time stamp\nstring frame_id\n",
    [Time]
);

impl Header {
    /// A header at `stamp` in `frame_id`.
    #[must_use]
    pub fn new(stamp: Time, frame_id: impl Into<String>) -> Self {
        Self {
            stamp,
            frame_id: frame_id.into(),
        }
    }
}

/// `std_msgs/msg/MultiArrayDimension`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct MultiArrayDimension {
    /// Label of the dimension.
    pub label: String,
    /// Size of the dimension.
    pub size: u32,
    /// Stride of the dimension.
    pub stride: u32,
}
message!(
    MultiArrayDimension,
    "std_msgs",
    "MultiArrayDimension",
    "string label\nuint32 size\nuint32 stride\n",
    []
);

/// `std_msgs/msg/MultiArrayLayout`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct MultiArrayLayout {
    /// Dimensions, outermost first.
    pub dim: Vec<MultiArrayDimension>,
    /// Padding elements at the front of `data`.
    pub data_offset: u32,
}
message!(
    MultiArrayLayout,
    "std_msgs",
    "MultiArrayLayout",
    "std_msgs/MultiArrayDimension[] dim\nuint32 data_offset\n",
    [MultiArrayDimension]
);

/// `std_msgs/msg/Float64MultiArray`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Float64MultiArray {
    /// Layout of `data`.
    pub layout: MultiArrayLayout,
    /// The values.
    pub data: Vec<f64>,
}
message!(
    Float64MultiArray,
    "std_msgs",
    "Float64MultiArray",
    "std_msgs/MultiArrayLayout layout\nfloat64[] data\n",
    [MultiArrayLayout]
);
