//! The closed loop of the paper's Fig. 13, stage by stage: sense → detect → measure → delay →
//! control (predict, features, law, arm safety) → actuate, with every frame and step recorded,
//! on the embedded world.
//!
//! One `Loop` holds each stage's state in a named part (the cameras, the target's track, the
//! latency queue, the law, the phase machine, the arm, the log); its `tick` is one physics tick
//! (`clocks.physics_hz`), in this order:
//! 1. **sense, detect, measure, record** (every camera period): the world is placed at the
//!    tick's time, the hand camera is rendered, the detector runs (on the region the target's
//!    track asks for, [`crate::detector::RoiConfig`]), and the target's detection becomes a
//!    *measurement*: its box (px), its depth `Z` (median of the depth pixels in the box's core),
//!    the camera pose `w_m_c(q)` at capture, and the target position `p = w_m_c · Z (x, y, 1)`
//!    of the box centre, all stamped with the capture time; the frame is recorded with the
//!    ground-truth error.
//!    **delay**: a measurement reaches the law `latency_frames` camera periods after its capture
//!    ([`stages::LatencyQueue`]).
//! 2. **control** (every control period): the phase machine picks the command:
//!    - *retract*: a joint-space move from the seeded start to the viewing pose `view_q`;
//!    - *acquire*: the side camera's detection, back-projected with its depth, locates the
//!      target; the arm turns the hand camera onto a look-at pose `approach_distance` away
//!      (analytic IK nearest the current joints) with a joint-space move;
//!    - *approach*: that move; once the hand camera holds the whole target in view and its
//!      fixes (agreeing on `reaim_frames` frames) lie more than `phases.reaim_distance` from
//!      the side camera's, the move turns to look at them instead (*re-aim*,
//!      [`stages::ReaimGate`]: the side camera sees the target small, and its fix can be
//!      decimetres off);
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
//! 3. **actuate** (every tick but the last): an optional first-order actuator lag, then
//!    `vservo_servo::arm::JointIntegrator` under the velocity and acceleration limits.
//!
//! The desired box is taught before the run ([`setup`]).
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

pub(crate) mod setup;
pub mod stages;

pub use setup::latency_frames_for;
use stages::{
    Actuator, ArmState, ConvergenceGate, LatencyQueue, ReaimGate, Sight, TargetTrack, after_move,
};

use crate::box_servo::{BoxServo, Hold, Measurement, ServoStep, back_project, median_depth_of};
pub use crate::box_servo::{DesiredView, box_corners, corner_rms};
use crate::detector::{Detection, Detector, Observation, iou};
use crate::error::Result;
use crate::observer::Observer;
use crate::predictor::FittedBaselines;
use crate::record::{Features, Joints, Phase, StepRecord, TargetState};
pub use crate::record::{FrameRecord, Trace};
use crate::report::{Counters, Event, EventKind, Report};
use crate::scenario::Scenario;
pub use crate::spec::{DetectorChoice, RunSpec};
use crate::timing::StageTimes;
use std::time::Instant;
use vservo_robot::math::{JointVec, Vec3};
use vservo_robot::{AnalyticIk, Chain};
use vservo_servo::arm::JointIntegrator;
use vservo_sim::{CameraId, World};
use vservo_vision::Intrinsics;
use vservo_vision::render::Frame as RenderFrame;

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

/// Median depth (m) of the finite, positive depth pixels in the centred `core` fraction of `b`.
#[must_use]
pub fn median_depth(frame: &RenderFrame, b: &[f64; 4], core: f64) -> Option<f64> {
    median_depth_of(&frame.depth, frame.width, frame.height, b, core)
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

/// Physics ticks per camera frame and per control step, the tick (s) and the run's last tick.
#[derive(Debug, Clone, Copy)]
struct Ticks {
    frame: u64,
    control: u64,
    dt: f64,
    last: u64,
}

impl Ticks {
    fn of(sc: &Scenario) -> Result<Self> {
        let (frame, control) = sc.clocks.ticks()?;
        let dt = 1.0 / f64::from(sc.clocks.physics_hz);
        Ok(Self {
            frame,
            control,
            dt,
            last: (sc.seconds / dt).round() as u64,
        })
    }
}

/// The phase machine's state.
struct PhaseState {
    phase: Phase,
    /// Goal of the joint-space move (retract, approach).
    goal: Option<JointVec>,
    /// Start of the target's motion clock: the first convergence.
    track_start: Option<f64>,
    /// The servo → track gate.
    gate: ConvergenceGate,
    /// The point the approach looks at (world, m).
    aim: Option<Vec3>,
    /// The side camera's fix of the target, where the approach began aiming (world, m).
    side_fix: Option<Vec3>,
    /// The approach's re-aim on the hand camera's fixes.
    reaim: ReaimGate,
}

impl PhaseState {
    /// Whether the law runs (servo or track phase).
    fn servoing(&self) -> bool {
        matches!(self.phase, Phase::Servo | Phase::Track)
    }
}

/// What a run writes down.
#[derive(Default)]
struct Log {
    trace: Trace,
    events: Vec<Event>,
    counters: Counters,
    times: StageTimes,
}

impl Log {
    fn event(&mut self, t: f64, kind: EventKind, detail: &str) {
        self.events.push(Event::new(t, kind, detail));
    }
}

/// The two cameras and their images, rendered in place.
struct Cameras {
    hand: Intrinsics,
    side: Intrinsics,
    hand_frame: RenderFrame,
    side_frame: RenderFrame,
    /// Hand-camera frames taken so far.
    index: u64,
}

/// The target as the loop knows it from the scene.
struct Target {
    /// Index among the scene's objects.
    index: usize,
    /// Id in the renderer's id buffer.
    id: u16,
    /// Class name.
    class: String,
}

/// One closed loop under way: the world, each stage's state, what is written down.
struct Loop {
    spec: RunSpec,
    ticks: Ticks,
    world: World,
    chain: Chain,
    ik: AnalyticIk,
    cams: Cameras,
    target: Target,
    detector: Box<dyn Detector>,
    track: TargetTrack,
    /// The true box's corners in the desired view (the report's error reference).
    truth_corners: [[f64; 2]; 4],
    delay: LatencyQueue<Measurement>,
    servo: BoxServo,
    phases: PhaseState,
    arm: ArmState,
    actuator: Actuator,
    log: Log,
    animation: (Vec<Vec<u8>>, (usize, usize)),
}

impl Loop {
    /// The world, the detector, the desired view and the law, before the first tick
    /// ([`setup`]).
    fn new(spec: &RunSpec, baselines: Option<&FittedBaselines>) -> Result<Self> {
        spec.scenario.validate()?;
        let ticks = Ticks::of(&spec.scenario)?;
        let setup::Setup {
            mut world,
            target,
            class,
            id,
            q_start,
        } = setup::world(spec)?;
        let chain = world.chain().clone();
        let ik = chain.analytic_ik()?;
        let (hand, side) = (
            world.intrinsics(CameraId::Hand)?,
            world.intrinsics(CameraId::Side)?,
        );
        let mut cams = Cameras {
            hand,
            side,
            hand_frame: RenderFrame::new(&hand),
            side_frame: RenderFrame::new(&side),
            index: 0,
        };
        let mut detector = setup::detector(spec, &mut world, &class)?;
        let predictor = spec.predictor.build(baselines)?;
        let desired = setup::teach(
            &mut world,
            target,
            &spec.scenario,
            &ik,
            &mut cams.hand_frame,
        )?;
        // The law's s*: the detector's box in the desired view, or the truth (`detection.teach`);
        // the report's errors are the true box's against the true desired box.
        let truth_corners = box_corners(&desired.box_px);
        let (desired, fallback) =
            setup::law_desired(spec, detector.as_mut(), &cams.hand_frame, &class, desired)?;
        world.set_joints(&q_start)?;
        // With `latency_auto`, the run (and its report) goes on with the measured latency.
        let mut spec = spec.clone();
        let clocks = &mut spec.scenario.clocks;
        if clocks.latency_auto {
            clocks.latency_frames =
                setup::detector_latency(detector.as_mut(), &cams.hand_frame, clocks.camera_hz)?;
        }
        let sc = &spec.scenario;
        let control_dt = ticks.control as f64 * ticks.dt;
        let mut servo = BoxServo::new(chain.clone(), hand, desired, &sc.control, control_dt)?;
        if spec.predictor.compensates() {
            servo = servo.with_prediction(predictor, sc.units());
        }
        let actuator = Actuator::new(
            JointIntegrator::new(&chain, ticks.dt)?,
            sc.clocks.actuator_lag,
            ticks.dt,
        );
        let mut log = Log::default();
        log.event(0.0, EventKind::Phase, "retract");
        if let Some(why) = fallback {
            log.event(0.0, EventKind::Teach, &why);
        }
        Ok(Self {
            ticks,
            world,
            ik,
            cams,
            target: Target {
                index: target,
                id,
                class,
            },
            detector,
            track: TargetTrack::new(desired.z),
            truth_corners,
            delay: LatencyQueue::new(sc.clocks.latency_frames, sc.clocks.camera_hz),
            servo,
            phases: PhaseState {
                phase: Phase::Retract,
                goal: Some(JointVec::from(sc.phases.view_q)),
                track_start: None,
                gate: ConvergenceGate::new(sc.phases.converged_px, sc.phases.converged_frames),
                aim: None,
                side_fix: None,
                reaim: ReaimGate::new(
                    sc.phases.reaim_distance,
                    sc.phases.reaim_within,
                    sc.phases.reaim_frames,
                ),
            },
            arm: ArmState::at_rest(q_start),
            actuator,
            log,
            animation: (Vec::new(), (0, 0)),
            chain,
            spec,
        })
    }

    /// One physics tick: on a camera frame sense, detect, measure and record; then the delay
    /// hands the law what is due; on a control step control; then (but after the last tick)
    /// actuate.
    fn tick(
        &mut self,
        tick: u64,
        progress: &mut dyn FnMut(f64, f64),
        observer: &mut dyn Observer,
    ) -> Result<()> {
        let t = tick as f64 * self.ticks.dt;
        if tick.is_multiple_of(self.ticks.frame) {
            let motion_t = self.phases.track_start.map_or(0.0, |t0| (t - t0).max(0.0));
            let true_box = self.sense(motion_t)?;
            let dets = self.detect(t, observer)?;
            let used = self.measure(t, &dets)?;
            self.reaim(t, used)?;
            self.record(t, true_box, used);
            self.animate(used.map(|(b, _)| b))?;
            self.cams.index += 1;
            progress(t, self.spec.scenario.seconds);
        }
        for m in self.delay.release(t) {
            self.servo.push(m);
        }
        if tick.is_multiple_of(self.ticks.control) {
            self.control(t, observer)?;
        }
        if tick < self.ticks.last {
            self.actuate(t);
        }
        Ok(())
    }

    /// *Sense*: the world at the tick's joints and target-motion time `motion_t`, the hand
    /// camera rendered; returns the target's ground-truth box.
    fn sense(&mut self, motion_t: f64) -> Result<Option<[f64; 4]>> {
        let t0 = Instant::now();
        self.world.set_joints(&self.arm.q)?;
        self.world.set_time(motion_t)?;
        self.world
            .render(CameraId::Hand, &mut self.cams.hand_frame)?;
        self.log.times.render.add(t0.elapsed());
        Ok(setup::target_box(&self.cams.hand_frame, self.target.id))
    }

    /// *Detect*: the detector on the hand camera's frame, in the region the target's track
    /// asks for; the frame is shown to `observer`.
    fn detect(&mut self, t: f64, observer: &mut dyn Observer) -> Result<Vec<Detection>> {
        let t0 = Instant::now();
        let f = &self.cams.hand_frame;
        let obs = Observation::of_frame(
            f,
            self.cams.index,
            self.spec
                .scenario
                .detection
                .roi
                .region(self.track.last_box, self.track.frames_since_detection),
        );
        let dets = self.detector.detect(&obs)?;
        self.log.times.detect.add(t0.elapsed());
        observer.frame(&crate::observer::FrameView {
            t,
            q: self.arm.q.into(),
            q_dot: self.arm.q_dot.into(),
            chain: &self.chain,
            intrinsics: &self.cams.hand,
            rgb: &f.rgb,
            depth: &f.depth,
            detections: &dets,
            phase: self.phases.phase.name(),
        })?;
        Ok(dets)
    }

    /// *Measure*: the target's detection ([`pick`]) with its depth becomes a measurement on
    /// its way to the law; the track notes the hit or the miss. Returns the box used and the
    /// target position estimated from it.
    fn measure(&mut self, t: f64, dets: &[Detection]) -> Result<Option<([f64; 4], [f64; 3])>> {
        let t0 = Instant::now();
        let det = &self.spec.scenario.detection;
        let (picked, invalid) = pick(
            dets,
            &self.target.class,
            det.threshold,
            self.track.last_box.as_ref(),
        );
        self.log.counters.invalid_detections += invalid;
        let w_m_c = self.world.camera_pose(CameraId::Hand)?;
        let servoing = self.phases.servoing();
        let used = if let Some(d) = picked {
            let b = d.box_px;
            let z = median_depth(&self.cams.hand_frame, &b, det.depth_core);
            if z.is_none() {
                self.log.counters.depth_holes += 1;
                if servoing {
                    self.log.event(
                        t,
                        EventKind::DepthHole,
                        "no depth inside the box; the last depth is reused",
                    );
                }
            }
            let z = self.track.hit(b, z);
            let m = Measurement::new(&self.cams.hand, t, b, z, w_m_c);
            if servoing && m.truncated {
                self.log.counters.truncated_frames += 1;
            }
            let p = m.p;
            self.delay.push(t, m);
            Some((b, p))
        } else {
            self.track.miss();
            if servoing {
                self.log.counters.frames_without_detection += 1;
            }
            None
        };
        self.log.times.features.add(t0.elapsed());
        Ok(used)
    }

    /// *Re-aim* (approach only): the side camera sees the target small, and its fix can be
    /// decimetres off; an approach aimed there starts the law far from the desired view, where
    /// a box's 4 constraints on the camera's 6 degrees of freedom leave it room to settle
    /// elsewhere. Once the hand camera holds the whole target in view (its box clear of the
    /// image border) on `reaim_frames` frames in a row whose fixes agree within half of
    /// `reaim_distance`, and their mean lies farther than `reaim_distance` from the aim but
    /// within `reaim_within` of the side camera's fix (farther is taken for a detection of
    /// something else), the approach turns to look at that mean instead (a `reaim` event).
    fn reaim(&mut self, t: f64, used: Option<([f64; 4], [f64; 3])>) -> Result<()> {
        let (w, h) = (
            f64::from(self.cams.hand.width_px),
            f64::from(self.cams.hand.height_px),
        );
        let whole = |b: &[f64; 4]| b[0] > 0.0 && b[1] > 0.0 && b[2] < w && b[3] < h;
        let (Phase::Approach, Some(aim), Some(side)) =
            (self.phases.phase, self.phases.aim, self.phases.side_fix)
        else {
            self.phases.reaim.clear();
            return Ok(());
        };
        let fix = used.and_then(|(b, p)| whole(&b).then(|| Vec3::from(p)));
        let Some(mean) = self.phases.reaim.push(fix, &aim, &side) else {
            return Ok(());
        };
        if self.aim_approach(t, mean)? {
            self.log.event(
                t,
                EventKind::Reaim,
                &format!(
                    "the hand camera sees the target at {:.3}, {:.3}, {:.3} m, {:.3} m from the aim",
                    mean.x,
                    mean.y,
                    mean.z,
                    (mean - aim).norm()
                ),
            );
        }
        Ok(())
    }

    /// *Record* a frame: the ground-truth error against the desired box, the detection used,
    /// the estimated and the true target position.
    fn record(&mut self, t: f64, true_box: Option<[f64; 4]>, used: Option<([f64; 4], [f64; 3])>) {
        let error_px = true_box.map(|b| corner_rms(&box_corners(&b), &self.truth_corners));
        if self.phases.servoing() && true_box.is_none() {
            self.log.counters.frames_lost += 1;
        }
        let true_target = self
            .world
            .object_pose(self.target.index)
            .map_or([f64::NAN; 3], |p| p.translation.vector.into());
        self.log.trace.frames.push(FrameRecord {
            t,
            phase: self.phases.phase,
            true_box,
            detected_box: used.map(|(b, _)| b),
            error_px,
            estimated_target: used.map(|(_, p)| p),
            true_target,
        });
    }

    /// Every `output.animation_every` frames (when the run keeps them): the hand view with the
    /// desired (red) and the detected (green) box beside the side view, at half size.
    fn animate(&mut self, detected: Option<[f64; 4]>) -> Result<()> {
        let every = u64::from(self.spec.scenario.output.animation_every);
        if !self.spec.animate || every == 0 || !self.cams.index.is_multiple_of(every) {
            return Ok(());
        }
        let t0 = Instant::now();
        self.world
            .render(CameraId::Side, &mut self.cams.side_frame)?;
        let mut hv = self.cams.hand_frame.clone();
        let desired = self.servo.desired().box_px;
        draw_box(&mut hv.rgb, hv.width, hv.height, &desired, [230, 40, 40]);
        if let Some(b) = detected {
            draw_box(&mut hv.rgb, hv.width, hv.height, &b, [40, 220, 60]);
        }
        let (w, h, both) = vservo_sim::output::side_by_side(&hv, &self.cams.side_frame);
        let (w, h, small) = vservo_sim::output::half(w, h, &both);
        self.animation.1 = (w, h);
        self.animation.0.push(small);
        self.log.times.output.add(t0.elapsed());
        Ok(())
    }

    /// *Control*: the phase machine's command for this step (a joint move, the side camera's
    /// search, or the law), recorded with the joints.
    fn control(&mut self, t: f64, observer: &mut dyn Observer) -> Result<()> {
        let t0 = Instant::now();
        let mut rec = StepRecord::new(self.log.trace.control.len(), t, Some(self.phases.phase));
        self.arm.cmd = JointVec::zeros();
        match self.phases.phase {
            Phase::Retract | Phase::Approach => self.joint_move(t),
            Phase::Acquire => self.acquire(t)?,
            Phase::Servo | Phase::Track => self.servo(t, &mut rec, observer)?,
        }
        rec.joints = Some(Joints {
            q: self.arm.q.into(),
            q_dot: self.arm.cmd.into(),
            stages: None,
        });
        self.log.times.control.add(t0.elapsed());
        self.log.trace.control.push(rec);
        Ok(())
    }

    /// The retract and approach moves; at rest on the goal the phase machine moves on
    /// ([`stages::after_move`]), a servo or track phase starting from fresh measurements.
    fn joint_move(&mut self, t: f64) {
        let Some(goal) = self.phases.goal else {
            return;
        };
        let speed = self.spec.scenario.phases.move_speed;
        let (v, done) = joint_move(&self.chain, &self.arm.q, &goal, speed);
        self.arm.cmd = v;
        if !(done && self.arm.q_dot.amax() < 0.05) {
            return;
        }
        self.arm.cmd = JointVec::zeros();
        let next = after_move(self.phases.phase, self.phases.track_start.is_some());
        self.phases.phase = next;
        self.phases.goal = None;
        if next != Phase::Acquire {
            self.phases.gate.reset();
            self.delay.clear();
            self.servo.start_servo(t);
        }
        if next == Phase::Track {
            self.servo.start_track();
        }
        self.log.event(t, EventKind::Phase, next.name());
    }

    /// The side camera's look for the target: its detection back-projected at its depth
    /// (world, m).
    fn locate(&mut self) -> Result<Option<Vec3>> {
        self.world.set_joints(&self.arm.q)?;
        self.world
            .render(CameraId::Side, &mut self.cams.side_frame)?;
        let f = &self.cams.side_frame;
        let det = &self.spec.scenario.detection;
        let obs = Observation::of_frame(f, (1 << 40) + self.cams.index, det.roi.search());
        let dets = self.detector.detect(&obs)?;
        let (picked, _) = pick(&dets, &self.target.class, det.threshold, None);
        Ok(picked.and_then(|d| {
            let z = median_depth(f, &d.box_px, det.depth_core)?;
            let c = d.centre();
            let w_m_c = self.world.camera_pose(CameraId::Side).ok()?;
            Some(back_project(&self.cams.side, &w_m_c, c[0], c[1], z))
        }))
    }

    /// The approach's goal: the look-at pose `approach_distance` from `p` (world, m), analytic IK
    /// nearest the current joints, becomes the joint move's goal and `p` its aim; a pose out of
    /// reach is counted and logged instead. Whether the goal was set.
    fn aim_approach(&mut self, t: f64, p: Vec3) -> Result<bool> {
        let ph = &self.spec.scenario.phases;
        let dir = setup::view_direction(&self.chain, &p, 0.0, ph.view_elevation)?;
        match setup::look_at_q(
            &self.chain,
            &self.ik,
            &p,
            &dir,
            ph.approach_distance,
            &self.arm.q,
        ) {
            Ok(goal) => {
                self.phases.goal = Some(goal);
                self.phases.aim = Some(p);
                Ok(true)
            }
            Err(e) => {
                self.log.counters.unreachable += 1;
                self.log.event(t, EventKind::Unreachable, &e.to_string());
                Ok(false)
            }
        }
    }

    /// *Acquire*: the side camera locates the target; the arm turns the hand camera onto a
    /// look-at pose `approach_distance` away.
    fn acquire(&mut self, t: f64) -> Result<()> {
        let Some(p) = self.locate()? else {
            let c = &mut self.log.counters;
            c.side_misses += 1;
            if c.side_misses == 1 || c.side_misses.is_multiple_of(20) {
                self.log.event(
                    t,
                    EventKind::Search,
                    "the side camera does not see the target",
                );
            }
            return Ok(());
        };
        if self.aim_approach(t, p)? {
            self.phases.side_fix = Some(p);
            self.phases.reaim.clear();
            self.phases.phase = Phase::Approach;
            self.log.event(
                t,
                EventKind::Phase,
                &format!(
                    "approach (side camera: target at {:.3}, {:.3}, {:.3} m)",
                    p.x, p.y, p.z
                ),
            );
        }
        Ok(())
    }

    /// *Servo* and *track*: the law on the latest measurement while the target is in sight;
    /// hold still, then search, when it is not.
    fn servo(&mut self, t: f64, rec: &mut StepRecord, observer: &mut dyn Observer) -> Result<()> {
        let ph = &self.spec.scenario.phases;
        match self.track.sight(ph.lost_hold_frames, ph.lost_search_frames) {
            Sight::Search => {
                self.log.event(
                    t,
                    EventKind::Lost,
                    "no detection: searching with the side camera",
                );
                self.log.counters.searches += 1;
                self.phases.phase = Phase::Acquire;
                self.log.event(t, EventKind::Phase, "acquire");
                return Ok(());
            }
            Sight::Hold { just_lost } => {
                if just_lost {
                    self.log
                        .event(t, EventKind::Hold, "no detection: holding still");
                }
                return Ok(());
            }
            Sight::Seen if self.servo.latest().is_none() => return Ok(()),
            Sight::Seen => {}
        }
        let tracking = self.phases.phase == Phase::Track;
        let Some(step) = self
            .servo
            .step(t, &self.arm.q, tracking, &mut self.log.times)?
        else {
            return Ok(());
        };
        self.command(t, &step, rec, observer)?;
        self.converge(t, &step);
        Ok(())
    }

    /// The law's step as the command (or a hold), written into `rec`.
    fn command(
        &mut self,
        t: f64,
        step: &ServoStep,
        rec: &mut StepRecord,
        observer: &mut dyn Observer,
    ) -> Result<()> {
        let c = &mut self.log.counters;
        if let Some(e) = &step.predictor_error {
            c.predictor_errors += 1;
            if c.predictor_errors == 1 {
                self.log.event(t, EventKind::Predictor, e);
            }
        }
        rec.target = Some(TargetState {
            predicted_target: step.predicted_target,
            measurement_age: step.measurement_age,
        });
        let (w, h) = (
            f64::from(self.cams.hand.width_px),
            f64::from(self.cams.hand.height_px),
        );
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
                self.log.counters.law_errors += 1;
                self.log
                    .event(t, EventKind::Features, "degenerate box: holding");
            }
            Some(Hold::Law(e)) => {
                self.log.counters.law_errors += 1;
                if self.log.counters.law_errors <= 3 {
                    self.log.event(t, EventKind::Law, &format!("{e}: holding"));
                }
            }
            None => {
                observer.control(&crate::observer::ControlView {
                    t,
                    feature_error: &step.feature_error,
                    camera_twist: step.camera_twist,
                })?;
                self.arm.cmd = step.q_dot;
                rec.camera_twist = step.camera_twist;
                rec.law.clone_from(&step.law);
                let c = &mut self.log.counters;
                c.singularity_scaled += usize::from(step.singularity_scaled);
                c.limit_scaled += usize::from(step.limit_scaled);
            }
        }
        Ok(())
    }

    /// The servo phase's gate ([`ConvergenceGate`]): converged, the target's motion clock
    /// starts (once) and the track phase begins; past `servo_timeout` the run notes it and
    /// servos on.
    fn converge(&mut self, t: f64, step: &ServoStep) {
        if self.phases.phase != Phase::Servo || step.hold == Some(Hold::DegenerateBox) {
            return;
        }
        if self.phases.gate.update(step.error_px) {
            self.phases.phase = Phase::Track;
            self.phases.track_start.get_or_insert(t);
            self.log.event(t, EventKind::Phase, "track");
            self.servo.start_track();
        } else if t - self.servo.servo_start() > self.spec.scenario.phases.servo_timeout
            && !self.log.counters.servo_timed_out
        {
            self.log.counters.servo_timed_out = true;
            self.log.event(
                t,
                EventKind::Timeout,
                "the servo phase did not converge in time; servoing on",
            );
        }
    }

    /// *Actuate*: one physics tick of the arm ([`Actuator`]); a refused step stops it.
    fn actuate(&mut self, t: f64) {
        let t0 = Instant::now();
        if let Err(e) = self.actuator.step(&mut self.arm) {
            self.log.counters.joint_limit_hits += 1;
            if self.log.counters.joint_limit_hits <= 3 {
                self.log
                    .event(t, EventKind::JointLimit, &format!("{e}: stopped"));
            }
        }
        self.log.times.integrate.add(t0.elapsed());
    }

    /// The report and the records.
    fn finish(self, wall: f64) -> RunOutput {
        let report = Report::build(
            &self.spec,
            self.servo.desired(),
            &self.log.trace,
            &self.log.events,
            &self.log.counters,
            &self.log.times,
            self.phases.track_start,
            wall,
            self.detector.name(),
        );
        RunOutput {
            report,
            trace: self.log.trace,
            animation: self.animation.0,
            animation_size: self.animation.1,
            animation_every: self.spec.scenario.output.animation_every,
        }
    }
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
    observer: &mut dyn Observer,
) -> Result<RunOutput> {
    let wall0 = Instant::now();
    let mut lp = Loop::new(spec, baselines)?;
    for tick in 0..=lp.ticks.last {
        lp.tick(tick, progress, observer)?;
    }
    Ok(lp.finish(wall0.elapsed().as_secs_f64()))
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
