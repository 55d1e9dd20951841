//! # vservo-ros: the ROS 2 bridge
//!
//! vservo speaks ROS 2 without a ROS installation (the paper's system runs in ROS, Hao et al.,
//! *Electronics* 2024, 13, 3487, §4.1):
//!
//! - [`msg`]: the ROS 2 message types vservo publishes and reads (`sensor_msgs`,
//!   `geometry_msgs`, `tf2_msgs`, `vision_msgs`, `trajectory_msgs`, `std_msgs`) as serde structs,
//!   with ROS and DDS type names and full `.msg` definitions;
//! - [`cdr`]: their CDR encoding with the encapsulation header, byte for byte what `rosbags`
//!   (and so `rosbag2` and the `rmw` layers) produce;
//! - [`convert`]: vservo's camera model, frames, images and poses as ROS messages (REP 103 and
//!   REP 118 conventions; the half-pixel shift of the principal point is documented there);
//! - [`record`]: a [`record::Recorder`] writing ROS 2 bags in MCAP (profile `ros2`, schemas
//!   `ros2msg`, messages `cdr`), deterministic for a given run;
//! - [`live`]: `vservo ros sim`, the embedded world as a ROS 2 robot;
//! - [`servo_node`]: `vservo ros servo`, `vservo run`'s controller on a robot over ROS 2;
//! - [`bench`]: its end-to-end latency over DDS (`vservo ros bench`).
//!
//! Times are simulation time: zero at the start of a run, in the message stamps and the MCAP
//! log times alike.

pub mod bench;
pub mod cdr;
pub mod config;
pub mod convert;
pub mod error;
pub mod live;
pub mod msg;
pub mod node;
pub mod record;
pub mod run_bag;
pub mod servo_node;
pub mod sim;

pub use error::{Error, Result};
pub use msg::{Message, MsgDef};
