//! The closed loop of the paper's Fig. 13, stage by stage: render → detect → features →
//! (predict) → law → integrate, on the embedded world.
//!
//! Per physics tick (`clocks.physics_hz`), in this order:
//! 1. **frame** (every camera period): the world is placed at the tick's time, the hand camera is
//!    rendered, the detector runs, and the target's detection becomes a *measurement*: its box
//!    (px), its depth `Z` (median of the depth pixels in the box's core), the camera pose
//!    `w_m_c(q)` at capture, and the target position `p = w_m_c · Z (x, y, 1)` of the box
//!    centre, all stamped with the capture time. It reaches the law `latency_frames` camera
//!    periods later.
//! 2. **control** (every control period): the phase machine picks the command:
//!    - *retract*: a joint-space move from the seeded start to the viewing pose `view_q`;
//!    - *acquire*: the side camera's detection, back-projected with its depth, locates the
//!      target; the arm turns the hand camera onto a look-at pose `approach_distance` away
//!      (analytic IK nearest the current joints) with a joint-space move;
//!    - *servo*: eye-in-hand IBVS on the box, `q̇ = −λ J⁺ e − J⁺ ∂e/∂t`, `J = L̂ c_J`
//!      (`vservo_servo::arm`, with its singularity and joint-limit stages), until the RMS corner
//!      error stays below `converged_px` for `converged_frames` control steps;
//!    - *track*: the same law while the target moves (its motion clock starts at the first
//!      convergence and never restarts: a target lost in the track phase and found again by
//!      the side camera is tracked again as soon as the approach ends, without a second
//!      servo phase). The report's tracking phase runs from the first convergence to the end.
//!
//!    With a predictor (anything but `none`), the latest measurement is moved to the present
//!    (in the servo phase with zero target motion, as `hold`; the predictor itself runs in the
//!    track phase, on the measurements since its start, because while the camera swings from the
//!    approach pose to the desired view the back-projected box centre slides over the object's
//!    surface, an apparent motion a predictor would feed forward into the very swing causing it):
//!    its corners, back-projected at `Z` in the capture pose, are displaced by the predicted
//!    target motion `p̂(t) − p̂(t_capture)` (zero for `hold`, and while the target is still,
//!    `control.still_within`) and projected into the current camera
//!    pose; the predicted velocity `v̂` gives the feed-forward `∂e/∂t = L_v (−ᶜR_w v̂)` (the
//!    features move as if the camera moved with `−v̂`; `L_v` the translational columns of the
//!    interaction matrix).
//! 3. **integrate** (every tick): an optional first-order actuator lag, then
//!    `vservo_servo::arm::JointIntegrator` under the velocity and acceleration limits.
//!
//! The desired box is taught, as IBVS is used in practice: before the run the arm is placed (by
//! IK) at the desired view of the target, `desired_distance` away at `view_elevation` below the
//! horizontal, the hand camera renders it, and the target's box and depth there are `s*`.
//!
//! Faults never crash a run; each is an [`Event`] of the report: no valid detection (hold after
//! `lost_hold_frames`, search again with the side camera after `lost_search_frames`), a
//! non-finite or empty box (ignored), a depth hole (the last depth is reused), a law error
//! (hold), a joint limit the integrator refuses (stop), a box touching the image border
//! (recorded; the law pulls it back).
//!
//! Errors are measured on the renderer's ground-truth box of the target (its pixel extent in the
//! id buffer, continuous coordinates) against the desired box, as the RMS over the four corners
//! of the corner distance (px); frames where the target is not visible at all are counted as lost
//! and left out of the error statistics. Simulated time never waits for a component: a
//! detector's cost shows as its measured wall time per frame (`stage_ms.detect`), which the
//! `latency_frames` setting turns into delay.

use crate::box_servo::{BoxServo, Hold, Measurement, back_project, median_depth_of};
pub use crate::box_servo::{DesiredView, box_corners, corner_rms};
use crate::detector::{Detection, Detector, Observation, boxes_of_ids, iou};
use crate::error::{Error, Result};
use crate::predictor::{FittedBaselines, PredictorChoice};
use crate::record::{Features, Joints, StepRecord, TargetState};
use crate::report::{Event, Phase, Report, StageTimes};
use crate::scenario::Scenario;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::path::Path;
use std::time::Instant;
use vservo_robot::math::{JointVec, Vec3};
use vservo_robot::{AnalyticIk, Chain};
use vservo_servo::arm::JointIntegrator;
use vservo_sim::scene::MotionConfig;
use vservo_sim::world::{OBJECT_ID0, look_at};
use vservo_sim::{CameraId, World};
use vservo_vision::render::Frame as RenderFrame;

/// Which detector a run uses.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DetectorChoice {
    /// The renderer's ground truth, with the scenario's corruption.
    Oracle,
    /// A DETR folder (Hugging Face layout, see `vservo_detect::hf`): `small-detr` names
    /// `models/small-detr` of this repository, any other value is a folder.
    Detr(std::path::PathBuf),
}

impl DetectorChoice {
    /// Parses a detector name: `oracle`, `small-detr` (the committed model, found by
    /// `vservo_models::find` from `models` on) or the path of a DETR folder.
    pub fn parse(s: &str, models: Option<&Path>) -> Result<Self> {
        match s {
            "oracle" => Ok(Self::Oracle),
            "" => Err(Error::Detector {
                name: s.into(),
                message: "empty detector name (available: oracle, small-detr, a DETR folder)"
                    .into(),
            }),
            other => {
                let dir =
                    vservo_detect::resolve_weights(other, models).map_err(|e| Error::Detector {
                        name: other.into(),
                        message: e.to_string(),
                    })?;
                if dir.join("config.json").is_file() {
                    Ok(Self::Detr(dir))
                } else {
                    Err(Error::Detector {
                        name: other.into(),
                        message: format!(
                            "not a detector name (oracle, small-detr) nor a DETR folder ({} has no config.json)",
                            dir.display()
                        ),
                    })
                }
            }
        }
    }

    /// Short name for reports.
    #[must_use]
    pub fn label(&self) -> String {
        match self {
            Self::Oracle => "oracle".into(),
            Self::Detr(dir) => crate::folder_label(dir),
        }
    }
}

/// One run: a scenario and the choices the command line makes over it.
#[derive(Debug, Clone)]
pub struct RunSpec {
    /// The scenario.
    pub scenario: Scenario,
    /// Seed of the start configuration, the target's start offset and its trajectory.
    pub seed: u64,
    /// The detector.
    pub detector: DetectorChoice,
    /// The predictor.
    pub predictor: PredictorChoice,
    /// Keep the animation frames.
    pub animate: bool,
}

/// What a run produces.
#[derive(Debug, Clone)]
pub struct RunOutput {
    /// The report.
    pub report: Report,
    /// Per-step and per-frame records.
    pub trace: Trace,
    /// Animation frames (RGB8, all of `animation_size`), hand view beside the side view.
    pub animation: Vec<Vec<u8>>,
    /// `(width, height)` of the animation frames.
    pub animation_size: (usize, usize),
    /// Camera frames per animation frame.
    pub animation_every: u32,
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

/// Median depth (m) of the finite, positive depth pixels in the centred `core` fraction of `b`.
#[must_use]
pub fn median_depth(frame: &RenderFrame, b: &[f64; 4], core: f64) -> Option<f64> {
    median_depth_of(&frame.depth, frame.width, frame.height, b, core)
}

/// The horizontal unit direction from `p` towards the robot base, turned by `azimuth` about z.
fn view_direction(chain: &Chain, p: &Vec3, azimuth: f64, elevation: f64) -> Result<Vec3> {
    let b = chain.base().translation.vector;
    let h = Vec3::new(b.x - p.x, b.y - p.y, 0.0)
        .try_normalize(1e-6)
        .ok_or_else(|| Error::Unreachable {
            what: "view pose",
            message: "the target stands over the robot base".into(),
        })?;
    let (s, c) = azimuth.sin_cos();
    let h = Vec3::new(c * h.x - s * h.y, s * h.x + c * h.y, 0.0);
    Ok(h * elevation.cos() + Vec3::z() * elevation.sin())
}

/// Joints placing the camera `distance` from `aim` along `dir`, looking at `aim` (IK nearest
/// `near`, within the limits).
fn look_at_q(
    chain: &Chain,
    ik: &AnalyticIk,
    aim: &Vec3,
    dir: &Vec3,
    distance: f64,
    near: &JointVec,
) -> Result<JointVec> {
    let eye = aim + dir * distance;
    let w_m_c = look_at([eye.x, eye.y, eye.z], [aim.x, aim.y, aim.z])?;
    let b_m_e = w_m_c * chain.e_m_c().inverse();
    let sol = ik
        .solve_nearest(&b_m_e, near)
        .map_err(|e| Error::Unreachable {
            what: "look-at pose",
            message: e.to_string(),
        })?;
    if !sol.within_limits {
        return Err(Error::Unreachable {
            what: "look-at pose",
            message: format!(
                "the IK solution nearest the current joints lies outside the joint limits (camera at {:.3}, {:.3}, {:.3} m)",
                eye.x, eye.y, eye.z
            ),
        });
    }
    Ok(sol.q)
}

fn target_box(frame: &RenderFrame, id: u16) -> Option<[f64; 4]> {
    boxes_of_ids(&frame.ids, frame.width, &[id])[0].map(|(b, _)| b)
}

/// Teaches the desired view (module doc).
fn teach(
    world: &mut World,
    target: usize,
    sc: &Scenario,
    ik: &AnalyticIk,
    frame: &mut RenderFrame,
) -> Result<DesiredView> {
    let chain = world.chain().clone();
    let q0 = world.joints();
    let p = world
        .object_pose(target)
        .ok_or_else(|| Error::NoTarget(sc.target.name.clone()))?
        .translation
        .vector;
    let ph = &sc.phases;
    let dir = view_direction(&chain, &p, ph.desired_azimuth, ph.view_elevation)?;
    let intr = world.intrinsics(CameraId::Hand)?;
    let id = OBJECT_ID0 + target as u16;
    let mut aim = p + Vec3::new(0.0, 0.0, 0.1);
    let mut near = JointVec::from(ph.view_q);
    let mut out = None;
    for pass in 0..3 {
        let q = look_at_q(&chain, ik, &aim, &dir, ph.desired_distance, &near).map_err(|e| {
            Error::Unreachable {
                what: "desired view",
                message: e.to_string(),
            }
        })?;
        world.set_joints(&q)?;
        world.render(CameraId::Hand, frame)?;
        let b = target_box(frame, id).ok_or_else(|| Error::Unreachable {
            what: "desired view",
            message: "the target is not visible from the desired view".into(),
        })?;
        let z =
            median_depth(frame, &b, sc.detection.depth_core).ok_or_else(|| Error::Unreachable {
                what: "desired view",
                message: "no depth on the target in the desired view".into(),
            })?;
        out = Some(DesiredView {
            box_px: b,
            z,
            q: q.into(),
        });
        if pass < 2 {
            let w_m_c = world.camera_pose(CameraId::Hand)?;
            let c = [(b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0];
            aim = back_project(&intr, &w_m_c, c[0], c[1], z);
            near = q;
        }
    }
    world.set_joints(&q0)?;
    out.ok_or_else(|| Error::Unreachable {
        what: "desired view",
        message: "not taught".into(),
    })
}

/// Random start: `view_q` plus a seeded offset per joint, within the limits.
fn draw_start(chain: &Chain, sc: &Scenario, rng: &mut ChaCha8Rng) -> Result<JointVec> {
    let v = JointVec::from(sc.phases.view_q);
    chain
        .check_configuration(&v)
        .map_err(|e| Error::Unreachable {
            what: "phases.view_q",
            message: e.to_string(),
        })?;
    let s = sc.phases.start_spread;
    for _ in 0..1000 {
        let q = v + JointVec::from_fn(|_, _| rng.random_range(-1.0..=1.0) * s);
        if chain.check_configuration(&q).is_ok() {
            return Ok(q);
        }
    }
    Ok(v)
}

/// Velocity of a joint-space move to `goal`: proportional (3 /s), each joint at most `frac` of
/// its velocity limit; `done` within 2 mrad.
fn joint_move(chain: &Chain, q: &JointVec, goal: &JointVec, frac: f64) -> (JointVec, bool) {
    let lim = chain.limits();
    let d = goal - q;
    let v = JointVec::from_fn(|i, _| {
        let m = lim[i].max_velocity * frac;
        (3.0 * d[i]).clamp(-m, m)
    });
    (v, d.amax() < 2e-3)
}

/// [`crate::scenario::Clocks::latency_auto`]: `⌈t · camera_hz⌉` frames (at most 60) for the
/// median time `t` of 5 detections of `frame` after one warm-up.
fn detector_latency(detector: &mut dyn Detector, frame: &RenderFrame, camera_hz: u32) -> Result<u32> {
    let obs = Observation {
        width: frame.width,
        height: frame.height,
        rgb: &frame.rgb,
        depth: &frame.depth,
        truth_ids: Some(&frame.ids),
        frame_index: u64::MAX,
        region: crate::detector::Region::Full,
    };
    detector.detect(&obs)?;
    let mut t: Vec<f64> = (0..5)
        .map(|_| {
            let t0 = Instant::now();
            detector.detect(&obs).map(|_| t0.elapsed().as_secs_f64())
        })
        .collect::<Result<_>>()?;
    t.sort_by(f64::total_cmp);
    Ok(latency_frames_for(t[2], camera_hz))
}

/// `⌈seconds · camera_hz⌉`, at most 60 frames.
#[must_use]
pub fn latency_frames_for(seconds: f64, camera_hz: u32) -> u32 {
    ((seconds * f64::from(camera_hz)).ceil().max(0.0) as u32).min(60)
}

/// Picks the target among `dets`: its class, score ≥ `threshold`, valid; the one overlapping
/// `prev` most, else the highest score. Also returns how many detections were invalid
/// (non-finite or empty).
pub fn pick<'a>(
    dets: &'a [Detection],
    class: &str,
    threshold: f64,
    prev: Option<&[f64; 4]>,
) -> (Option<&'a Detection>, usize) {
    let mut invalid = 0;
    let mut best: Option<(&Detection, f64)> = None;
    for d in dets {
        if !d.is_valid() {
            invalid += 1;
            continue;
        }
        if d.class != class || d.score < threshold {
            continue;
        }
        let key = prev.map_or(d.score, |p| iou(p, &d.box_px) + d.score * 1e-3);
        if best.is_none_or(|(_, k)| key > k) {
            best = Some((d, key));
        }
    }
    (best.map(|(d, _)| d), invalid)
}

fn draw_box(rgb: &mut [u8], w: usize, h: usize, b: &[f64; 4], colour: [u8; 3]) {
    let (x0, y0) = (
        b[0].round().max(0.0) as usize,
        b[1].round().max(0.0) as usize,
    );
    let (x1, y1) = (
        (b[2].round().max(1.0) as usize - 1).min(w - 1),
        (b[3].round().max(1.0) as usize - 1).min(h - 1),
    );
    if x0 > x1 || y0 > y1 || x0 >= w || y0 >= h {
        return;
    }
    let mut put = |x: usize, y: usize| {
        let i = (y * w + x) * 3;
        rgb[i..i + 3].copy_from_slice(&colour);
    };
    for t in 0..2 {
        for x in x0..=x1 {
            put(x, (y0 + t).min(h - 1));
            put(x, y1.saturating_sub(t));
        }
        for y in y0..=y1 {
            put((x0 + t).min(w - 1), y);
            put(x1.saturating_sub(t), y);
        }
    }
}

/// Mutable state of the phase machine.
struct PhaseState {
    phase: Phase,
    goal: Option<JointVec>,
    track_start: Option<f64>,
    below: u32,
}

/// Runs one closed loop (module doc). `baselines` supplies the fitted classical predictors
/// (fitted here when `None` and one is needed); `progress` is called with the simulated time
/// after every frame.
pub fn run(
    spec: &RunSpec,
    baselines: Option<&FittedBaselines>,
    progress: &mut dyn FnMut(f64, f64),
) -> Result<RunOutput> {
    run_observed(spec, baselines, progress, &mut crate::observer::NoObserver)
}

/// [`run`], showing every hand-camera frame to `observer` (see [`crate::observer`]).
pub fn run_observed(
    spec: &RunSpec,
    baselines: Option<&FittedBaselines>,
    progress: &mut dyn FnMut(f64, f64),
    observer: &mut dyn crate::observer::Observer,
) -> Result<RunOutput> {
    let wall0 = Instant::now();
    let sc = &spec.scenario;
    sc.validate()?;
    let (ticks_frame, ticks_control) = sc.clocks.ticks()?;
    let dt_phys = 1.0 / f64::from(sc.clocks.physics_hz);
    let control_dt = ticks_control as f64 * dt_phys;
    let total_ticks = (sc.seconds / dt_phys).round() as u64;
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);

    // The world, with the target's start offset and motion.
    let mut scene = sc.scene()?;
    let target = scene
        .objects
        .iter()
        .position(|o| o.name == sc.target.name)
        .ok_or_else(|| Error::NoTarget(sc.target.name.clone()))?;
    let target_class;
    {
        let o = &mut scene.objects[target];
        let j = sc.target.start_jitter;
        o.position[0] += rng.random_range(-1.0..=1.0) * j;
        o.position[1] += rng.random_range(-1.0..=1.0) * j;
        o.motion = match &sc.target.motion {
            MotionConfig::Trajectory353 {
                seed,
                scale,
                slowdown,
            } => MotionConfig::Trajectory353 {
                seed: seed.wrapping_add(spec.seed),
                scale: *scale,
                slowdown: *slowdown,
            },
            m => m.clone(),
        };
        target_class = o.class.name().to_owned();
    }
    let source = crate::target::displacement_source;
    let scene_path = sc
        .scene_file
        .clone()
        .unwrap_or_else(|| Path::new("built-in scene").to_path_buf());
    let mut world = World::new(scene, &scene_path, Some(&source))?;
    world.set_time(0.0)?;
    let chain = world.chain().clone();
    let ik = chain.analytic_ik()?;
    let q_start = draw_start(&chain, sc, &mut rng)?;
    world.set_joints(&q_start)?;
    let hand = world.intrinsics(CameraId::Hand)?;
    let side = world.intrinsics(CameraId::Side)?;
    let mut frame = RenderFrame::new(&hand);
    let mut side_frame = RenderFrame::new(&side);
    let target_id = OBJECT_ID0 + target as u16;

    // The detector sees every object of the scene.
    let classes: Vec<(u16, String)> = {
        let mut f = RenderFrame::new(&side);
        world.render(CameraId::Side, &mut f)?;
        world
            .truth(CameraId::Side, &f)?
            .into_iter()
            .enumerate()
            .map(|(i, t)| (OBJECT_ID0 + i as u16, t.class.to_string()))
            .collect()
    };
    let mut detector: Box<dyn Detector> = match &spec.detector {
        DetectorChoice::Oracle => {
            let mut cfg = sc.detection.oracle;
            cfg.seed = cfg.seed.wrapping_add(spec.seed);
            Box::new(crate::detector::OracleDetector::new(classes, cfg)?)
        }
        DetectorChoice::Detr(dir) => {
            let d = crate::detector::DetrDetector::load_for_class(
                dir,
                sc.detection.threshold,
                &target_class,
            )?;
            Box::new(crate::detector::Focused::new(d, sc.detection.roi)?)
        }
    };

    // The predictor.
    let predictor = spec.predictor.build(baselines)?;
    // The desired view, and the law.
    let desired = teach(&mut world, target, sc, &ik, &mut frame)?;
    world.set_joints(&q_start)?;
    // With `latency_auto`, the run (and its report) goes on with the measured latency.
    let tuned;
    let (spec, sc) = if sc.clocks.latency_auto {
        let mut s = spec.clone();
        s.scenario.clocks.latency_frames =
            detector_latency(detector.as_mut(), &frame, sc.clocks.camera_hz)?;
        tuned = s;
        (&tuned, &tuned.scenario)
    } else {
        (spec, sc)
    };
    let mut servo = BoxServo::new(chain.clone(), hand, desired, &sc.control, control_dt)?;
    if spec.predictor.compensates() {
        servo = servo.with_prediction(predictor, sc.units());
    }
    let integrator = JointIntegrator::new(&chain, dt_phys)?;

    // State.
    let mut q = q_start;
    let mut q_dot = JointVec::zeros();
    let mut q_dot_ref = JointVec::zeros();
    let mut cmd = JointVec::zeros();
    let mut st = PhaseState {
        phase: Phase::Retract,
        goal: Some(JointVec::from(sc.phases.view_q)),
        track_start: None,
        below: 0,
    };
    let mut trace = Trace::default();
    let mut events: Vec<Event> = vec![Event::new(0.0, "phase", "retract")];
    let mut pending: std::collections::VecDeque<(f64, Measurement)> = Default::default();
    let mut frames_since_detection: u32 = 0;
    let mut last_z = desired.z;
    let mut prev_box: Option<[f64; 4]> = None;
    let mut times = StageTimes::default();
    let mut counters = crate::report::Counters::default();
    let mut animation = Vec::new();
    let mut anim_size = (0, 0);
    let mut frame_index: u64 = 0;
    let latency = f64::from(sc.clocks.latency_frames) / f64::from(sc.clocks.camera_hz);
    let lag = sc.clocks.actuator_lag;

    for tick in 0..=total_ticks {
        let t = tick as f64 * dt_phys;
        let motion_t = st.track_start.map_or(0.0, |t0| (t - t0).max(0.0));
        // 1. Frame.
        if tick.is_multiple_of(ticks_frame) {
            let t0 = Instant::now();
            world.set_joints(&q)?;
            world.set_time(motion_t)?;
            world.render(CameraId::Hand, &mut frame)?;
            times.render.add(t0.elapsed());
            let true_box = target_box(&frame, target_id);
            let t1 = Instant::now();
            let obs = Observation {
                width: frame.width,
                height: frame.height,
                rgb: &frame.rgb,
                depth: &frame.depth,
                truth_ids: Some(&frame.ids),
                frame_index,
                region: sc.detection.roi.region(prev_box, frames_since_detection),
            };
            let dets = detector.detect(&obs)?;
            times.detect.add(t1.elapsed());
            observer.frame(&crate::observer::FrameView {
                t,
                q: q.into(),
                q_dot: q_dot.into(),
                chain: &chain,
                intrinsics: &hand,
                rgb: &frame.rgb,
                depth: &frame.depth,
                detections: &dets,
                phase: st.phase.name(),
            })?;
            let t2 = Instant::now();
            let (det, invalid) = pick(
                &dets,
                &target_class,
                sc.detection.threshold,
                prev_box.as_ref(),
            );
            counters.invalid_detections += invalid;
            let w_m_c = world.camera_pose(CameraId::Hand)?;
            let mut estimated = None;
            let servoing = matches!(st.phase, Phase::Servo | Phase::Track);
            if let Some(d) = det {
                frames_since_detection = 0;
                prev_box = Some(d.box_px);
                let b = d.box_px;
                let z = match median_depth(&frame, &b, sc.detection.depth_core) {
                    Some(z) => {
                        last_z = z;
                        z
                    }
                    None => {
                        counters.depth_holes += 1;
                        if servoing {
                            events.push(Event::new(
                                t,
                                "depth-hole",
                                "no depth inside the box; the last depth is reused",
                            ));
                        }
                        last_z
                    }
                };
                let m = Measurement::new(&hand, t, b, z, w_m_c);
                if servoing && m.truncated {
                    counters.truncated_frames += 1;
                }
                estimated = Some(m.p);
                pending.push_back((t + latency - 1e-9, m));
            } else {
                frames_since_detection = frames_since_detection.saturating_add(1);
                if servoing {
                    counters.frames_without_detection += 1;
                }
            }
            times.features.add(t2.elapsed());
            let error_px = true_box.map(|b| corner_rms(&box_corners(&b), servo.desired_corners()));
            if servoing && true_box.is_none() {
                counters.frames_lost += 1;
            }
            let tp = world
                .object_pose(target)
                .map_or([f64::NAN; 3], |p| p.translation.vector.into());
            trace.frames.push(FrameRecord {
                t,
                phase: st.phase,
                true_box,
                detected_box: det.map(|d| d.box_px),
                error_px,
                estimated_target: estimated,
                true_target: tp,
            });
            // Animation.
            let every = u64::from(sc.output.animation_every);
            if spec.animate && every > 0 && frame_index.is_multiple_of(every) {
                let t3 = Instant::now();
                world.render(CameraId::Side, &mut side_frame)?;
                let mut hv = frame.clone();
                draw_box(
                    &mut hv.rgb,
                    hv.width,
                    hv.height,
                    &desired.box_px,
                    [230, 40, 40],
                );
                if let Some(d) = det {
                    draw_box(&mut hv.rgb, hv.width, hv.height, &d.box_px, [40, 220, 60]);
                }
                let (w, h, both) = vservo_sim::output::side_by_side(&hv, &side_frame);
                let (w, h, small) = vservo_sim::output::half(w, h, &both);
                anim_size = (w, h);
                animation.push(small);
                times.output.add(t3.elapsed());
            }
            frame_index += 1;
            progress(t, sc.seconds);
        }
        // Measurements reaching the law.
        while pending
            .front()
            .is_some_and(|(available, _)| *available <= t)
        {
            if let Some((_, m)) = pending.pop_front() {
                servo.push(m);
            }
        }
        // 2. Control.
        if tick.is_multiple_of(ticks_control) {
            let t0 = Instant::now();
            let mut rec = StepRecord::new(trace.control.len(), t, Some(st.phase));
            cmd = JointVec::zeros();
            match st.phase {
                Phase::Retract | Phase::Approach => {
                    if let Some(goal) = st.goal {
                        let (v, done) = joint_move(&chain, &q, &goal, sc.phases.move_speed);
                        cmd = v;
                        if done && q_dot.amax() < 0.05 {
                            cmd = JointVec::zeros();
                            // Once the target moves (the first convergence started its
                            // clock), a re-acquired target is tracked at once: the clock runs
                            // on, and waiting for a sub-pixel convergence on a moving target
                            // would leave the predictor out.
                            let next = match (st.phase, st.track_start) {
                                (Phase::Retract, _) => Phase::Acquire,
                                (_, None) => Phase::Servo,
                                (_, Some(_)) => Phase::Track,
                            };
                            st.phase = next;
                            st.goal = None;
                            if next != Phase::Acquire {
                                st.below = 0;
                                pending.clear();
                                servo.start_servo(t);
                            }
                            if next == Phase::Track {
                                servo.start_track();
                            }
                            events.push(Event::new(t, "phase", next.name()));
                        }
                    }
                }
                Phase::Acquire => {
                    // The side camera locates the target; the arm turns the hand camera to it.
                    world.set_joints(&q)?;
                    world.render(CameraId::Side, &mut side_frame)?;
                    let obs = Observation {
                        width: side_frame.width,
                        height: side_frame.height,
                        rgb: &side_frame.rgb,
                        depth: &side_frame.depth,
                        truth_ids: Some(&side_frame.ids),
                        frame_index: (1 << 40) + frame_index,
                        region: sc.detection.roi.search(),
                    };
                    let dets = detector.detect(&obs)?;
                    let (det, _) = pick(&dets, &target_class, sc.detection.threshold, None);
                    let found = det.and_then(|d| {
                        let z = median_depth(&side_frame, &d.box_px, sc.detection.depth_core)?;
                        let c = d.centre();
                        let w_m_c = world.camera_pose(CameraId::Side).ok()?;
                        Some(back_project(&side, &w_m_c, c[0], c[1], z))
                    });
                    match found {
                        Some(p) => {
                            let dir = view_direction(&chain, &p, 0.0, sc.phases.view_elevation)?;
                            match look_at_q(&chain, &ik, &p, &dir, sc.phases.approach_distance, &q)
                            {
                                Ok(goal) => {
                                    st.goal = Some(goal);
                                    st.phase = Phase::Approach;
                                    events.push(Event::new(
                                        t,
                                        "phase",
                                        &format!(
                                            "approach (side camera: target at {:.3}, {:.3}, {:.3} m)",
                                            p.x, p.y, p.z
                                        ),
                                    ));
                                }
                                Err(e) => {
                                    counters.unreachable += 1;
                                    events.push(Event::new(t, "unreachable", &e.to_string()));
                                }
                            }
                        }
                        None => {
                            counters.side_misses += 1;
                            if counters.side_misses == 1 || counters.side_misses % 20 == 0 {
                                events.push(Event::new(
                                    t,
                                    "search",
                                    "the side camera does not see the target",
                                ));
                            }
                        }
                    }
                }
                Phase::Servo | Phase::Track => {
                    let lost = frames_since_detection > sc.phases.lost_hold_frames
                        || servo.latest().is_none();
                    if frames_since_detection > sc.phases.lost_search_frames {
                        events.push(Event::new(
                            t,
                            "lost",
                            "no detection: searching with the side camera",
                        ));
                        counters.searches += 1;
                        st.phase = Phase::Acquire;
                        events.push(Event::new(t, "phase", "acquire"));
                    } else if lost {
                        if frames_since_detection == sc.phases.lost_hold_frames + 1 {
                            events.push(Event::new(t, "hold", "no detection: holding still"));
                        }
                    } else if let Some(step) =
                        servo.step(t, &q, st.phase == Phase::Track, &mut times)?
                    {
                        if let Some(e) = &step.predictor_error {
                            counters.predictor_errors += 1;
                            if counters.predictor_errors == 1 {
                                events.push(Event::new(t, "predictor", e));
                            }
                        }
                        rec.target = Some(TargetState {
                            predicted_target: step.predicted_target,
                            measurement_age: step.measurement_age,
                        });
                        let (w, h) = (f64::from(hand.width_px), f64::from(hand.height_px));
                        rec.features = Some(Features {
                            s: Vec::new(),
                            norm_e: step.feature_error.iter().map(|e| e * e).sum::<f64>().sqrt(),
                            e: step.feature_error.clone(),
                            pixels: step.corners_px.to_vec(),
                            visible: step
                                .corners_px
                                .iter()
                                .filter(|p| (0.0..w).contains(&p[0]) && (0.0..h).contains(&p[1]))
                                .count(),
                            error_px: Some(step.error_px),
                        });
                        match &step.hold {
                            Some(Hold::DegenerateBox) => {
                                counters.law_errors += 1;
                                events.push(Event::new(t, "features", "degenerate box: holding"));
                            }
                            Some(Hold::Law(e)) => {
                                counters.law_errors += 1;
                                if counters.law_errors <= 3 {
                                    events.push(Event::new(t, "law", &format!("{e}: holding")));
                                }
                            }
                            None => {
                                observer.control(&crate::observer::ControlView {
                                    t,
                                    feature_error: &step.feature_error,
                                    camera_twist: step.camera_twist,
                                })?;
                                cmd = step.q_dot;
                                rec.camera_twist = step.camera_twist;
                                rec.law.clone_from(&step.law);
                                if step.singularity_scaled {
                                    counters.singularity_scaled += 1;
                                }
                                if step.limit_scaled {
                                    counters.limit_scaled += 1;
                                }
                            }
                        }
                        // Convergence of the servo phase.
                        if st.phase == Phase::Servo && step.hold != Some(Hold::DegenerateBox) {
                            if step.error_px < sc.phases.converged_px {
                                st.below += 1;
                            } else {
                                st.below = 0;
                            }
                            if st.below >= sc.phases.converged_frames {
                                st.phase = Phase::Track;
                                // the first convergence starts the target's motion clock
                                st.track_start.get_or_insert(t);
                                events.push(Event::new(t, "phase", "track"));
                                servo.start_track();
                            } else if t - servo.servo_start() > sc.phases.servo_timeout
                                && !counters.servo_timed_out
                            {
                                counters.servo_timed_out = true;
                                events.push(Event::new(
                                    t,
                                    "timeout",
                                    "the servo phase did not converge in time; servoing on",
                                ));
                            }
                        }
                    }
                }
            }
            rec.joints = Some(Joints {
                q: q.into(),
                q_dot: cmd.into(),
                stages: None,
            });
            times.control.add(t0.elapsed());
            trace.control.push(rec);
        }
        // 3. Integrate.
        if tick == total_ticks {
            break;
        }
        let ti = Instant::now();
        if lag > 0.0 {
            q_dot_ref += (cmd - q_dot_ref) * (dt_phys / lag).min(1.0);
        } else {
            q_dot_ref = cmd;
        }
        match integrator.step(&q, &q_dot, &q_dot_ref) {
            Ok(s) => {
                q = s.q;
                q_dot = s.q_dot;
            }
            Err(e) => {
                counters.joint_limit_hits += 1;
                if counters.joint_limit_hits <= 3 {
                    events.push(Event::new(t, "joint-limit", &format!("{e}: stopped")));
                }
                q_dot = JointVec::zeros();
                q_dot_ref = JointVec::zeros();
            }
        }
        times.integrate.add(ti.elapsed());
    }
    let wall = wall0.elapsed().as_secs_f64();
    let report = Report::build(
        spec,
        &desired,
        &trace,
        &events,
        &counters,
        &times,
        st.track_start,
        wall,
        detector.name(),
        servo.predictor_name(),
    );
    Ok(RunOutput {
        report,
        trace,
        animation,
        animation_size: anim_size,
        animation_every: sc.output.animation_every,
    })
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use vservo_vision::Intrinsics;

    #[test]
    fn auto_latency_rounds_the_detector_time_up_to_frames() {
        assert_eq!(latency_frames_for(0.0, 30), 0);
        assert_eq!(latency_frames_for(0.001, 30), 1);
        assert_eq!(latency_frames_for(0.025, 30), 1);
        assert_eq!(latency_frames_for(0.034, 30), 2);
        assert_eq!(latency_frames_for(10.0, 30), 60);
    }

    #[test]
    fn median_depth_ignores_holes() {
        let intr = Intrinsics::from_hfov(8, 8, 1.0).unwrap();
        let mut f = RenderFrame::new(&intr);
        for (i, z) in f.depth.iter_mut().enumerate() {
            *z = if i % 2 == 0 { 2.0 } else { f32::INFINITY };
        }
        assert_eq!(median_depth(&f, &[0.0, 0.0, 8.0, 8.0], 0.5), Some(2.0));
        f.depth.fill(f32::INFINITY);
        assert_eq!(median_depth(&f, &[0.0, 0.0, 8.0, 8.0], 0.5), None);
    }
}
