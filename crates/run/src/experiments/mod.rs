//! Whole experiments on geometric points (no rendering), with per-iteration diagnostics, for the
//! CLI and the tests (moved here from `vservo-servo`, which keeps only features, task and law):
//! [`four_points`] (ViSP's `tutorial-ibvs-4pts`, free-flying camera) and [`arm`] (the same
//! target servoed by the ER20-1780 with the camera on its flange); [`figures`] draws both.
//! Both record their iterations as [`crate::record::StepRecord`]s.

pub mod arm;
pub mod figures;
pub mod four_points;

use serde::{Deserialize, Serialize};
use vservo_robot::math::{Pose, Vec3, pose_from_tu};

pub use vservo_servo::features::square_points;

/// A pose written as a translation (m) and a θu rotation vector (rad), for configuration files.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PoseSpec {
    /// Translation (m).
    pub translation: [f64; 3],
    /// Rotation as θu (rad), θ ∈ [0, π].
    pub theta_u: [f64; 3],
}

impl PoseSpec {
    /// From a translation (m) and a θu vector given in degrees (ViSP's `vpMath::rad` habit).
    #[must_use]
    pub fn from_deg(translation: [f64; 3], theta_u_deg: [f64; 3]) -> Self {
        Self {
            translation,
            theta_u: theta_u_deg.map(f64::to_radians),
        }
    }

    /// The pose.
    #[must_use]
    pub fn to_pose(&self) -> Pose {
        pose_from_tu(Vec3::from(self.translation), Vec3::from(self.theta_u))
    }

    /// The spec of a pose.
    #[must_use]
    pub fn from_pose(p: &Pose) -> Self {
        Self {
            translation: p.translation.vector.into(),
            theta_u: p.rotation.scaled_axis().into(),
        }
    }
}
