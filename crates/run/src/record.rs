//! One record type for every run: the free-flying four-point replay
//! ([`crate::experiments::four_points`]), the arm campaign ([`crate::experiments::arm`]) and
//! the closed loop ([`crate::closed_loop`]) each write one [`StepRecord`] per control step.
//!
//! A record is split as ViSP splits a servo task: what the **features** were ([`Features`]:
//! `s`, `e = s − s*`, `‖e‖₂`, the pixels), what the **law** decided ([`Law`]: λ, the rank and
//! singular values of the inverted matrix, the commanded camera twist `(v, ω)`), and what the
//! **robot** did with it ([`Joints`]: `q`, `q̇`, and, for the arm campaign, the safety stages'
//! factors [`ArmStages`]; for the free-flying camera, the saturation [`Saturation`]). Parts a run
//! does not have are `None` and absent from the JSON, which stays flat (serde `flatten`), so
//! a JSON-lines consumer reads `norm_e`, `camera_twist`, `q`, … by the same names in every run.
//!
//! Units: SI (m, rad, s); `s`, `e` in the law's feature units (normalised image coordinates for
//! points and boxes); pixels continuous (pixel `(i, j)` spans `[i, i+1) × [j, j+1)`). The
//! camera pose is the one after the step's command was applied, as ViSP's tutorial logs it.

use serde::{Deserialize, Serialize};

/// One control step of any run (module doc).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StepRecord {
    /// Control-step index (0-based).
    pub iter: usize,
    /// Time (s).
    pub t: f64,
    /// Phase of the closed loop (`None` in the geometric experiments, which only servo).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub phase: Option<Phase>,
    /// The camera twist commanded `(v, ω)` (m/s, rad/s): the law's output for the free-flying
    /// camera, `c_J q̇` of the commanded joint velocity for the arm; zero while holding or
    /// outside the servo phases.
    pub camera_twist: [f64; 6],
    /// The features the law used, when it had any.
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub features: Option<Features>,
    /// What the law computed, when it ran.
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub law: Option<Law>,
    /// The free-flying camera's twist saturation.
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub saturation: Option<Saturation>,
    /// The arm's joints, for runs with an arm.
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub joints: Option<Joints>,
    /// The camera pose after the step, when the run knows it exactly.
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub camera: Option<CameraPose>,
    /// The target's prediction, when the run tracks a target.
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub target: Option<TargetState>,
}

impl StepRecord {
    /// A record with only the step, time and phase; every other part absent.
    #[must_use]
    pub fn new(iter: usize, t: f64, phase: Option<Phase>) -> Self {
        Self {
            iter,
            t,
            phase,
            camera_twist: [0.0; 6],
            features: None,
            law: None,
            saturation: None,
            joints: None,
            camera: None,
            target: None,
        }
    }

    /// `‖e‖₂` of the features, when there were any.
    #[must_use]
    pub fn norm_e(&self) -> Option<f64> {
        self.features.as_ref().map(|f| f.norm_e)
    }
}

/// The features of one step.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Features {
    /// Current features `s` (empty when the run does not keep them).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub s: Vec<f64>,
    /// Error `e = s − s*`.
    pub e: Vec<f64>,
    /// `‖e‖₂`.
    pub norm_e: f64,
    /// The feature points' pixels `(u, v)` (px): the four points, or the box's four corners.
    pub pixels: Vec<[f64; 2]>,
    /// How many of them are inside the image.
    pub visible: usize,
    /// RMS corner error against the desired box (px), for box features.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error_px: Option<f64>,
}

/// The law's diagnostics of one step.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Law {
    /// Gain λ (1/s).
    pub lambda: f64,
    /// Rank of the inverted matrix.
    pub rank: usize,
    /// Its singular values, decreasing.
    pub singular_values: [f64; 6],
}

/// The free-flying camera's saturation of the law's twist.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Saturation {
    /// The twist applied after saturation (m/s, rad/s).
    pub camera_twist_applied: [f64; 6],
    /// Saturation factor in (0, 1] (1: not saturated).
    pub saturation_scale: f64,
}

/// The arm's joints at one step.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Joints {
    /// Joint positions before the step (rad).
    pub q: [f64; 6],
    /// Joint velocities of the step (rad/s): as commanded in the closed loop, as the integrator
    /// applied them (after its acceleration limit) in the arm campaign.
    pub q_dot: [f64; 6],
    /// The safety stages' factors, when the run records them.
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub stages: Option<ArmStages>,
}

/// The factors by which the arm's safety stages scaled the command (1: not scaled).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ArmStages {
    /// κ(c_J).
    pub condition: f64,
    /// Singularity factor.
    pub singularity_scale: f64,
    /// Joint-velocity-limit factor.
    pub velocity_scale: f64,
    /// Joint-position-limit factor.
    pub position_scale: f64,
    /// Acceleration factor of the integrator.
    pub acceleration_scale: f64,
}

/// A camera pose in the world.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CameraPose {
    /// Position `w_t_c` (m).
    pub w_t_c: [f64; 3],
    /// Orientation, θu of `w_r_c` (rad).
    pub w_tu_c: [f64; 3],
}

impl CameraPose {
    /// Of an isometry `w_m_c`.
    #[must_use]
    pub fn of(w_m_c: &nalgebra::Isometry3<f64>) -> Self {
        Self {
            w_t_c: w_m_c.translation.vector.into(),
            w_tu_c: w_m_c.rotation.scaled_axis().into(),
        }
    }
}

/// What the loop knew of the target at one step.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TargetState {
    /// Predicted target position now (m, world), when a predictor ran.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub predicted_target: Option<[f64; 3]>,
    /// Age of the measurement the law used (s).
    pub measurement_age: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parts_flatten_into_one_json_object_and_absent_parts_leave_no_key() {
        let mut r = StepRecord::new(3, 0.15, None);
        r.features = Some(Features {
            s: vec![],
            e: vec![0.5, -0.5],
            norm_e: 0.5_f64.hypot(0.5),
            pixels: vec![[1.0, 2.0]],
            visible: 1,
            error_px: None,
        });
        r.joints = Some(Joints {
            q: [0.1; 6],
            q_dot: [0.0; 6],
            stages: None,
        });
        let v = serde_json::to_value(&r).unwrap();
        let o = v.as_object().unwrap();
        for k in [
            "iter",
            "t",
            "camera_twist",
            "e",
            "norm_e",
            "pixels",
            "visible",
            "q",
            "q_dot",
        ] {
            assert!(o.contains_key(k), "{k} missing in {v}");
        }
        for k in [
            "phase",
            "s",
            "lambda",
            "rank",
            "condition",
            "w_t_c",
            "measurement_age",
        ] {
            assert!(!o.contains_key(k), "{k} present in {v}");
        }
        assert_eq!(r.norm_e(), Some(0.5_f64.hypot(0.5)));
    }
}

/// The phases of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Joint-space move to the viewing pose.
    Retract,
    /// The side camera looks for the target.
    Acquire,
    /// Joint-space move to the look-at pose.
    Approach,
    /// IBVS until the box matches the desired one.
    Servo,
    /// IBVS on the moving target.
    Track,
}

impl Phase {
    /// Its name.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Retract => "retract",
            Self::Acquire => "acquire",
            Self::Approach => "approach",
            Self::Servo => "servo",
            Self::Track => "track",
        }
    }
}

/// The records of a run.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Trace {
    /// One per control step: phase and joints always; the features, the law and the target
    /// state in the steps where the law ran.
    pub control: Vec<StepRecord>,
    /// One per camera frame.
    pub frames: Vec<FrameRecord>,
}

/// One camera frame.
#[derive(Debug, Clone, Serialize)]
pub struct FrameRecord {
    /// Capture time (s).
    pub t: f64,
    /// Phase.
    pub phase: Phase,
    /// Ground-truth box of the target (px), when visible.
    pub true_box: Option<[f64; 4]>,
    /// The detection used as the target (px).
    pub detected_box: Option<[f64; 4]>,
    /// RMS corner error of the true box against the desired box (px), when visible.
    pub error_px: Option<f64>,
    /// Target position estimated from the measurement (m, world).
    pub estimated_target: Option<[f64; 3]>,
    /// True position of the target object's frame (m, world).
    pub true_target: [f64; 3],
}
