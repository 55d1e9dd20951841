//! The law's half of the loop: measured target boxes in, joint velocities out.
//!
//! [`BoxServo`] is what runs on the controller whatever the world is: the embedded simulator
//! ([`crate::closed_loop`]) or a robot reached over ROS 2 (`vservo-ros`'s servo node). It keeps
//! the latest [`Measurement`] of the target and the history of its back-projected positions, and
//! each control step turns them into a command:
//!
//! - without a predictor the box is used as measured, `s = s(box, Z)`;
//! - with one, the box's corners, back-projected at `Z` in the capture pose `w_m_c`, are moved by
//!   the predicted target motion `p̂(t) − p̂(t_capture)` (zero while `track` is false, i.e. in the
//!   servo phase, for `hold`, while the measured positions over the predictor's window stay
//!   within `control.still_within` of the latest: a still target's measurement noise is not
//!   extrapolated, and while the newest position in the history is older than that window
//!   before the latest measurement, the boxes since being cut by the image border: a stale
//!   velocity is not extrapolated either) and projected into the current camera pose `w_m_c(q)`: latency
//!   compensation; the predicted velocity `v̂` gives the feed-forward `∂e/∂t = L_v (−ᶜR_w v̂)`;
//! - the IBVS law `q̇ = −λ J⁺ e − J⁺ ∂e/∂t`, `J = L̂ c_J(q)` (`vservo_servo::arm::ArmController`,
//!   with its singularity and joint-limit stages), `L̂` as `control.law.interaction` in the servo
//!   phase and `control.track_interaction` (default `L(s*)`) while tracking.
//!
//! Boxes are `[u0, v0, u1, v1]` in continuous pixel coordinates (pixel `(i, j)` spans
//! `[i, i+1) × [j, j+1)`), depths in metres along the optical axis, poses `a_m_b`, the world
//! frame the robot's base frame, times in seconds.

use crate::error::Result;
use crate::predictor::{MotionEstimate, Predictor, PredictorUnits};
use crate::scenario::{BoxFeatures, ControlConfig};
use crate::timing::StageTimes;
use nalgebra::{Point2, Point3};
use serde::Serialize;
use std::time::Instant;
use vservo_robot::math::{JointVec, Pose, Twist, Vec3};
use vservo_robot::{Chain, Frame};
use vservo_servo::LawConfig;
use vservo_servo::arm::{ArmConfig, ArmController};
use vservo_servo::features::{BoundingBox, Feature, PointFeature};
use vservo_servo::task::{LawInput, Task, Workspace};
use vservo_vision::{Camera, Intrinsics};

/// The desired view of the target: `s*`.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct DesiredView {
    /// Desired box (px).
    pub box_px: [f64; 4],
    /// Its depth (m).
    pub z: f64,
    /// The configuration it was taught at (rad); zeros when it was not taught on the arm.
    pub q: [f64; 6],
}

/// One measurement of the target: a detected box with its depth, in the camera pose of its
/// capture.
#[derive(Debug, Clone, Copy)]
pub struct Measurement {
    /// Capture time (s).
    pub t: f64,
    /// The box (px).
    pub box_px: [f64; 4],
    /// Depth of the target (m).
    pub z: f64,
    /// Camera pose at capture.
    pub w_m_c: Pose,
    /// The box centre back-projected at `z` (m, world).
    pub p: [f64; 3],
    /// The box touches the image border: its centre and size are biased, so its position
    /// estimate is kept out of the predictor's history (the law still uses the box).
    pub truncated: bool,
}

impl Measurement {
    /// The measurement of `box_px` at depth `z` seen at time `t` from `w_m_c` by a camera of
    /// intrinsics `intr`; `truncated` when the box lies within half a pixel of the border.
    #[must_use]
    pub fn new(intr: &Intrinsics, t: f64, box_px: [f64; 4], z: f64, w_m_c: Pose) -> Self {
        let b = box_px;
        let (w, h) = (f64::from(intr.width_px), f64::from(intr.height_px));
        let truncated = b[0] <= 0.5 || b[1] <= 0.5 || b[2] >= w - 0.5 || b[3] >= h - 0.5;
        let c = [(b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0];
        let p = back_project(intr, &w_m_c, c[0], c[1], z);
        Self {
            t,
            box_px,
            z,
            w_m_c,
            p: [p.x, p.y, p.z],
            truncated,
        }
    }
}

/// The point at depth `z` on the ray of pixel `(u, v)`, in the world (`w_m_c` the camera pose).
#[must_use]
pub fn back_project(intr: &Intrinsics, w_m_c: &Pose, u: f64, v: f64, z: f64) -> Vec3 {
    let n = intr.pixel_to_normalized(&Point2::new(u, v));
    (w_m_c * Point3::new(n.x * z, n.y * z, z)).coords
}

/// Corners `(u0,v0) (u1,v0) (u1,v1) (u0,v1)` of a box.
#[must_use]
pub fn box_corners(b: &[f64; 4]) -> [[f64; 2]; 4] {
    [[b[0], b[1]], [b[2], b[1]], [b[2], b[3]], [b[0], b[3]]]
}

/// RMS over the four corners of the corner distance (px).
#[must_use]
pub fn corner_rms(a: &[[f64; 2]; 4], b: &[[f64; 2]; 4]) -> f64 {
    let s: f64 = a
        .iter()
        .zip(b)
        .map(|(p, q)| (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2))
        .sum();
    (s / 4.0).sqrt()
}

/// Median (m) of the finite, positive values of a row-major `width`-wide depth image in the
/// centred `core` fraction of `b`.
#[must_use]
pub fn median_depth_of(
    depth: &[f32],
    width: usize,
    height: usize,
    b: &[f64; 4],
    core: f64,
) -> Option<f64> {
    let (cu, cv) = ((b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0);
    let (hw, hh) = ((b[2] - b[0]) * core / 2.0, (b[3] - b[1]) * core / 2.0);
    let clampi = |x: f64, n: usize| (x.max(0.0) as usize).min(n);
    let (x0, x1) = (
        clampi((cu - hw).floor(), width),
        clampi((cu + hw).ceil(), width),
    );
    let (y0, y1) = (
        clampi((cv - hh).floor(), height),
        clampi((cv + hh).ceil(), height),
    );
    let mut d: Vec<f32> = Vec::new();
    for y in y0..y1 {
        for x in x0..x1 {
            if let Some(&z) = depth.get(y * width + x)
                && z.is_finite()
                && z > 0.0
            {
                d.push(z);
            }
        }
    }
    if d.is_empty() {
        return None;
    }
    let k = d.len() / 2;
    d.select_nth_unstable_by(k, f32::total_cmp);
    Some(f64::from(d[k]))
}

/// Whether the positions of `history` (`(t, p)`, increasing `t`) in the last `span` seconds stay
/// within `radius` (m) of the latest one; false for an empty history or `radius ≤ 0`.
#[must_use]
pub fn still(history: &[(f64, [f64; 3])], span: f64, radius: f64) -> bool {
    let Some(&(t1, p1)) = history.last() else {
        return false;
    };
    radius > 0.0
        && history
            .iter()
            .rev()
            .take_while(|(t, _)| *t >= t1 - span - 1e-9)
            .all(|(_, p)| {
                let d: f64 = (0..3).map(|i| (p[i] - p1[i]).powi(2)).sum();
                d.sqrt() <= radius
            })
}

/// The history's newest position is more than `span` (s) older than the latest measurement
/// (taken at `t`): the boxes since were kept out (truncated by the image border), so a motion
/// estimate would extrapolate a velocity the target may have long lost. Empty is stale.
#[must_use]
pub fn stale(history: &[(f64, [f64; 3])], t: f64, span: f64) -> bool {
    history.last().is_none_or(|&(th, _)| t - th > span + 1e-9)
}

/// What one control step of a [`BoxServo`] decided.
#[derive(Debug, Clone)]
pub struct ServoStep {
    /// Joint velocities to command (rad/s); zero when holding.
    pub q_dot: JointVec,
    /// The camera twist of the command, `c_J q̇` (m/s, rad/s).
    pub camera_twist: [f64; 6],
    /// The corners the law used (px).
    pub corners_px: [[f64; 2]; 4],
    /// Their RMS corner error against the desired box (px).
    pub error_px: f64,
    /// The feature error `s − s*` the law used (normalised coordinates); empty when holding.
    pub feature_error: Vec<f64>,
    /// The law's gain, rank and singular values, when it ran.
    pub law: Option<crate::record::Law>,
    /// Predicted target position now (m, world), when a predictor ran.
    pub predicted_target: Option<[f64; 3]>,
    /// Age of the measurement used (s).
    pub measurement_age: f64,
    /// The singularity stage scaled the command down.
    pub singularity_scaled: bool,
    /// The joint position or velocity limits scaled the command down.
    pub limit_scaled: bool,
    /// Why the step holds instead of commanding (`q_dot` is then zero).
    pub hold: Option<Hold>,
    /// The predictor failed (the step went on without it).
    pub predictor_error: Option<String>,
}

/// The target's motion since a measurement's capture, as the predictor sees it.
#[derive(Debug, Clone, Default)]
struct Motion {
    /// Displacement from the capture to now (m, world).
    displacement: [f64; 3],
    /// Velocity now (m/s, world).
    velocity: Option<[f64; 3]>,
    /// Position now (m, world).
    predicted_target: Option<[f64; 3]>,
    /// Why the predictor failed.
    predictor_error: Option<String>,
}

/// Why a [`ServoStep`] holds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Hold {
    /// The (displaced) box is degenerate: a corner behind the camera or a zero-area box.
    DegenerateBox,
    /// The law or the arm's stages refused (the message says why).
    Law(String),
}

/// The servo controller of the loop (module doc).
pub struct BoxServo {
    chain: Chain,
    intrinsics: Intrinsics,
    camera: Camera,
    desired: DesiredView,
    desired_corners: [[f64; 2]; 4],
    features: BoxFeatures,
    feed_forward: bool,
    still_within: f64,
    task: Task,
    ws: Workspace,
    /// The track phase's task (`control.track_interaction`) and its workspace.
    track_task: Task,
    track_ws: Workspace,
    controller: ArmController,
    predictor: Option<Box<dyn Predictor>>,
    compensates: bool,
    units: PredictorUnits,
    history: Vec<(f64, [f64; 3])>,
    latest: Option<Measurement>,
    servo_start: f64,
    e1_at_start: Option<Twist>,
}

impl BoxServo {
    /// A controller servoing the hand camera of `chain` (intrinsics `intrinsics`) onto
    /// `desired`, at control period `control_dt` (s), on the box as measured (no latency
    /// compensation; see [`Self::with_prediction`]).
    pub fn new(
        chain: Chain,
        intrinsics: Intrinsics,
        desired: DesiredView,
        control: &ControlConfig,
        control_dt: f64,
    ) -> Result<Self> {
        let camera = Camera::pinhole(intrinsics);
        let desired_bb = BoundingBox::from_pixels(&camera, desired.box_px, desired.z)?;
        let desired_feature = match control.features {
            BoxFeatures::Corners => Feature::BoxCorners(desired_bb),
            BoxFeatures::Compact => Feature::BoxCompact(desired_bb),
        };
        let task = Task::new(vec![desired_feature], control.law)?;
        let ws = task.workspace();
        let track_task = Task::new(
            vec![desired_feature],
            LawConfig {
                interaction: control.track_interaction,
                ..control.law
            },
        )?;
        let track_ws = track_task.workspace();
        let controller = ArmController::new(
            chain.clone(),
            ArmConfig {
                dt: control_dt,
                ..control.arm
            },
        )?;
        Ok(Self {
            chain,
            intrinsics,
            camera,
            desired,
            desired_corners: box_corners(&desired.box_px),
            features: control.features,
            feed_forward: control.feed_forward,
            still_within: control.still_within,
            task,
            ws,
            track_task,
            track_ws,
            controller,
            predictor: None,
            compensates: false,
            units: PredictorUnits::default(),
            history: Vec::new(),
            latest: None,
            servo_start: 0.0,
            e1_at_start: None,
        })
    }

    /// Moves each measurement to the present before the law uses it (module doc): by the motion
    /// `predictor` predicts (in `units`), by none without one (`hold`).
    #[must_use]
    pub fn with_prediction(
        mut self,
        predictor: Option<Box<dyn Predictor>>,
        units: PredictorUnits,
    ) -> Self {
        self.predictor = predictor;
        self.compensates = true;
        self.units = units;
        self
    }

    /// The desired view.
    #[must_use]
    pub fn desired(&self) -> &DesiredView {
        &self.desired
    }

    /// The desired box's corners (px).
    #[must_use]
    pub fn desired_corners(&self) -> &[[f64; 2]; 4] {
        &self.desired_corners
    }

    /// The predictor's name, if there is one.
    #[must_use]
    pub fn predictor_name(&self) -> Option<String> {
        self.predictor.as_ref().map(|p| p.name())
    }

    /// Starts (or restarts) the servo phase at time `t`: forgets the measurements, and the
    /// adaptive gain's reference error.
    pub fn start_servo(&mut self, t: f64) {
        self.servo_start = t;
        self.e1_at_start = None;
        self.latest = None;
        self.history.clear();
    }

    /// When the servo phase started (s).
    #[must_use]
    pub fn servo_start(&self) -> f64 {
        self.servo_start
    }

    /// Starts the track phase: the predictor sees the target from here on (during the servo
    /// phase the camera's own large motion changes which surface point the box centre
    /// back-projects to).
    pub fn start_track(&mut self) {
        self.history.clear();
    }

    /// A measurement reaches the law.
    pub fn push(&mut self, m: Measurement) {
        if !m.truncated {
            self.history.push((m.t, m.p));
            if self.history.len() > 400 {
                self.history.drain(..self.history.len() - 300);
            }
        }
        self.latest = Some(m);
    }

    /// The latest measurement, if any since the servo phase started.
    #[must_use]
    pub fn latest(&self) -> Option<&Measurement> {
        self.latest.as_ref()
    }

    /// One control step at time `t` with the arm at `q`; `track`: the target may move (the
    /// predictor runs). `None` without a measurement. Stage times are added to `times`.
    ///
    /// Three stages: the target's motion since the capture ([`Self::motion`]), the box moved by
    /// it and seen from the current pose ([`Self::observed_box`]), the law ([`Self::law`]).
    pub fn step(
        &mut self,
        t: f64,
        q: &JointVec,
        track: bool,
        times: &mut StageTimes,
    ) -> Result<Option<ServoStep>> {
        let Some(m) = self.latest else {
            return Ok(None);
        };
        let tp = Instant::now();
        let motion = self.motion(t, &m, track);
        times.predict.add(tp.elapsed());
        let tf = Instant::now();
        let w_m_c_now = self.chain.fk_frame(q, Frame::Camera);
        let (corners_px, bb) = self.observed_box(&m, motion.displacement, &w_m_c_now)?;
        let error_px = corner_rms(&corners_px, &self.desired_corners);
        times.features.add(tf.elapsed());
        let mut out = ServoStep {
            q_dot: JointVec::zeros(),
            camera_twist: [0.0; 6],
            corners_px,
            error_px,
            feature_error: Vec::new(),
            law: None,
            predicted_target: motion.predicted_target,
            measurement_age: t - m.t,
            singularity_scaled: false,
            limit_scaled: false,
            hold: None,
            predictor_error: motion.predictor_error,
        };
        let Some(bb) = bb else {
            out.hold = Some(Hold::DegenerateBox);
            return Ok(Some(out));
        };
        let feature = match self.features {
            BoxFeatures::Corners => Feature::BoxCorners(bb),
            BoxFeatures::Compact => Feature::BoxCompact(bb),
        };
        let de_dt = match (self.feed_forward, motion.velocity) {
            (true, Some(v)) => {
                let task = if track { &self.track_task } else { &self.task };
                feed_forward(
                    task,
                    &feature,
                    &(w_m_c_now.rotation.inverse() * Vec3::from(v)),
                )
            }
            _ => None,
        };
        let tl = Instant::now();
        self.law(t, q, track, &feature, de_dt.as_deref(), &mut out);
        times.law.add(tl.elapsed());
        Ok(Some(out))
    }

    /// The target's predicted motion between the capture of `m` and `t`: only while tracking,
    /// with a compensating predictor, a history spanning its window, not stale, and a target
    /// that is not still (module doc).
    fn motion(&mut self, t: f64, m: &Measurement, track: bool) -> Motion {
        let mut out = Motion::default();
        if self.compensates
            && track
            && let Some(p) = self.predictor.as_mut()
            && let span = (p.window() - 1) as f64 * p.period() * self.units.time_scale
            && !still(&self.history, span, self.still_within)
            && !stale(&self.history, m.t, span)
        {
            match MotionEstimate::from_history(p.as_mut(), &self.history, self.units) {
                Ok(Some(est)) => {
                    let now = est.position(t);
                    let then = est.position(m.t);
                    out.displacement = [0, 1, 2].map(|i| now[i] - then[i]);
                    out.velocity = Some(est.velocity(t));
                    out.predicted_target = Some(now);
                }
                Ok(None) => {}
                Err(e) => out.predictor_error = Some(e.to_string()),
            }
        }
        out
    }

    /// The box of `m` as the camera at `w_m_c_now` sees it: with compensation, its corners
    /// back-projected at `Z` in the capture pose, moved by `displacement` (world, m) and
    /// projected into the current pose; without, the measured box. Returns the corners (px)
    /// and the box feature, `None` when it degenerates (a corner behind the camera, no area).
    fn observed_box(
        &self,
        m: &Measurement,
        displacement: [f64; 3],
        w_m_c_now: &Pose,
    ) -> Result<([[f64; 2]; 4], Option<BoundingBox>)> {
        if !self.compensates {
            let bb = BoundingBox::from_pixels(&self.camera, m.box_px, m.z).ok();
            return Ok((box_corners(&m.box_px), bb));
        }
        let c_m_w = w_m_c_now.inverse();
        let mut pts = [PointFeature::try_new(0.0, 0.0, 1.0)?; 4];
        let mut px = [[0.0; 2]; 4];
        let mut ok = true;
        for (k, c) in box_corners(&m.box_px).iter().enumerate() {
            let w = back_project(&self.intrinsics, &m.w_m_c, c[0], c[1], m.z)
                + Vec3::from(displacement);
            let cp = c_m_w * Point3::from(w);
            match PointFeature::from_camera_point(&cp.coords) {
                Ok(f) => {
                    pts[k] = f;
                    let pp = self
                        .intrinsics
                        .normalized_to_pixel(&Point2::new(f.x(), f.y()));
                    px[k] = [pp.x, pp.y];
                }
                Err(_) => ok = false,
            }
        }
        let bb = if ok {
            BoundingBox::from_points(pts).ok()
        } else {
            None
        };
        Ok((px, bb))
    }

    /// The arm law on `feature` (with the feed-forward `de_dt`), its command written into
    /// `out`, or the hold it refused with.
    fn law(
        &mut self,
        t: f64,
        q: &JointVec,
        track: bool,
        feature: &Feature,
        de_dt: Option<&[f64]>,
        out: &mut ServoStep,
    ) {
        let (task, ws) = if track {
            (&self.track_task, &mut self.track_ws)
        } else {
            (&self.task, &mut self.ws)
        };
        let cmd = self.controller.command(
            q,
            task,
            std::slice::from_ref(feature),
            &LawInput {
                t: t - self.servo_start,
                e1_at_start: self.e1_at_start,
                de_dt,
                c_j: None,
            },
            ws,
        );
        match cmd {
            Ok(c) => {
                if self.e1_at_start.is_none() {
                    self.e1_at_start = Some(c.law.e1);
                }
                out.q_dot = c.q_dot;
                out.camera_twist = c.camera_twist.into();
                out.law = Some(crate::record::Law {
                    lambda: c.law.lambda,
                    rank: c.law.rank,
                    singular_values: c.law.singular_values.into(),
                });
                out.feature_error = ws.error().to_vec();
                out.singularity_scaled = c.singularity_scale < 1.0;
                out.limit_scaled =
                    c.position_scale < 1.0 || c.velocity_scale < 1.0 || c.clamped > 0;
            }
            Err(e) => out.hold = Some(Hold::Law(e.to_string())),
        }
    }
}

/// The features' rate `∂e/∂t = L̂_v (−ᶜv)` of a target moving at `ᶜv` (m/s, camera frame) in
/// front of a still camera: the features move as if the camera moved at `−ᶜv`. `L̂_v` is the
/// translational columns of the law's own `L̂` for `feature` ([`Task::interaction_for`]), so
/// that `J⁺` turns the term back into the camera's translation `−ᶜv` exactly when `L̂` has full
/// rank; with `L̂ = L(s)` it is the features' true rate to first order. `None` when `feature`
/// does not pair with the task's.
#[must_use]
pub fn feed_forward(task: &Task, feature: &Feature, c_v: &Vec3) -> Option<Vec<f64>> {
    let l = task.interaction_for(std::slice::from_ref(feature)).ok()?;
    Some((l.columns(0, 3) * (-c_v)).iter().copied().collect())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use vservo_servo::InteractionKind;

    #[test]
    fn the_track_phase_uses_its_own_interaction_matrix() {
        // mean in the servo phase, L(s*) while tracking (the defaults)
        let control = ControlConfig::default();
        assert_eq!(control.track_interaction, InteractionKind::Desired);
        let chain = Chain::er20_1780(0.1).unwrap();
        let q = JointVec::from([0.0, -0.6, 0.5, 0.0, -1.2, 0.0]);
        let desired = DesiredView {
            box_px: [280.0, 190.0, 360.0, 290.0],
            z: 0.6,
            q: q.into(),
        };
        let intr = Intrinsics::default();
        let mut bs = BoxServo::new(chain.clone(), intr, desired, &control, 0.04).unwrap();
        let w_m_c = chain.fk_frame(&q, Frame::Camera);
        let mut times = StageTimes::default();
        let mut sv = |bs: &mut BoxServo, box_px: [f64; 4], z: f64, track: bool| {
            bs.push(Measurement {
                t: 1.0,
                box_px,
                z,
                w_m_c,
                p: [0.0; 3],
                truncated: false,
            });
            let step = bs.step(1.0, &q, track, &mut times).unwrap().unwrap();
            step.law.unwrap().singular_values
        };
        let (a, b) = ([250.0, 170.0, 350.0, 290.0], [300.0, 220.0, 390.0, 330.0]);
        // J = L(s*) c_J(q): the same at one q whatever the box
        let (ta, tb) = (sv(&mut bs, a, 0.5, true), sv(&mut bs, b, 0.8, true));
        for (x, y) in ta.iter().zip(&tb) {
            assert!(
                (x - y).abs() <= 1e-12 * x.abs().max(1.0),
                "{ta:?} vs {tb:?}"
            );
        }
        // the servo phase's mean interaction follows the box
        let (sa, sb) = (sv(&mut bs, a, 0.5, false), sv(&mut bs, b, 0.8, false));
        assert!((sa[0] - sb[0]).abs() > 1e-3 * sa[0], "{sa:?} vs {sb:?}");
    }

    #[test]
    fn corner_rms_of_a_shifted_box() {
        let a = box_corners(&[10.0, 10.0, 20.0, 30.0]);
        let b = box_corners(&[13.0, 14.0, 23.0, 34.0]);
        assert!((corner_rms(&a, &b) - 5.0).abs() < 1e-12);
    }

    #[test]
    fn still_targets_stay_within_the_radius_over_the_span() {
        let h: Vec<(f64, [f64; 3])> = (0..10)
            .map(|k| (f64::from(k) * 0.1, [0.001 * f64::from(k % 2), 0.0, 1.0]))
            .collect();
        assert!(still(&h, 0.5, 0.005), "1 mm jitter is still");
        let mut moving = h.clone();
        moving.push((1.0, [0.02, 0.0, 1.0]));
        assert!(!still(&moving, 0.5, 0.005));
        // Only the span counts: an old jump is forgotten.
        let mut old = vec![(-1.0, [0.5, 0.0, 1.0])];
        old.extend(h);
        assert!(still(&old, 0.5, 0.005));
        assert!(!still(&old, 0.5, 0.0), "radius 0 turns the gate off");
        assert!(!still(&[], 0.5, 0.005));
    }

    #[test]
    fn a_history_older_than_the_span_is_stale() {
        let h: Vec<(f64, [f64; 3])> = (0..10).map(|k| (f64::from(k) * 0.05, [0.0; 3])).collect();
        assert!(
            !stale(&h, 0.45, 0.45),
            "the newest sample is the measurement's"
        );
        assert!(
            !stale(&h, 0.9, 0.45),
            "0.45 s after the newest sample: not yet"
        );
        assert!(
            stale(&h, 0.95, 0.45),
            "truncated boxes for longer than the span"
        );
        assert!(stale(&[], 0.0, 0.45));
    }

    #[test]
    fn median_depth_ignores_holes_and_short_buffers() {
        let (w, h) = (4, 4);
        let mut d = vec![f32::NAN; w * h];
        d[5] = 2.0;
        d[6] = 3.0;
        d[9] = 4.0;
        let z = median_depth_of(&d, w, h, &[0.0, 0.0, 4.0, 4.0], 1.0).unwrap();
        assert_eq!(z, 3.0);
        assert_eq!(
            median_depth_of(&d[..3], w, h, &[0.0, 0.0, 4.0, 4.0], 1.0),
            None
        );
    }

    /// With `L̂ = L(s)` the feed-forward is the features' rate: the central difference of the
    /// corner features of a box whose corners move at `v` in front of a still camera.
    #[test]
    fn the_feed_forward_is_the_rate_of_the_moving_targets_features() {
        let bbox = |o: Vec3| {
            let pts = [(-0.05, -0.08), (0.05, -0.08), (0.05, 0.08), (-0.05, 0.08)].map(|(x, y)| {
                PointFeature::from_camera_point(&(o + Vec3::new(x, y, 0.0))).unwrap()
            });
            BoundingBox::from_points(pts).unwrap()
        };
        let config = |interaction| LawConfig {
            interaction,
            ..LawConfig::default()
        };
        let desired = vec![Feature::BoxCorners(bbox(Vec3::new(0.0, 0.0, 0.5)))];
        let task = Task::new(desired.clone(), config(InteractionKind::Current)).unwrap();
        let (p, v, h) = (
            Vec3::new(0.03, -0.02, 0.7),
            Vec3::new(0.2, -0.1, 0.15),
            1e-5,
        );
        let ff = feed_forward(&task, &Feature::BoxCorners(bbox(p)), &v).unwrap();
        let s = |o: Vec3| bbox(o).corners_value();
        let fd = (s(p + v * h) - s(p - v * h)) / (2.0 * h);
        assert_eq!(ff.len(), 8);
        for (i, (a, b)) in ff.iter().zip(fd.iter()).enumerate() {
            assert!((a - b).abs() < 1e-8, "row {i}: {a} vs {b}");
        }
        // the desired-matrix law uses L(s*): a different term, as the law inverts that matrix
        let task_d = Task::new(desired, config(InteractionKind::Desired)).unwrap();
        let ffd = feed_forward(&task_d, &Feature::BoxCorners(bbox(p)), &v).unwrap();
        assert!(ffd.iter().zip(&ff).any(|(a, b)| (a - b).abs() > 1e-3));
        // a feature that does not pair with the task's gives none
        let point = Feature::Point(PointFeature::from_camera_point(&p).unwrap());
        assert!(feed_forward(&task, &point, &v).is_none());
    }
}
