//! The four-point target servoed by the ER20-1780 with the camera on its flange.
//!
//! Scene (world `w` = robot base `b`): the desired camera pose is the camera of the
//! configuration `q*` ([`ArmScenarioConfig::q_desired`]), `w_m_cd = fk_c(q*)`, and the square
//! is placed at the desired view `cd_m_o = (0, 0, 0.75; 0)` of the four-point scene:
//! `w_m_o = w_m_cd · cd_m_o` (in front of the robot, reachable by construction). A start is
//! drawn ([`draw_feasible_start`]) as `w_m_c0 = w_m_cd · Δ`, `Δ` a random pose within
//! [`StartSampling`]'s bounds, kept only if every point is in front of the camera and inside the
//! image, the flange pose `w_m_c0 · e_m_c⁻¹` has an IK solution within the joint limits (the
//! one nearest `q*`), and `κ(c_J)` is below the slow-down threshold.
//!
//! Each iteration: observe (`w_m_c = fk_c(q)`, features of the points) → law and safety
//! ([`ArmController::command`]) → integrate ([`JointIntegrator::step`]).

use crate::experiments::PoseSpec;
use crate::record::{ArmStages, CameraPose, Features, Joints, Law, StepRecord};
use nalgebra::Point3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use vservo_robot::kinematics::condition_number;
use vservo_robot::math::{JointVec, Pose, Vec3, pose_from_tu};
use vservo_robot::{Chain, Frame};
use vservo_servo::arm::{ArmCommand, ArmConfig, ArmController, JointIntegrator, JointStep};
use vservo_servo::error::{Error, Result};
use vservo_servo::features::square_points;
use vservo_servo::features::{Feature, PointFeature};
use vservo_servo::gain::Gain;
use vservo_servo::task::{InteractionKind, LawConfig, LawInput, Task};
use vservo_vision::{Intrinsics, Visibility};

/// How start poses are drawn around the desired one.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StartSampling {
    /// Each translation component of `Δ` is uniform in ±this (m). Default 0.15.
    pub translation: f64,
    /// The rotation angle of `Δ` is uniform in [0, this] (rad), about a random axis.
    /// Default 0.5 (≈ 29°).
    pub rotation: f64,
    /// Draws allowed per start. Default 1000.
    pub max_attempts: usize,
    /// Margin kept between the points and the image border (px). Default 10.
    pub margin_px: f64,
}

impl Default for StartSampling {
    fn default() -> Self {
        Self {
            translation: 0.15,
            rotation: 0.5,
            max_attempts: 1000,
            margin_px: 10.0,
        }
    }
}

/// Configuration of an arm run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ArmScenarioConfig {
    /// The law. Default: `½(L(s) + L(s*))` (mean), ViSP's adaptive gain (4, 0.4, 30).
    pub law: LawConfig,
    /// The controller's safety stages and period (Δt = 0.04 s).
    pub arm: ArmConfig,
    /// Flange offset d6 of the ER20-1780 (m). Default 0.104 (the paper).
    pub d6: f64,
    /// The configuration whose camera pose is the desired one (rad).
    /// Default (0, −0.2, 0.3, 0, −1.0, 0): camera looking forward and down.
    pub q_desired: [f64; 6],
    /// Half-side of the square (m). Default 0.1.
    pub half_side: f64,
    /// The desired object pose in the camera frame. Default (0, 0, 0.75; 0).
    pub cd_m_o: PoseSpec,
    /// Start sampling.
    pub start: StartSampling,
    /// The camera (visibility of starts and of the run). Default: the paper's 640×480, 1.04 rad.
    pub camera: Intrinsics,
    /// Iterations allowed. Default 1500.
    pub iterations: usize,
    /// `‖e‖₂` below which the run has converged. Default 1e-5.
    pub converged_below: f64,
    /// Stop at convergence. Default true.
    pub stop_when_converged: bool,
}

impl Default for ArmScenarioConfig {
    fn default() -> Self {
        Self {
            law: LawConfig {
                interaction: InteractionKind::Mean,
                gain: Gain::adaptive(4.0, 0.4, 30.0),
                ..LawConfig::default()
            },
            arm: ArmConfig::default(),
            d6: 0.104,
            q_desired: [0.0, -0.2, 0.3, 0.0, -1.0, 0.0],
            half_side: 0.1,
            cd_m_o: PoseSpec::from_deg([0.0, 0.0, 0.75], [0.0; 3]),
            start: StartSampling::default(),
            camera: Intrinsics::paper(),
            iterations: 1500,
            converged_below: 1e-5,
            stop_when_converged: true,
        }
    }
}

/// A whole arm run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ArmRun {
    /// The start configuration (rad).
    pub q_start: [f64; 6],
    /// One record per iteration run.
    pub records: Vec<StepRecord>,
    /// Whether `‖e‖₂ < converged_below` was reached.
    pub converged: bool,
    /// The first converged iteration.
    pub first_converged: Option<usize>,
    /// Iterations run.
    pub iterations: usize,
    /// Iterations where a joint velocity or position limit scaled the command.
    pub limit_scaled_iterations: usize,
    /// Iterations where the singularity stage scaled the command.
    pub singularity_scaled_iterations: usize,
    /// Smallest κ(c_J) met.
    pub min_condition: f64,
    /// Largest κ(c_J) met.
    pub max_condition: f64,
    /// Whether every point stayed visible throughout.
    pub always_visible: bool,
    /// `‖e‖₂` at the last iteration.
    pub final_norm_e: f64,
}

/// An arm run in one line (`vservo servo arm --json` prints it after the records).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ArmSummary {
    /// The start configuration (rad).
    pub q_start: [f64; 6],
    /// Whether `‖e‖₂ < converged_below` was reached.
    pub converged: bool,
    /// The first converged iteration.
    pub first_converged: Option<usize>,
    /// Iterations run.
    pub iterations: usize,
    /// `‖e‖₂` at the last iteration.
    pub final_norm_e: f64,
    /// Iterations where a joint velocity or position limit scaled the command.
    pub limit_scaled_iterations: usize,
    /// Iterations where the singularity stage scaled the command.
    pub singularity_scaled_iterations: usize,
    /// Smallest κ(c_J) met.
    pub min_condition: f64,
    /// Largest κ(c_J) met.
    pub max_condition: f64,
    /// Whether every point stayed visible throughout.
    pub always_visible: bool,
    /// The last configuration (rad), if a step was recorded.
    pub q_final: Option<[f64; 6]>,
}

impl ArmRun {
    /// The run without its records.
    #[must_use]
    pub fn summary(&self) -> ArmSummary {
        ArmSummary {
            q_start: self.q_start,
            converged: self.converged,
            first_converged: self.first_converged,
            iterations: self.iterations,
            final_norm_e: self.final_norm_e,
            limit_scaled_iterations: self.limit_scaled_iterations,
            singularity_scaled_iterations: self.singularity_scaled_iterations,
            min_condition: self.min_condition,
            max_condition: self.max_condition,
            always_visible: self.always_visible,
            q_final: self
                .records
                .last()
                .and_then(|r| r.joints.as_ref())
                .map(|j| j.q),
        }
    }
}

/// The scene built from a configuration.
#[derive(Debug, Clone)]
pub struct ArmScene {
    /// The robot.
    pub chain: Chain,
    /// The target's pose in the world, `w_m_o`.
    pub w_m_o: Pose,
    /// The desired camera pose, `w_m_cd`.
    pub w_m_cd: Pose,
    /// The points in the object frame (m).
    pub o_points: [Vec3; 4],
}

impl ArmScenarioConfig {
    /// Checks every parameter's range.
    pub fn validate(&self) -> Result<()> {
        self.law.validate()?;
        self.arm.validate()?;
        self.camera.validate()?;
        vservo_servo::error::check_positive("half_side", self.half_side)?;
        vservo_servo::error::check_positive("converged_below", self.converged_below)?;
        if self.iterations == 0 || self.start.max_attempts == 0 {
            return Err(Error::InvalidParameter {
                name: "iterations / start.max_attempts",
                value: 0.0,
                reason: "must be > 0",
            });
        }
        Ok(())
    }

    /// The scene (module doc).
    pub fn scene(&self) -> Result<ArmScene> {
        self.validate()?;
        let chain = Chain::er20_1780(self.d6)?;
        let q_d = JointVec::from(self.q_desired);
        chain.check_configuration(&q_d)?;
        let w_m_cd = chain.fk_frame(&q_d, Frame::Camera);
        Ok(ArmScene {
            w_m_o: w_m_cd * self.cd_m_o.to_pose(),
            w_m_cd,
            o_points: square_points(self.half_side),
            chain,
        })
    }
}

fn camera_points(c_m_o: &Pose, o_points: &[Vec3; 4]) -> [Vec3; 4] {
    o_points.map(|p| (c_m_o * Point3::from(p)).coords)
}

fn all_inside(camera: &Intrinsics, c_points: &[Vec3; 4], margin_px: f64) -> bool {
    c_points.iter().all(|c_p| match camera.project(c_p) {
        Ok(p) => {
            p.pixel.x >= margin_px
                && p.pixel.y >= margin_px
                && p.pixel.x <= f64::from(camera.width_px) - margin_px
                && p.pixel.y <= f64::from(camera.height_px) - margin_px
        }
        Err(_) => false,
    })
}

/// Draws a feasible start configuration (module doc) with `rng`.
pub fn draw_feasible_start(
    config: &ArmScenarioConfig,
    scene: &ArmScene,
    rng: &mut impl Rng,
) -> Result<JointVec> {
    let ik = scene.chain.analytic_ik()?;
    let q_d = JointVec::from(config.q_desired);
    let s = &config.start;
    let mut last = String::from("no draw");
    for _ in 0..s.max_attempts {
        let t = Vec3::from_fn(|_, _| rng.random_range(-1.0..=1.0) * s.translation);
        let axis = Vec3::from_fn(|_, _| rng.random_range(-1.0..=1.0));
        let Some(axis) = axis.try_normalize(1e-9) else {
            continue;
        };
        let angle = rng.random_range(0.0..=1.0) * s.rotation;
        let w_m_c0 = scene.w_m_cd * pose_from_tu(t, axis * angle);
        let c_points = camera_points(&(w_m_c0.inverse() * scene.w_m_o), &scene.o_points);
        if !all_inside(&config.camera, &c_points, s.margin_px) {
            last = "a point falls outside the image".into();
            continue;
        }
        let b_m_e = w_m_c0 * scene.chain.e_m_c().inverse();
        let q = match ik.solve_nearest(&b_m_e, &q_d) {
            Ok(sol) if sol.within_limits => sol.q,
            Ok(_) => {
                last = "IK solution outside the joint limits".into();
                continue;
            }
            Err(e) => {
                last = e.to_string();
                continue;
            }
        };
        let kappa = condition_number(&scene.chain.jacobian_local(&q, Frame::Camera));
        if kappa.is_nan() || kappa >= config.arm.condition_slowdown {
            last = format!("condition number {kappa:.1} near a singularity");
            continue;
        }
        return Ok(q);
    }
    Err(Error::NoFeasibleStart {
        attempts: s.max_attempts,
        last,
    })
}

/// Runs the arm scenario from `q_start` (module doc).
pub fn run_arm(config: &ArmScenarioConfig, q_start: &JointVec) -> Result<ArmRun> {
    let scene = config.scene()?;
    run_arm_in(config, &scene, q_start)
}

/// Draws a feasible start from `seed` (ChaCha8) and runs the scenario.
pub fn run_arm_seeded(config: &ArmScenarioConfig, seed: u64) -> Result<ArmRun> {
    run_seeded_in(config, &config.scene()?, seed)
}

fn run_seeded_in(config: &ArmScenarioConfig, scene: &ArmScene, seed: u64) -> Result<ArmRun> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let q0 = draw_feasible_start(config, scene, &mut rng)?;
    run_arm_in(config, scene, &q0)
}

/// The statistics of a campaign of seeded runs ([`run_campaign`]); its `Display` is the
/// one-line summary `vservo servo arm --runs N` prints.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Campaign {
    /// The first seed; runs use `first_seed, first_seed + 1, …`.
    pub first_seed: u64,
    /// Runs made.
    pub runs: usize,
    /// Runs that converged.
    pub converged: usize,
    /// Runs where every point stayed visible throughout.
    pub always_visible: usize,
    /// Runs where a joint limit scaled the command at least once.
    pub limit_scaled_runs: usize,
    /// Runs where the singularity stage scaled the command at least once.
    pub singularity_scaled_runs: usize,
    /// Mean iterations per run.
    pub mean_iterations: f64,
    /// Most iterations of a run.
    pub max_iterations: usize,
    /// Largest κ(c_J) met in any run.
    pub max_condition: f64,
    /// The seeds that did not converge.
    pub failed_seeds: Vec<u64>,
}

/// Runs `runs` seeded starts `first_seed, first_seed + 1, …` ([`run_arm_seeded`]) and
/// gathers their statistics. `runs = 0` is an error.
pub fn run_campaign(config: &ArmScenarioConfig, first_seed: u64, runs: usize) -> Result<Campaign> {
    if runs == 0 {
        return Err(Error::InvalidParameter {
            name: "runs",
            value: 0.0,
            reason: "must be at least 1",
        });
    }
    let scene = config.scene()?;
    let mut c = Campaign {
        first_seed,
        runs,
        ..Campaign::default()
    };
    let mut total = 0usize;
    for seed in first_seed..first_seed + runs as u64 {
        let r = run_seeded_in(config, &scene, seed)?;
        if r.converged {
            c.converged += 1;
        } else {
            c.failed_seeds.push(seed);
        }
        c.always_visible += usize::from(r.always_visible);
        c.limit_scaled_runs += usize::from(r.limit_scaled_iterations > 0);
        c.singularity_scaled_runs += usize::from(r.singularity_scaled_iterations > 0);
        total += r.iterations;
        c.max_iterations = c.max_iterations.max(r.iterations);
        c.max_condition = c.max_condition.max(r.max_condition);
    }
    c.mean_iterations = total as f64 / runs as f64;
    Ok(c)
}

impl std::fmt::Display for Campaign {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} seeded starts ({}…{}): {} converged, {} with every point always visible; mean {:.1} iterations, worst {}; command scaled by joint limits in {} runs, by the singularity stage in {}; max κ(J) {:.2}",
            self.runs,
            self.first_seed,
            self.first_seed + self.runs as u64 - 1,
            self.converged,
            self.always_visible,
            self.mean_iterations,
            self.max_iterations,
            self.limit_scaled_runs,
            self.singularity_scaled_runs,
            self.max_condition,
        )?;
        if !self.failed_seeds.is_empty() {
            write!(f, "; failed seeds {:?}", self.failed_seeds)?;
        }
        Ok(())
    }
}

/// Observe: the target's points in the camera at `w_m_c`, and their point features.
fn observe(scene: &ArmScene, w_m_c: &Pose, current: &mut Vec<Feature>) -> Result<[Vec3; 4]> {
    let c_points = camera_points(&(w_m_c.inverse() * scene.w_m_o), &scene.o_points);
    current.clear();
    for (i, c_p) in c_points.iter().enumerate() {
        let f = PointFeature::from_camera_point(c_p).map_err(|e| match e {
            Error::InvalidDepth { z, .. } => Error::InvalidDepth { index: i, z },
            other => other,
        })?;
        current.push(Feature::Point(f));
    }
    Ok(c_points)
}

/// What a run counts of its safety stages and the target's visibility.
struct Tally {
    limit_scaled: usize,
    singular_scaled: usize,
    min_condition: f64,
    max_condition: f64,
    always_visible: bool,
}

impl Tally {
    fn new() -> Self {
        Self {
            limit_scaled: 0,
            singular_scaled: 0,
            min_condition: f64::INFINITY,
            max_condition: 0.0,
            always_visible: true,
        }
    }

    fn count(&mut self, cmd: &ArmCommand, visible: usize) {
        if cmd.velocity_scale < 1.0 || cmd.position_scale < 1.0 {
            self.limit_scaled += 1;
        }
        if cmd.singularity_scale < 1.0 {
            self.singular_scaled += 1;
        }
        self.min_condition = self.min_condition.min(cmd.condition);
        self.max_condition = self.max_condition.max(cmd.condition);
        self.always_visible &= visible == 4;
    }
}

/// Record: iteration `k`'s step record (the camera at the end of the step).
#[allow(clippy::too_many_arguments)]
fn arm_record(
    config: &ArmScenarioConfig,
    (k, t): (usize, f64),
    c_points: &[Vec3],
    visible: usize,
    error: &[f64],
    q: &JointVec,
    cmd: &ArmCommand,
    step: &JointStep,
    w_m_c_next: &Pose,
) -> StepRecord {
    let pixels = c_points
        .iter()
        .map(|c_p| {
            let px = config
                .camera
                .normalized_to_pixel(&nalgebra::Point2::new(c_p.x / c_p.z, c_p.y / c_p.z));
            [px.x, px.y]
        })
        .collect();
    StepRecord {
        camera_twist: cmd.camera_twist.into(),
        features: Some(Features {
            s: Vec::new(),
            e: error.to_vec(),
            norm_e: cmd.law.norm_e,
            pixels,
            visible,
            error_px: None,
        }),
        law: Some(Law {
            lambda: cmd.law.lambda,
            rank: cmd.law.rank,
            singular_values: cmd.law.singular_values.into(),
        }),
        joints: Some(Joints {
            q: (*q).into(),
            q_dot: step.q_dot.into(),
            stages: Some(ArmStages {
                condition: cmd.condition,
                singularity_scale: cmd.singularity_scale,
                velocity_scale: cmd.velocity_scale,
                position_scale: cmd.position_scale,
                acceleration_scale: step.acceleration_scale,
            }),
        }),
        camera: Some(CameraPose::of(w_m_c_next)),
        ..StepRecord::new(k, t, None)
    }
}

fn run_arm_in(config: &ArmScenarioConfig, scene: &ArmScene, q_start: &JointVec) -> Result<ArmRun> {
    let chain = &scene.chain;
    chain.check_configuration(q_start)?;
    let controller = ArmController::new(chain.clone(), config.arm)?;
    let integrator = JointIntegrator::new(chain, config.arm.dt)?;
    let cd_m_o = config.cd_m_o.to_pose();
    let desired = camera_points(&cd_m_o, &scene.o_points)
        .iter()
        .map(|p| PointFeature::from_camera_point(p).map(Feature::Point))
        .collect::<Result<Vec<_>>>()?;
    let task = Task::new(desired, config.law)?;
    let mut ws = task.workspace();
    let (mut q, mut q_dot) = (*q_start, JointVec::zeros());
    let mut e1_at_start = None;
    let mut records = Vec::new();
    let mut first_converged = None;
    let mut tally = Tally::new();
    let mut current = Vec::with_capacity(4);
    // The camera pose at `q`, carried from one iteration's end to the next one's start.
    let mut w_m_c = chain.fk_frame(&q, Frame::Camera);
    for k in 0..config.iterations {
        let t = k as f64 * config.arm.dt;
        let c_points = observe(scene, &w_m_c, &mut current)?;
        // Law and safety.
        let input = LawInput {
            t,
            e1_at_start,
            ..LawInput::default()
        };
        let cmd = controller.command(&q, &task, &current, &input, &mut ws)?;
        e1_at_start.get_or_insert(cmd.law.e1);
        // Integrate.
        let step = integrator.step(&q, &q_dot, &cmd.q_dot)?;
        let visible = c_points
            .iter()
            .filter(|c_p| config.camera.visibility(c_p) == Visibility::Visible)
            .count();
        tally.count(&cmd, visible);
        let w_m_c_next = chain.fk_frame(&step.q, Frame::Camera);
        records.push(arm_record(
            config,
            (k, t),
            &c_points,
            visible,
            ws.error(),
            &q,
            &cmd,
            &step,
            &w_m_c_next,
        ));
        if first_converged.is_none() && cmd.law.norm_e < config.converged_below {
            first_converged = Some(k);
            if config.stop_when_converged {
                break;
            }
        }
        q = step.q;
        q_dot = step.q_dot;
        w_m_c = w_m_c_next;
    }
    Ok(ArmRun {
        q_start: (*q_start).into(),
        converged: first_converged.is_some(),
        first_converged,
        iterations: records.len(),
        final_norm_e: records
            .last()
            .and_then(StepRecord::norm_e)
            .unwrap_or(f64::NAN),
        records,
        limit_scaled_iterations: tally.limit_scaled,
        singularity_scaled_iterations: tally.singular_scaled,
        min_condition: tally.min_condition,
        max_condition: tally.max_condition,
        always_visible: tally.always_visible,
    })
}
