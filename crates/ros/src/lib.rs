//! # vservo-ros: ROS 2 bridge (work in progress).
