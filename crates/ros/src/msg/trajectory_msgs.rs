//! `trajectory_msgs`: joint trajectories, what ros2_control's `joint_trajectory_controller`
//! takes on `~/joint_trajectory`.

use super::builtin_interfaces::Duration;
use super::message;
use super::std_msgs::Header;
use serde::{Deserialize, Serialize};

/// `trajectory_msgs/msg/JointTrajectoryPoint`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct JointTrajectoryPoint {
    /// Positions (rad).
    pub positions: Vec<f64>,
    /// Velocities (rad/s).
    pub velocities: Vec<f64>,
    /// Accelerations (rad/s²).
    pub accelerations: Vec<f64>,
    /// Efforts (N m).
    pub effort: Vec<f64>,
    /// When to reach the point, from the trajectory's start.
    pub time_from_start: Duration,
}
message!(
    JointTrajectoryPoint,
    "trajectory_msgs",
    "JointTrajectoryPoint",
    "float64[] positions\nfloat64[] velocities\nfloat64[] accelerations\nfloat64[] effort\nbuiltin_interfaces/Duration time_from_start\n",
    [Duration]
);

/// `trajectory_msgs/msg/JointTrajectory`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct JointTrajectory {
    /// Start time (zero: now).
    pub header: Header,
    /// Joint names, the order of every point's vectors.
    pub joint_names: Vec<String>,
    /// The points.
    pub points: Vec<JointTrajectoryPoint>,
}
message!(
    JointTrajectory,
    "trajectory_msgs",
    "JointTrajectory",
    "std_msgs/Header header\nstring[] joint_names\ntrajectory_msgs/JointTrajectoryPoint[] points\n",
    [Header, JointTrajectoryPoint]
);
