//! The servo task one step at a time, for learning: the shape of a Gymnasium `Env`
//! (`reset(seed)` → observation; `step(action)` → observation, reward, terminated, truncated),
//! on the closed loop's own world, detector, desired view and arm (the Python package's
//! `vservo.gym` wraps it; nothing here knows Python).
//!
//! **Episode.** `reset(seed)` builds the run's world as [`crate::run`] does for that seed (the
//! target's seeded start offset and motion), teaches the desired view `s*` by the scenario's
//! `detection.teach` rule, and starts the arm at rest on a seeded look-at pose of the target
//! `phases.approach_distance` (±10 %) away, its azimuth drawn in ±`start_azimuth` about the
//! loop's approach direction and its aim point within ±3 cm of the target; the draw is retried
//! until the hand camera sees the whole target. A moving target's motion clock starts at the
//! reset.
//!
//! **Step.** One step is one hand-camera frame (`1 / clocks.camera_hz` s): the action is held for
//! the frame's physics ticks through the loop's actuators (lag, velocity and acceleration
//! limits); then the hand camera is rendered and the detector runs (on the region of interest
//! around the last box, as in the loop), and its pick of the target with the depth in its box is
//! the observation. There is no latency queue: what a policy sees is this frame's detection.
//!
//! **Action.** Joint velocities `q̇` (rad/s; each clipped to its joint's velocity limit), or a
//! camera twist `(v, ω)` in the camera frame (m/s, rad/s; clipped to 0.5 m/s and 1 rad/s per
//! axis), turned into joint velocities by `q̇ = c_J(q)⁺ (v, ω)` and clipped the same way.
//!
//! **Reward.** `−ε / error_scale_px` per step, `ε` the RMS corner distance (px) of the detected
//! box from `s*` (`−1` on a frame without a detection); `+converged_bonus` on convergence (RMS
//! below `phases.converged_px` for `phases.converged_frames` consecutive frames); `−lost_penalty`
//! when the target has not been detected for more than `phases.lost_search_frames` frames;
//! `−limit_penalty` when the actuators refuse a step at a joint limit. Each of the three ends the
//! episode (`terminated`); `scenario.seconds` of simulated time truncates it.
//!
//! **Expert.** [`ServoEnv::law_action`] is the loop's IBVS law on the current observation (no
//! predictor): the action a classical controller would take, for imitation and as the baseline
//! a learned policy must beat.

use crate::box_servo::{BoxServo, DesiredView, Measurement, box_corners, corner_rms};
use crate::closed_loop::setup;
use crate::closed_loop::stages::{Actuator, ArmState, ConvergenceGate, TargetTrack};
use crate::closed_loop::{median_depth, pick};
use crate::detector::{Detector, Observation};
use crate::error::{Error, Result};
use crate::spec::{DetectorChoice, RunSpec};
use crate::timing::StageTimes;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use vservo_robot::math::{JointVec, Vec3};
use vservo_robot::{AnalyticIk, Chain, Frame};
use vservo_servo::arm::JointIntegrator;
use vservo_sim::{CameraId, World};
use vservo_vision::Intrinsics;
use vservo_vision::render::Frame as RenderFrame;

/// What an action is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ActionKind {
    /// Joint velocities `q̇` (rad/s).
    #[default]
    Joints,
    /// A camera twist `(v, ω)` in the camera frame (m/s, rad/s).
    Twist,
}

/// The translational and rotational bound of a twist action per axis (m/s, rad/s).
pub const TWIST_BOUNDS: [f64; 6] = [0.5, 0.5, 0.5, 1.0, 1.0, 1.0];

/// The reward's terms (module doc).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardConfig {
    /// Corner error (px) worth a reward of −1 per step. Default 100.
    pub error_scale_px: f64,
    /// Reward on convergence. Default 10.
    pub converged_bonus: f64,
    /// Penalty on losing the target. Default 10.
    pub lost_penalty: f64,
    /// Penalty on a refused step at a joint limit. Default 10.
    pub limit_penalty: f64,
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self {
            error_scale_px: 100.0,
            converged_bonus: 10.0,
            lost_penalty: 10.0,
            limit_penalty: 10.0,
        }
    }
}

/// The environment's settings.
#[derive(Debug, Clone)]
pub struct EnvConfig {
    /// The run the episodes are drawn from (its seed is replaced by each reset's).
    pub spec: RunSpec,
    /// What an action is.
    pub action: ActionKind,
    /// The reward's terms.
    pub reward: RewardConfig,
    /// Half-range of the start pose's azimuth about the approach direction (rad). Default 0.35.
    pub start_azimuth: f64,
}

impl EnvConfig {
    /// Settings over `spec` with joint-velocity actions and the default reward.
    #[must_use]
    pub fn new(spec: RunSpec) -> Self {
        Self {
            spec,
            action: ActionKind::Joints,
            reward: RewardConfig::default(),
            start_azimuth: 0.35,
        }
    }
}

/// What the policy sees after a reset or a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnvObservation {
    /// The target's detected box `(x0, y0, x1, y1)` (px); the last one seen on a frame without
    /// a detection (zeros before the first).
    pub box_px: [f64; 4],
    /// Corner errors `s − s*` (px): `(x, y)` of the top-left, top-right, bottom-right and
    /// bottom-left corners.
    pub error_px: [f64; 8],
    /// The depth of the target in its box (m); the last one over a depth hole.
    pub depth: f64,
    /// Whether the target was detected in this frame.
    pub detected: bool,
    /// Joint positions (rad).
    pub q: [f64; 6],
    /// Joint velocities (rad/s).
    pub q_dot: [f64; 6],
}

/// What a step reports besides the observation and the reward.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvInfo {
    /// Simulated time since the reset (s).
    pub t: f64,
    /// RMS corner distance of the detected box from `s*` (px); NaN without a detection.
    pub error_px: f64,
    /// RMS corner distance of the renderer's true box from the true desired box (px); NaN when
    /// the target is out of view.
    pub true_error_px: f64,
    /// The episode ended on convergence.
    pub converged: bool,
    /// The episode ended on a lost target.
    pub lost: bool,
    /// The episode ended on a refused step at a joint limit (the message says which).
    pub joint_limit: Option<String>,
}

/// One step's outcome.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvStep {
    /// The observation after the step.
    pub observation: EnvObservation,
    /// The step's reward.
    pub reward: f64,
    /// Converged, lost or stopped at a joint limit.
    pub terminated: bool,
    /// Out of time (`scenario.seconds`).
    pub truncated: bool,
    /// The rest.
    pub info: EnvInfo,
}

/// One episode's state.
struct Episode {
    world: World,
    target_id: u16,
    class: String,
    servo: BoxServo,
    desired_corners: [[f64; 2]; 4],
    truth_corners: [[f64; 2]; 4],
    track: TargetTrack,
    gate: ConvergenceGate,
    arm: ArmState,
    actuator: Actuator,
    t: f64,
    frames: u64,
    observation: EnvObservation,
    done: bool,
}

/// The servo task as an environment (module doc).
pub struct ServoEnv {
    cfg: EnvConfig,
    chain: Chain,
    ik: AnalyticIk,
    hand: Intrinsics,
    frame: RenderFrame,
    /// Physics ticks per step and the tick (s).
    ticks: (u64, f64),
    /// The episode's detector: a learned one is loaded once and kept across resets; the
    /// oracle is rebuilt per episode over its scene.
    detector: Option<Box<dyn Detector>>,
    episode: Option<Episode>,
}

impl ServoEnv {
    /// An environment over `cfg` (checked; a DETR folder is loaded here, once).
    pub fn new(cfg: EnvConfig) -> Result<Self> {
        let sc = &cfg.spec.scenario;
        sc.validate()?;
        if !(cfg.start_azimuth.is_finite() && (0.0..=1.5).contains(&cfg.start_azimuth)) {
            return Err(Error::Invalid {
                name: "start_azimuth".into(),
                message: format!("{} is not in [0, 1.5] rad", cfg.start_azimuth),
            });
        }
        let r = &cfg.reward;
        let finite = [r.converged_bonus, r.lost_penalty, r.limit_penalty]
            .iter()
            .all(|v| v.is_finite());
        if !(r.error_scale_px.is_finite() && r.error_scale_px > 0.0 && finite) {
            return Err(Error::Invalid {
                name: "reward".into(),
                message: format!(
                    "{r:?}: error_scale_px must be finite and positive, the others finite"
                ),
            });
        }
        let (frame_ticks, _) = sc.clocks.ticks()?;
        let dt = 1.0 / f64::from(sc.clocks.physics_hz);
        let setup::Setup {
            mut world, class, ..
        } = setup::world(&cfg.spec)?;
        let chain = world.chain().clone();
        let ik = chain.analytic_ik()?;
        let hand = world.intrinsics(CameraId::Hand)?;
        let detector = match &cfg.spec.detector {
            DetectorChoice::Oracle => None,
            DetectorChoice::Detr(_) => Some(setup::detector(&cfg.spec, &mut world, &class)?),
        };
        Ok(Self {
            frame: RenderFrame::new(&hand),
            chain,
            ik,
            hand,
            ticks: (frame_ticks, dt),
            detector,
            episode: None,
            cfg,
        })
    }

    /// The settings.
    #[must_use]
    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }

    /// The arm.
    #[must_use]
    pub fn chain(&self) -> &Chain {
        &self.chain
    }

    /// The hand camera's intrinsics (the image's size).
    #[must_use]
    pub fn intrinsics(&self) -> &Intrinsics {
        &self.hand
    }

    /// Each action component's bound: `|a_i| ≤ bound_i` (module doc).
    #[must_use]
    pub fn action_bounds(&self) -> [f64; 6] {
        match self.cfg.action {
            ActionKind::Joints => self.chain.limits().map(|l| l.max_velocity),
            ActionKind::Twist => TWIST_BOUNDS,
        }
    }

    /// The hand camera's last image (RGB8, row-major, `width × height × 3`).
    #[must_use]
    pub fn image(&self) -> &[u8] {
        &self.frame.rgb
    }

    /// The hand camera's last depth image (m, `width × height`).
    #[must_use]
    pub fn depth_image(&self) -> &[f32] {
        &self.frame.depth
    }

    /// The desired box `s*` of the episode (px).
    pub fn desired_box(&self) -> Result<[f64; 4]> {
        Ok(self.episode()?.servo.desired().box_px)
    }

    fn episode(&self) -> Result<&Episode> {
        self.episode.as_ref().ok_or_else(|| Error::Invalid {
            name: "environment".into(),
            message: "reset() must come before step()".into(),
        })
    }

    /// A new episode drawn from `seed` (module doc).
    pub fn reset(&mut self, seed: u64) -> Result<EnvObservation> {
        let mut spec = self.cfg.spec.clone();
        spec.seed = seed;
        let setup::Setup {
            mut world,
            target,
            class,
            id,
            ..
        } = setup::world(&spec)?;
        let sc = &spec.scenario;
        let learned = matches!(spec.detector, DetectorChoice::Detr(_));
        let mut detector = match self.detector.take() {
            Some(d) if learned => d,
            _ => setup::detector(&spec, &mut world, &class)?,
        };
        let truth = setup::teach(&mut world, target, sc, &self.ik, &mut self.frame)?;
        let truth_corners = box_corners(&truth.box_px);
        let (desired, _) =
            setup::law_desired(&spec, detector.as_mut(), &self.frame, &class, truth)?;
        let q = self.start_pose(&mut world, target, id, &desired, seed)?;
        let control_dt = self.ticks.0 as f64 * self.ticks.1;
        let mut servo = BoxServo::new(
            self.chain.clone(),
            self.hand,
            desired,
            &sc.control,
            control_dt,
        )?;
        servo.start_servo(0.0);
        let actuator = Actuator::new(
            JointIntegrator::new(&self.chain, self.ticks.1)?,
            sc.clocks.actuator_lag,
            self.ticks.1,
        );
        let ph = &sc.phases;
        let mut ep = Episode {
            world,
            target_id: id,
            class,
            desired_corners: box_corners(&desired.box_px),
            servo,
            truth_corners,
            track: TargetTrack::new(desired.z),
            gate: ConvergenceGate::new(ph.converged_px, ph.converged_frames),
            arm: ArmState::at_rest(q),
            actuator,
            t: 0.0,
            frames: 0,
            observation: blank_observation(&q),
            done: false,
        };
        self.detector = Some(detector);
        self.sense(&mut ep)?;
        let obs = ep.observation;
        self.episode = Some(ep);
        Ok(obs)
    }

    /// The seeded start joints: a look-at pose of the target in which the hand camera sees all
    /// of it (module doc).
    fn start_pose(
        &mut self,
        world: &mut World,
        target: usize,
        id: u16,
        desired: &DesiredView,
        seed: u64,
    ) -> Result<JointVec> {
        let sc = &self.cfg.spec.scenario;
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0E4B_57A2_7A11_5EED);
        let p = world
            .object_pose(target)
            .ok_or_else(|| Error::NoTarget(sc.target.name.clone()))?
            .translation
            .vector;
        let a = self.cfg.start_azimuth;
        let (w, h) = (
            f64::from(self.hand.width_px),
            f64::from(self.hand.height_px),
        );
        let mut last = None;
        for _ in 0..50 {
            let az = if a > 0.0 {
                rng.random_range(-a..=a)
            } else {
                0.0
            };
            let dist = sc.phases.approach_distance * rng.random_range(0.9..=1.1);
            let jitter = Vec3::from_fn(|_, _| rng.random_range(-0.03..=0.03));
            let aim = p + Vec3::new(0.0, 0.0, 0.1) + jitter;
            let dir = setup::view_direction(&self.chain, &p, az, sc.phases.view_elevation)?;
            let near = JointVec::from(desired.q);
            let q = match setup::look_at_q(&self.chain, &self.ik, &aim, &dir, dist, &near) {
                Ok(q) => q,
                Err(e) => {
                    last = Some(e);
                    continue;
                }
            };
            world.set_joints(&q)?;
            world.set_time(0.0)?;
            world.render(CameraId::Hand, &mut self.frame)?;
            if let Some(b) = setup::target_box(&self.frame, id)
                && b[0] > 0.5
                && b[1] > 0.5
                && b[2] < w - 0.5
                && b[3] < h - 0.5
            {
                return Ok(q);
            }
        }
        Err(last.unwrap_or_else(|| Error::Unreachable {
            what: "start pose",
            message: "no seeded look-at pose shows the whole target in 50 draws".into(),
        }))
    }

    /// Renders the hand camera, detects and measures the target: the episode's observation.
    /// Returns the true box.
    fn sense(&mut self, ep: &mut Episode) -> Result<Option<[f64; 4]>> {
        let sc = &self.cfg.spec.scenario;
        ep.world.set_joints(&ep.arm.q)?;
        ep.world.set_time(ep.t)?;
        ep.world.render(CameraId::Hand, &mut self.frame)?;
        let true_box = setup::target_box(&self.frame, ep.target_id);
        let det = &sc.detection;
        let region = det
            .roi
            .region(ep.track.last_box, ep.track.frames_since_detection);
        let obs = Observation::of_frame(&self.frame, ep.frames, region);
        // set by every reset before its first observation
        let detector = self.detector.as_mut().ok_or_else(|| Error::Invalid {
            name: "environment".into(),
            message: "reset() must come before step()".into(),
        })?;
        let dets = detector.detect(&obs)?;
        ep.frames += 1;
        let (picked, _) = pick(&dets, &ep.class, det.threshold, ep.track.last_box.as_ref());
        let o = &mut ep.observation;
        o.q = ep.arm.q.into();
        o.q_dot = ep.arm.q_dot.into();
        if let Some(d) = picked {
            let b = d.box_px;
            let z = ep
                .track
                .hit(b, median_depth(&self.frame, &b, det.depth_core));
            let w_m_c = ep.world.camera_pose(CameraId::Hand)?;
            ep.servo
                .push(Measurement::new(&self.hand, ep.t, b, z, w_m_c));
            let c = box_corners(&b);
            o.box_px = b;
            o.depth = z;
            o.detected = true;
            for (k, (p, s)) in c.iter().zip(&ep.desired_corners).enumerate() {
                o.error_px[2 * k] = p[0] - s[0];
                o.error_px[2 * k + 1] = p[1] - s[1];
            }
        } else {
            ep.track.miss();
            o.detected = false;
        }
        Ok(true_box)
    }

    /// Holds `action` for one camera frame, then observes (module doc). Errors: a malformed
    /// action (not 6 finite numbers), a step before `reset` or after the episode ended.
    pub fn step(&mut self, action: &[f64]) -> Result<EnvStep> {
        let q_dot = self.joint_command(action)?;
        let mut ep = self.episode.take().ok_or_else(|| Error::Invalid {
            name: "environment".into(),
            message: "reset() must come before step()".into(),
        })?;
        if ep.done {
            self.episode = Some(ep);
            return Err(Error::Invalid {
                name: "environment".into(),
                message: "the episode has ended: call reset()".into(),
            });
        }
        let out = self.advance(&mut ep, q_dot);
        if out.as_ref().is_ok_and(|s| s.terminated || s.truncated) {
            ep.done = true;
        }
        self.episode = Some(ep);
        out
    }

    fn advance(&mut self, ep: &mut Episode, q_dot: JointVec) -> Result<EnvStep> {
        ep.arm.cmd = q_dot;
        let mut joint_limit = None;
        for _ in 0..self.ticks.0 {
            if let Err(e) = ep.actuator.step(&mut ep.arm) {
                joint_limit = Some(e);
                break;
            }
        }
        ep.t += self.ticks.0 as f64 * self.ticks.1;
        let true_box = self.sense(ep)?;
        let sc = &self.cfg.spec.scenario;
        let r = &self.cfg.reward;
        let o = ep.observation;
        let error_px = if o.detected {
            corner_rms(&box_corners(&o.box_px), &ep.desired_corners)
        } else {
            f64::NAN
        };
        let converged = o.detected && ep.gate.update(error_px);
        if !o.detected {
            ep.gate.reset();
        }
        let lost = ep.track.frames_since_detection > sc.phases.lost_search_frames;
        let mut reward = if o.detected {
            -error_px / r.error_scale_px
        } else {
            -1.0
        };
        if converged {
            reward += r.converged_bonus;
        }
        if lost {
            reward -= r.lost_penalty;
        }
        if joint_limit.is_some() {
            reward -= r.limit_penalty;
        }
        let terminated = converged || lost || joint_limit.is_some();
        Ok(EnvStep {
            observation: o,
            reward,
            terminated,
            truncated: !terminated && ep.t >= sc.seconds - 1e-9,
            info: EnvInfo {
                t: ep.t,
                error_px,
                true_error_px: true_box.map_or(f64::NAN, |b| {
                    corner_rms(&box_corners(&b), &ep.truth_corners)
                }),
                converged,
                lost,
                joint_limit,
            },
        })
    }

    /// The joint velocities of `action` (module doc).
    fn joint_command(&self, action: &[f64]) -> Result<JointVec> {
        if action.len() != 6 || !action.iter().all(|a| a.is_finite()) {
            return Err(Error::Invalid {
                name: "action".into(),
                message: format!("{action:?}: expected 6 finite numbers"),
            });
        }
        let bounds = self.action_bounds();
        let a = JointVec::from_fn(|i, _| action[i].clamp(-bounds[i], bounds[i]));
        let q_dot = match self.cfg.action {
            ActionKind::Joints => return Ok(a),
            ActionKind::Twist => {
                let q = self.episode()?.arm.q;
                let j = self.chain.jacobian_local(&q, Frame::Camera);
                j.svd(true, true)
                    .pseudo_inverse(1e-9)
                    .map_err(|e| Error::Invalid {
                        name: "action".into(),
                        message: format!("the camera Jacobian has no pseudo-inverse: {e}"),
                    })?
                    * a
            }
        };
        let lim = self.chain.limits();
        Ok(JointVec::from_fn(|i, _| {
            q_dot[i].clamp(-lim[i].max_velocity, lim[i].max_velocity)
        }))
    }

    /// The loop's IBVS law on the current observation, as an action of this environment's kind
    /// (zero while the law holds or has no measurement).
    pub fn law_action(&mut self) -> Result<[f64; 6]> {
        let kind = self.cfg.action;
        let ep = self.episode.as_mut().ok_or_else(|| Error::Invalid {
            name: "environment".into(),
            message: "reset() must come before law_action()".into(),
        })?;
        let step = ep
            .servo
            .step(ep.t, &ep.arm.q, false, &mut StageTimes::default())?;
        Ok(match step {
            Some(s) if s.hold.is_none() => match kind {
                ActionKind::Joints => s.q_dot.into(),
                ActionKind::Twist => s.camera_twist,
            },
            _ => [0.0; 6],
        })
    }
}

/// Before the first detection: zeros, `detected` false.
fn blank_observation(q: &JointVec) -> EnvObservation {
    EnvObservation {
        box_px: [0.0; 4],
        error_px: [0.0; 8],
        depth: 0.0,
        detected: false,
        q: (*q).into(),
        q_dot: [0.0; 6],
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::predictor::PredictorChoice;
    use crate::scenario::Scenario;

    fn env(action: ActionKind) -> ServoEnv {
        let spec = RunSpec {
            scenario: Scenario::default(),
            seed: 0,
            detector: DetectorChoice::Oracle,
            predictor: PredictorChoice::None,
            animate: false,
        };
        ServoEnv::new(EnvConfig {
            action,
            ..EnvConfig::new(spec)
        })
        .unwrap()
    }

    /// The law as the policy converges; the same seed gives the same episode bit for bit.
    #[test]
    fn the_law_as_policy_converges_and_a_seed_fixes_the_episode() {
        let run = |kind| {
            let mut e = env(kind);
            let first = e.reset(3).unwrap();
            let mut last = None;
            for _ in 0..900 {
                let a = e.law_action().unwrap();
                let s = e.step(&a).unwrap();
                let end = s.terminated || s.truncated;
                last = Some(s);
                if end {
                    break;
                }
            }
            (first, last.unwrap())
        };
        let (o1, s1) = run(ActionKind::Joints);
        assert!(o1.detected);
        assert!(s1.info.converged, "{:?}", s1.info);
        assert!(s1.info.true_error_px < 2.0, "{:?}", s1.info);
        let (o2, s2) = run(ActionKind::Joints);
        assert_eq!(o1, o2);
        assert_eq!(s1, s2);
        let (_, s3) = run(ActionKind::Twist);
        assert!(s3.info.converged, "{:?}", s3.info);
    }

    #[test]
    fn bad_actions_and_steps_out_of_order_are_errors() {
        let mut e = env(ActionKind::Joints);
        assert!(e.step(&[0.0; 6]).is_err());
        e.reset(1).unwrap();
        assert!(e.step(&[0.0; 5]).is_err());
        assert!(e.step(&[f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0]).is_err());
        // a huge action is clipped, not refused
        let s = e.step(&[1e9, 0.0, 0.0, 0.0, 0.0, 0.0]).unwrap();
        assert!(s.observation.q_dot[0] <= e.action_bounds()[0] + 1e-12);
    }
}
