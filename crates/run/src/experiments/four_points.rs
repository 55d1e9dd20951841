//! ViSP's `tutorial-ibvs-4pts`: a free-flying camera servoed onto four points.
//!
//! Scene (frames `w` world, `c` camera, `o` object, `cd` desired camera): a square of half-side
//! 0.1 m in the object's `z = 0` plane; the camera starts at `w_m_c = I` with the object at
//! `c_m_o = (0.15, −0.1, 1.0; θu = 10°, −10°, 50°)`, so `w_m_o = c_m_o(0)`; the desired view is
//! `cd_m_o = (0, 0, 0.75; 0)`. Each iteration `k` (time `t = k Δt`):
//!
//! 1. observe: `c_m_o = w_m_c⁻¹ w_m_o`, the points' features `(x, y, Z)`;
//! 2. law: [`Task::compute`] gives `v` ([`crate::task`]);
//! 3. robot: [`CameraRobot::step`] saturates and integrates, `w_m_c ← w_m_c exp(v_s Δt)`.
//!
//! [`VispVariant`] gives the settings of the six reference runs in
//! `crates/run/tests/fixtures/` (made by `tools/visp/ibvs_4pts.cpp`), which the parity test
//! replays to 1e-9.

use crate::experiments::PoseSpec;
use crate::record::{CameraPose, Features, Law, Saturation, StepRecord};
use serde::{Deserialize, Serialize};
use vservo_servo::camera_robot::CameraRobot;
use vservo_servo::error::{Error, Result};
use vservo_servo::features::square_points;
use vservo_servo::features::{Feature, PointFeature};
use vservo_servo::gain::Gain;
use vservo_servo::task::{InteractionKind, LawConfig, LawInput, Task};
use vservo_vision::{Intrinsics, Visibility};

/// Configuration of a four-point run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FourPointsConfig {
    /// The law. Default: the tutorial's, `L(s)` (current), λ = 0.5.
    pub law: LawConfig,
    /// The camera robot: Δt (default 0.04 s) and speed limits (1 m/s, π/2 rad/s).
    pub robot: CameraRobot,
    /// Iterations to run, `> 0`. Default 700.
    pub iterations: usize,
    /// Half-side of the square (m), `> 0`. Default 0.1.
    pub half_side: f64,
    /// The initial object pose in the camera frame. Default (0.15, −0.1, 1; 10°, −10°, 50°).
    pub c_m_o: PoseSpec,
    /// The desired object pose in the camera frame. Default (0, 0, 0.75; 0).
    pub cd_m_o: PoseSpec,
    /// `‖e‖₂` below which the run counts as converged (dimensionless). Default 1e-6.
    pub converged_below: f64,
    /// Stop at the first converged iteration instead of running all. Default false.
    pub stop_when_converged: bool,
    /// The camera used to report pixels and visibility (not used by the law). Default: the
    /// paper's 640×480, 1.04 rad camera.
    pub camera: Intrinsics,
}

impl Default for FourPointsConfig {
    fn default() -> Self {
        Self {
            law: LawConfig {
                interaction: InteractionKind::Current,
                ..LawConfig::default()
            },
            robot: CameraRobot::default(),
            iterations: 700,
            half_side: 0.1,
            c_m_o: PoseSpec::from_deg([0.15, -0.1, 1.0], [10.0, -10.0, 50.0]),
            cd_m_o: PoseSpec::from_deg([0.0, 0.0, 0.75], [0.0, 0.0, 0.0]),
            converged_below: 1e-6,
            stop_when_converged: false,
            camera: Intrinsics::paper(),
        }
    }
}

/// The six reference runs of `tools/visp/ibvs_4pts.cpp`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VispVariant {
    /// `L(s)`, λ = 0.5, 700 iterations (the tutorial).
    Current,
    /// `L(s*)`, λ = 0.5, 700 iterations.
    Desired,
    /// `½(L(s) + L(s*))`, λ = 0.5, 700 iterations.
    Mean,
    /// `L(s)`, λ = 0.5, continuous start μ = 4, 700 iterations.
    Continuous,
    /// `L(s)`, `vpAdaptiveGain(4, 0.4, 30)`, 200 iterations.
    Adaptive,
    /// `L(s)`, λ = 4 (the first 9 steps saturate ω_z), 200 iterations.
    Saturated,
}

impl VispVariant {
    /// Every variant.
    pub const ALL: [Self; 6] = [
        Self::Current,
        Self::Desired,
        Self::Mean,
        Self::Continuous,
        Self::Adaptive,
        Self::Saturated,
    ];

    /// The fixture's name suffix (`visp_ibvs_4pts_<name>.csv`).
    #[must_use]
    pub fn name(&self) -> &'static str {
        match self {
            Self::Current => "current",
            Self::Desired => "desired",
            Self::Mean => "mean",
            Self::Continuous => "continuous",
            Self::Adaptive => "adaptive",
            Self::Saturated => "saturated",
        }
    }

    /// The run's configuration.
    #[must_use]
    pub fn config(&self) -> FourPointsConfig {
        let base = FourPointsConfig::default();
        let law = |interaction, gain, continuous_mu| LawConfig {
            interaction,
            gain,
            continuous_mu,
            ..LawConfig::default()
        };
        let half = Gain::Constant { lambda: 0.5 };
        let (law, iterations) = match self {
            Self::Current => (law(InteractionKind::Current, half, None), 700),
            Self::Desired => (law(InteractionKind::Desired, half, None), 700),
            Self::Mean => (law(InteractionKind::Mean, half, None), 700),
            Self::Continuous => (law(InteractionKind::Current, half, Some(4.0)), 700),
            Self::Adaptive => (
                law(
                    InteractionKind::Current,
                    Gain::adaptive(4.0, 0.4, 30.0),
                    None,
                ),
                200,
            ),
            Self::Saturated => (
                law(
                    InteractionKind::Current,
                    Gain::Constant { lambda: 4.0 },
                    None,
                ),
                200,
            ),
        };
        FourPointsConfig {
            law,
            iterations,
            ..base
        }
    }
}

/// A whole run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FourPointsRun {
    /// One record per iteration run (features, law, saturation, camera pose after the step).
    pub records: Vec<StepRecord>,
    /// The first iteration with `‖e‖₂ < converged_below`, if any.
    pub first_converged: Option<usize>,
    /// `‖e‖₂` at the last iteration.
    pub final_norm_e: f64,
    /// Iterations whose command was saturated.
    pub saturated_iterations: usize,
}

/// A four-point run in one line (`vservo servo four-points --json` prints it after the
/// records).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FourPointsSummary {
    /// Iterations run.
    pub iterations: usize,
    /// The first iteration with `‖e‖₂ < converged_below`, if any.
    pub first_converged: Option<usize>,
    /// `‖e‖₂` at the last iteration.
    pub final_norm_e: f64,
    /// Iterations whose command was saturated.
    pub saturated_iterations: usize,
}

impl FourPointsRun {
    /// The run without its records.
    #[must_use]
    pub fn summary(&self) -> FourPointsSummary {
        FourPointsSummary {
            iterations: self.records.len(),
            first_converged: self.first_converged,
            final_norm_e: self.final_norm_e,
            saturated_iterations: self.saturated_iterations,
        }
    }
}

impl FourPointsConfig {
    /// Checks every parameter's range.
    pub fn validate(&self) -> Result<()> {
        self.law.validate()?;
        self.robot.validate()?;
        self.camera.validate()?;
        vservo_servo::error::check_positive("half_side", self.half_side)?;
        vservo_servo::error::check_positive("converged_below", self.converged_below)?;
        if self.iterations == 0 {
            return Err(Error::InvalidParameter {
                name: "iterations",
                value: 0.0,
                reason: "must be > 0",
            });
        }
        Ok(())
    }
}

/// Runs the four-point scenario (module doc). Errors on a bad configuration or when a point
/// goes behind the camera.
pub fn run_four_points(config: &FourPointsConfig) -> Result<FourPointsRun> {
    config.validate()?;
    let o_points = square_points(config.half_side);
    let cd_m_o = config.cd_m_o.to_pose();
    let desired = o_points
        .iter()
        .map(|p| PointFeature::from_camera_point(&(cd_m_o * nalgebra::Point3::from(*p)).coords))
        .map(|r| r.map(Feature::Point))
        .collect::<Result<Vec<_>>>()?;
    let task = Task::new(desired, config.law)?;
    let mut ws = task.workspace();
    let mut w_m_c = vservo_robot::math::Pose::identity();
    let w_m_o = w_m_c * config.c_m_o.to_pose();
    let mut e1_at_start = None;
    let mut records = Vec::with_capacity(config.iterations);
    let mut first_converged = None;
    let mut saturated_iterations = 0;
    let mut current = Vec::with_capacity(4);
    for k in 0..config.iterations {
        let t = k as f64 * config.robot.dt;
        // 1. Observe.
        let c_m_o = w_m_c.inverse() * w_m_o;
        let c_points: Vec<_> = o_points
            .iter()
            .map(|p| (c_m_o * nalgebra::Point3::from(*p)).coords)
            .collect();
        current.clear();
        for (i, c_p) in c_points.iter().enumerate() {
            let f = PointFeature::from_camera_point(c_p).map_err(|e| match e {
                Error::InvalidDepth { z, .. } => Error::InvalidDepth { index: i, z },
                other => other,
            })?;
            current.push(Feature::Point(f));
        }
        // 2. Law.
        let out = task.compute(
            &current,
            &LawInput {
                t,
                e1_at_start,
                ..LawInput::default()
            },
            &mut ws,
        )?;
        if e1_at_start.is_none() {
            e1_at_start = Some(out.e1);
        }
        // 3. Robot.
        let step = config.robot.step(&w_m_c, &out.v);
        w_m_c = step.w_m_c;
        if step.scale < 1.0 {
            saturated_iterations += 1;
        }
        if first_converged.is_none() && out.norm_e < config.converged_below {
            first_converged = Some(k);
        }
        let pixels: Vec<[f64; 2]> = c_points
            .iter()
            .map(|c_p| {
                let n = nalgebra::Point2::new(c_p.x / c_p.z, c_p.y / c_p.z);
                let px = config.camera.normalized_to_pixel(&n);
                [px.x, px.y]
            })
            .collect();
        let visible = c_points
            .iter()
            .filter(|c_p| config.camera.visibility(c_p) == Visibility::Visible)
            .count();
        records.push(StepRecord {
            camera_twist: out.v.into(),
            features: Some(Features {
                s: ws.features().to_vec(),
                e: ws.error().to_vec(),
                norm_e: out.norm_e,
                pixels,
                visible,
                error_px: None,
            }),
            law: Some(Law {
                lambda: out.lambda,
                rank: out.rank,
                singular_values: out.singular_values.into(),
            }),
            saturation: Some(Saturation {
                camera_twist_applied: step.v_applied.into(),
                saturation_scale: step.scale,
            }),
            camera: Some(CameraPose::of(&w_m_c)),
            ..StepRecord::new(k, t, None)
        });
        if config.stop_when_converged && first_converged.is_some() {
            break;
        }
    }
    let final_norm_e = records
        .last()
        .and_then(StepRecord::norm_e)
        .unwrap_or(f64::NAN);
    Ok(FourPointsRun {
        records,
        first_converged,
        final_norm_e,
        saturated_iterations,
    })
}
