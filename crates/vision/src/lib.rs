//! # vservo-vision
//!
//! Camera models for visual servoing: pinhole [`Intrinsics`] (also built from a horizontal field
//! of view, as the paper's 640×480, 1.04 rad cameras), pixel ↔ normalized coordinates,
//! projection of camera-frame points with visibility ([`pinhole`]), Brown–Conrady distortion
//! with Newton undistortion ([`distortion`]), and the two combined in a [`Camera`] ([`camera`]).
//!
//! Conventions: the camera frame `c` has its optical axis along +z, x to the right and y down;
//! 3-D points are in metres, normalized coordinates dimensionless, pixels suffixed `_px`.
//! Poses and vectors come from `vservo_robot::math`.

pub mod camera;
pub mod distortion;
pub mod error;
pub mod pinhole;
pub mod render;
pub mod segment;

pub use camera::Camera;
pub use distortion::BrownConrady;
pub use error::{Error, Result};
pub use pinhole::{Intrinsics, PAPER_HFOV, Projection, Visibility, normalize};
