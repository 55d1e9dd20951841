//! # vservo-sim
//!
//! vservo's embedded simulator, in place of the paper's ROS + Gazebo world (Hao et al.,
//! *Electronics* 2024, 13, 3487, §4.1, Table 5, Figs. 14-20): the ER20 arm drawn from its
//! kinematics, a floor, a table and target objects of several classes ([`scene`], [`objects`]),
//! an eye-in-hand RGB-D camera on the flange and a fixed side camera, both 640×480, FOV 1.04 rad,
//! clip 0.01–5 m, 30 Hz. Images are formed by `vservo_vision::render` ([`world`]), written as PNG,
//! JPEG and APNG ([`output`]), played over time ([`play`]), and turned into PASCAL VOC detection data ([`voc`]).
//!
//! The world is deterministic: the same scene, time, joints and seed give byte-identical images.

pub mod error;
pub mod objects;
pub mod output;
pub mod play;
pub mod scene;
pub mod voc;
pub mod world;

pub use error::{Error, Result};
pub use scene::SceneConfig;
pub use world::{CameraId, ObjectTruth, World};
