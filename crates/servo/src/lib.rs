//! # vservo-servo
//!
//! Image-based visual servoing (Chaumette & Hutchinson, *Visual servo control I*, IEEE RAM 2006),
//! checked against ViSP 3.5: visual [`features`] with their interaction matrices, the [`task`]
//! and its law `v = −λ L̂⁺ (s − s*)` (gains in [`gain`], [`saturation`] keeping the direction,
//! the SVD core in [`linalg`]), and the robots under the camera: a free-flying camera
//! ([`camera_robot`], ViSP's `vpSimulatorCamera`) and the eye-in-hand ER20-1780 ([`arm`]).
//! Whole experiments (ViSP's four-point replay, the arm campaign, the closed loop) live in
//! `vservo-run`.
//!
//! Conventions (`vservo_robot::math`): SI units, twists `(v, ω)` in the camera frame `c`, poses
//! `a_m_b`; normalized image coordinates are dimensionless.

pub mod arm;
pub mod camera_robot;
pub mod error;
pub mod features;
pub mod gain;
pub mod linalg;
pub mod saturation;
pub mod task;

pub use error::{Error, Result};
pub use features::{BoundingBox, Feature, LogDepth, PointFeature, ThetaU};
pub use gain::Gain;
pub use saturation::VelocityLimits;
pub use task::{InteractionKind, Inversion, LawConfig, LawInput, LawOutput, Task, Workspace};
