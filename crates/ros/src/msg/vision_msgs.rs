//! `vision_msgs` 4.1 (ROS 2 Humble and Jazzy): 2-D detections.
//!
//! A [`BoundingBox2D`] is centred: `center` is the box centre in pixels (ROS's pixel-centre
//! convention, like `CameraInfo`), `size_x`/`size_y` its width and height (px).

use super::geometry_msgs::PoseWithCovariance;
use super::message;
use super::std_msgs::Header;
use serde::{Deserialize, Serialize};

/// `vision_msgs/msg/Point2D`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Point2D {
    /// x (px).
    pub x: f64,
    /// y (px).
    pub y: f64,
}
message!(
    Point2D,
    "vision_msgs",
    "Point2D",
    "float64 x\nfloat64 y\n",
    []
);

/// `vision_msgs/msg/Pose2D`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose2D {
    /// Position (px).
    pub position: Point2D,
    /// Rotation (rad).
    pub theta: f64,
}
message!(
    Pose2D,
    "vision_msgs",
    "Pose2D",
    "vision_msgs/Point2D position\nfloat64 theta\n",
    [Point2D]
);

/// `vision_msgs/msg/BoundingBox2D`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct BoundingBox2D {
    /// Centre and rotation.
    pub center: Pose2D,
    /// Width (px).
    pub size_x: f64,
    /// Height (px).
    pub size_y: f64,
}
message!(
    BoundingBox2D,
    "vision_msgs",
    "BoundingBox2D",
    "vision_msgs/Pose2D center\nfloat64 size_x\nfloat64 size_y\n",
    [Pose2D]
);

/// `vision_msgs/msg/ObjectHypothesis`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ObjectHypothesis {
    /// Class label.
    pub class_id: String,
    /// Confidence in [0, 1].
    pub score: f64,
}
message!(
    ObjectHypothesis,
    "vision_msgs",
    "ObjectHypothesis",
    "string class_id\nfloat64 score\n",
    []
);

/// `vision_msgs/msg/ObjectHypothesisWithPose`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ObjectHypothesisWithPose {
    /// Class and score.
    pub hypothesis: ObjectHypothesis,
    /// Object pose in the header's frame (zero covariance: unknown).
    pub pose: PoseWithCovariance,
}
message!(
    ObjectHypothesisWithPose,
    "vision_msgs",
    "ObjectHypothesisWithPose",
    "vision_msgs/ObjectHypothesis hypothesis\ngeometry_msgs/PoseWithCovariance pose\n",
    [ObjectHypothesis, PoseWithCovariance]
);

/// `vision_msgs/msg/Detection2D`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Detection2D {
    /// Stamp and frame.
    pub header: Header,
    /// Class hypotheses.
    pub results: Vec<ObjectHypothesisWithPose>,
    /// Box in the image.
    pub bbox: BoundingBox2D,
    /// Tracking id (may be empty).
    pub id: String,
}
message!(
    Detection2D,
    "vision_msgs",
    "Detection2D",
    "std_msgs/Header header\nvision_msgs/ObjectHypothesisWithPose[] results\nvision_msgs/BoundingBox2D bbox\nstring id\n",
    [Header, ObjectHypothesisWithPose, BoundingBox2D]
);

/// `vision_msgs/msg/Detection2DArray`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Detection2DArray {
    /// Stamp and the camera's optical frame.
    pub header: Header,
    /// The detections.
    pub detections: Vec<Detection2D>,
}
message!(
    Detection2DArray,
    "vision_msgs",
    "Detection2DArray",
    "std_msgs/Header header\nvision_msgs/Detection2D[] detections\n",
    [Header, Detection2D]
);
