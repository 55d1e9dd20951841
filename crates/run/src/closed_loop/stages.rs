//! The small exact parts of the loop's stages, each with the contract its unit tests check:
//!
//! - [`LatencyQueue`] (the *delay* stage): a measurement captured at `t_c` reaches the law at the
//!   first physics tick `t ≥ t_c + latency` (`latency = latency_frames / camera_hz`; a tolerance
//!   of 1 ns absorbs the ticks' rounding), in capture order;
//! - [`TargetTrack`] (the lost-target bookkeeping of *measure*): the last box, the last depth and
//!   the frames since the last detection, read as [`Sight`]: seen, holding still after
//!   `lost_hold_frames` frames without a detection, searching with the side camera after
//!   `lost_search_frames`;
//! - [`ConvergenceGate`] (*control*'s servo → track gate): converged after `frames` consecutive
//!   control steps with the RMS corner error below `px` (a step at or above it starts the count
//!   again); the ROS servo node uses the same gate;
//! - [`ReaimGate`] (the approach's *re-aim*): `frames` hand-camera fixes in a row, each within
//!   `distance / 2` of the first, whose mean lies farther than `distance` from the aim and
//!   within `within` of the side camera's fix, give that mean as the new aim (and the count
//!   starts again); a frame without a fix, or a fix that disagrees, starts the count again from
//!   it; `distance = 0` never re-aims;
//! - [`after_move`] (the phase machine's transitions when a joint-space move ends);
//! - [`Actuator`] (*actuate*): the first-order actuator lag `τ ṙ = u − r` of the commanded joint
//!   velocity `r` towards the law's command `u`, one explicit Euler step per physics tick with the
//!   gain `dt/τ` capped at 1 (no lag for `τ = 0`), then the arm's
//!   [`JointIntegrator`] under the velocity and acceleration limits.

use crate::record::Phase;
use std::collections::VecDeque;
use vservo_robot::math::{JointVec, Vec3};
use vservo_servo::arm::JointIntegrator;

/// Items on their way to the law, each available `latency` seconds after its capture.
#[derive(Debug, Clone)]
pub struct LatencyQueue<T> {
    latency: f64,
    pending: VecDeque<(f64, T)>,
}

impl<T> LatencyQueue<T> {
    /// A queue delaying by `frames` camera periods at `camera_hz`.
    #[must_use]
    pub fn new(frames: u32, camera_hz: u32) -> Self {
        Self {
            latency: f64::from(frames) / f64::from(camera_hz),
            pending: VecDeque::new(),
        }
    }

    /// The delay (s).
    #[must_use]
    pub fn latency(&self) -> f64 {
        self.latency
    }

    /// Queues `item`, captured at `t_capture`.
    pub fn push(&mut self, t_capture: f64, item: T) {
        self.pending
            .push_back((t_capture + self.latency - 1e-9, item));
    }

    /// The items available at `t`, oldest first, taken out of the queue.
    pub fn release(&mut self, t: f64) -> impl Iterator<Item = T> + '_ {
        let n = self
            .pending
            .iter()
            .take_while(|(available, _)| *available <= t)
            .count();
        self.pending.drain(..n).map(|(_, m)| m)
    }

    /// Drops what is on its way (a new servo phase starts from fresh measurements).
    pub fn clear(&mut self) {
        self.pending.clear();
    }

    /// Items on their way.
    #[must_use]
    pub fn len(&self) -> usize {
        self.pending.len()
    }

    /// Whether nothing is on its way.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.pending.is_empty()
    }
}

/// What the loop knows of the target between detections.
#[derive(Debug, Clone, PartialEq)]
pub struct TargetTrack {
    /// The last detected box (px), the hand camera's region of interest and the tie-break of
    /// [`super::pick`].
    pub last_box: Option<[f64; 4]>,
    /// Camera frames since the last detection (0 on a frame with one).
    pub frames_since_detection: u32,
    /// The last depth measured on the target (m), reused over a depth hole.
    pub last_z: f64,
}

/// How the law sees the target, from the frames since the last detection.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sight {
    /// Detected within the last `lost_hold_frames` frames: the law runs.
    Seen,
    /// Not detected for more than `lost_hold_frames` frames: the arm holds still; `just_lost`
    /// on the first such frame.
    Hold {
        /// The first frame of the hold.
        just_lost: bool,
    },
    /// Not detected for more than `lost_search_frames` frames: the side camera searches.
    Search,
}

impl TargetTrack {
    /// Nothing detected yet; `z` the depth to assume until a measurement (the desired one).
    #[must_use]
    pub fn new(z: f64) -> Self {
        Self {
            last_box: None,
            frames_since_detection: 0,
            last_z: z,
        }
    }

    /// A frame with a detection of `b`; `z` its depth, `None` over a hole. Returns the depth to
    /// use: `z`, else the last one.
    pub fn hit(&mut self, b: [f64; 4], z: Option<f64>) -> f64 {
        self.frames_since_detection = 0;
        self.last_box = Some(b);
        if let Some(z) = z {
            self.last_z = z;
        }
        self.last_z
    }

    /// A frame without a detection.
    pub fn miss(&mut self) {
        self.frames_since_detection = self.frames_since_detection.saturating_add(1);
    }

    /// The sight after `hold` frames allowed without a detection and `search` before a search.
    #[must_use]
    pub fn sight(&self, hold: u32, search: u32) -> Sight {
        let n = self.frames_since_detection;
        if n > search {
            Sight::Search
        } else if n > hold {
            Sight::Hold {
                just_lost: n == hold + 1,
            }
        } else {
            Sight::Seen
        }
    }
}

/// The servo → track gate: `frames` consecutive steps below `px`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConvergenceGate {
    px: f64,
    frames: u32,
    below: u32,
}

impl ConvergenceGate {
    /// A gate at `px` (RMS corner error) for `frames` consecutive steps.
    #[must_use]
    pub fn new(px: f64, frames: u32) -> Self {
        Self {
            px,
            frames,
            below: 0,
        }
    }

    /// One step with the error `error_px`: whether the gate opens (and stays open) now.
    pub fn update(&mut self, error_px: f64) -> bool {
        if error_px < self.px {
            self.below = self.below.saturating_add(1);
        } else {
            self.below = 0;
        }
        self.below >= self.frames
    }

    /// Starts the count again (a new servo phase).
    pub fn reset(&mut self) {
        self.below = 0;
    }

    /// Consecutive steps below the threshold so far.
    #[must_use]
    pub fn below(&self) -> u32 {
        self.below
    }
}

/// The approach's re-aim decision (module doc).
#[derive(Debug, Clone, PartialEq)]
pub struct ReaimGate {
    distance: f64,
    within: f64,
    frames: usize,
    fixes: Vec<Vec3>,
}

impl ReaimGate {
    /// A gate re-aiming beyond `distance` (m) and within `within` (m) of the side camera's
    /// fix after `frames` agreeing fixes (`frames ≥ 1`).
    #[must_use]
    pub fn new(distance: f64, within: f64, frames: u32) -> Self {
        Self {
            distance,
            within,
            frames: (frames as usize).max(1),
            fixes: Vec::new(),
        }
    }

    /// Forgets the fixes so far (a new approach).
    pub fn clear(&mut self) {
        self.fixes.clear();
    }

    /// One frame's fix of the target (`None`: none this frame) against the current `aim` and
    /// the side camera's fix `side`: the new aim when due.
    pub fn push(&mut self, fix: Option<Vec3>, aim: &Vec3, side: &Vec3) -> Option<Vec3> {
        let Some(p) = fix.filter(|p| self.distance > 0.0 && p.iter().all(|v| v.is_finite())) else {
            self.fixes.clear();
            return None;
        };
        if self
            .fixes
            .first()
            .is_some_and(|f0| (p - f0).norm() > self.distance / 2.0)
        {
            self.fixes.clear();
        }
        self.fixes.push(p);
        if self.fixes.len() < self.frames {
            return None;
        }
        let mean = self.fixes.iter().sum::<Vec3>() / self.fixes.len() as f64;
        self.fixes.clear();
        ((mean - aim).norm() > self.distance && (mean - side).norm() <= self.within).then_some(mean)
    }
}

/// The phase after the joint-space move of `phase` ends: the retract move leads to the side
/// camera's search; an approach to the first servo phase or, once the target's motion clock
/// has started (`tracking_started`), straight back to tracking (a moving target is not held
/// for a sub-pixel convergence, which would leave the predictor out).
#[must_use]
pub fn after_move(phase: Phase, tracking_started: bool) -> Phase {
    match (phase, tracking_started) {
        (Phase::Retract, _) => Phase::Acquire,
        (_, false) => Phase::Servo,
        (_, true) => Phase::Track,
    }
}

/// The arm's joints and the velocities on their way to them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmState {
    /// Joint positions (rad).
    pub q: JointVec,
    /// Joint velocities (rad/s).
    pub q_dot: JointVec,
    /// The commanded velocity after the actuator lag (rad/s).
    pub q_dot_ref: JointVec,
    /// The law's (or the move's) command (rad/s).
    pub cmd: JointVec,
}

impl ArmState {
    /// At rest at `q`.
    #[must_use]
    pub fn at_rest(q: JointVec) -> Self {
        Self {
            q,
            q_dot: JointVec::zeros(),
            q_dot_ref: JointVec::zeros(),
            cmd: JointVec::zeros(),
        }
    }
}

/// The actuators: lag, then the limited integration (module doc).
#[derive(Debug, Clone)]
pub struct Actuator {
    lag: f64,
    dt: f64,
    integrator: JointIntegrator,
}

impl Actuator {
    /// Actuators with the time constant `lag` (s, 0 for none) over `integrator`'s period `dt`.
    #[must_use]
    pub fn new(integrator: JointIntegrator, lag: f64, dt: f64) -> Self {
        Self {
            lag,
            dt,
            integrator,
        }
    }

    /// One physics tick of `arm` towards `arm.cmd`. A step the integrator refuses (a joint
    /// limit) stops the arm and is returned as the error's text.
    pub fn step(&self, arm: &mut ArmState) -> Result<(), String> {
        if self.lag > 0.0 {
            arm.q_dot_ref += (arm.cmd - arm.q_dot_ref) * (self.dt / self.lag).min(1.0);
        } else {
            arm.q_dot_ref = arm.cmd;
        }
        match self.integrator.step(&arm.q, &arm.q_dot, &arm.q_dot_ref) {
            Ok(s) => {
                arm.q = s.q;
                arm.q_dot = s.q_dot;
                Ok(())
            }
            Err(e) => {
                arm.q_dot = JointVec::zeros();
                arm.q_dot_ref = JointVec::zeros();
                Err(e.to_string())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::float_cmp)]
    use super::*;
    use vservo_robot::Chain;

    #[test]
    fn reaim_gate_turns_to_agreeing_fixes_far_from_the_aim() {
        let aim = Vec3::new(1.0, 0.0, 0.8);
        let far = Vec3::new(1.2, 0.1, 0.8);
        let mut g = ReaimGate::new(0.1, 0.5, 3);
        assert_eq!(g.push(Some(far), &aim, &aim), None);
        assert_eq!(
            g.push(Some(far + Vec3::new(0.02, 0.0, 0.0)), &aim, &aim),
            None
        );
        let got = g
            .push(Some(far - Vec3::new(0.02, 0.0, 0.0)), &aim, &aim)
            .unwrap();
        assert!((got - far).norm() < 1e-15);
        // the count starts again after a re-aim
        assert_eq!(g.push(Some(far), &aim, &aim), None);
        // a missing fix or one that disagrees (> distance / 2 from the first) restarts the count
        let mut g = ReaimGate::new(0.1, 0.5, 2);
        assert_eq!(g.push(Some(far), &aim, &aim), None);
        assert_eq!(g.push(None, &aim, &aim), None);
        assert_eq!(g.push(Some(far), &aim, &aim), None);
        let next = far + Vec3::new(0.06, 0.0, 0.0);
        assert_eq!(g.push(Some(next), &aim, &aim), None);
        assert!(g.push(Some(next), &aim, &aim).is_some());
        // fixes within `distance` of the aim, beyond `within` of the side camera's, non-finite
        // ones, and distance 0 never re-aim
        let mut g = ReaimGate::new(0.1, 0.5, 1);
        assert_eq!(
            g.push(Some(aim + Vec3::new(0.0, 0.099, 0.0)), &aim, &aim),
            None
        );
        assert_eq!(
            g.push(Some(aim + Vec3::new(0.0, 0.6, 0.0)), &aim, &aim),
            None
        );
        let side = aim + Vec3::new(0.0, 0.5, 0.0);
        assert!(
            g.push(Some(aim + Vec3::new(0.0, 0.6, 0.0)), &aim, &side)
                .is_some()
        );
        assert_eq!(
            g.push(Some(Vec3::new(f64::NAN, 0.0, 0.0)), &aim, &aim),
            None
        );
        let mut g = ReaimGate::new(0.0, 0.5, 1);
        assert_eq!(g.push(Some(far), &aim, &aim), None);
    }

    /// At 30 frames/s and 1 kHz physics a measurement two frames old reaches the law at the
    /// first tick ≥ 2/30 s after capture: the 67th tick after a capture at tick 0, not the 66th.
    #[test]
    fn latency_queue_releases_at_the_first_tick_after_the_delay() {
        let mut q = LatencyQueue::new(2, 30);
        assert!((q.latency() - 2.0 / 30.0).abs() < 1e-15);
        q.push(0.0, "a");
        q.push(1.0 / 30.0, "b");
        let ticks: Vec<(u64, Vec<&str>)> = (0..=120u64)
            .map(|k| (k, q.release(k as f64 * 1e-3).collect::<Vec<_>>()))
            .filter(|(_, v)| !v.is_empty())
            .collect();
        assert_eq!(ticks, [(67, vec!["a"]), (100, vec!["b"])]);
        assert!(q.is_empty());
        // Zero latency: available on the tick of its capture; two at once come oldest first.
        let mut q = LatencyQueue::new(0, 30);
        q.push(0.5, 1);
        q.push(0.5, 2);
        assert_eq!(q.release(0.499).count(), 0);
        assert_eq!(q.release(0.5).collect::<Vec<_>>(), [1, 2]);
        // A cleared queue releases nothing.
        let mut q = LatencyQueue::new(1, 30);
        q.push(0.0, 1);
        assert_eq!(q.len(), 1);
        q.clear();
        assert_eq!(q.release(10.0).count(), 0);
    }

    #[test]
    fn target_track_holds_then_searches() {
        let mut tr = TargetTrack::new(0.5);
        assert_eq!(tr.sight(3, 30), Sight::Seen);
        // a hole keeps the last depth, a depth replaces it
        assert_eq!(tr.hit([1.0, 2.0, 3.0, 4.0], None), 0.5);
        assert_eq!(tr.hit([1.0, 2.0, 3.0, 5.0], Some(0.7)), 0.7);
        assert_eq!(tr.hit([1.0, 2.0, 3.0, 6.0], None), 0.7);
        assert_eq!(tr.last_box, Some([1.0, 2.0, 3.0, 6.0]));
        let mut sights = Vec::new();
        for _ in 0..32 {
            tr.miss();
            sights.push(tr.sight(3, 30));
        }
        // misses 1-3 seen, 4 just lost, 5-30 holding, 31 on searching
        assert!(sights[..3].iter().all(|s| *s == Sight::Seen));
        assert_eq!(sights[3], Sight::Hold { just_lost: true });
        assert!(
            sights[4..30]
                .iter()
                .all(|s| *s == Sight::Hold { just_lost: false })
        );
        assert_eq!(&sights[30..], [Sight::Search, Sight::Search]);
        // the last box survives the misses; a detection ends them
        assert_eq!(tr.last_box, Some([1.0, 2.0, 3.0, 6.0]));
        tr.hit([0.0; 4], Some(1.0));
        assert_eq!(
            (tr.frames_since_detection, tr.sight(3, 30)),
            (0, Sight::Seen)
        );
        // the count saturates instead of wrapping back to "seen"
        tr.frames_since_detection = u32::MAX;
        tr.miss();
        assert_eq!(tr.sight(3, 30), Sight::Search);
    }

    #[test]
    fn convergence_gate_needs_consecutive_steps_below_the_threshold() {
        let mut g = ConvergenceGate::new(1.0, 3);
        let opened: Vec<bool> = [0.5, 0.9, 1.0, 0.2, 0.3, 0.99, 0.1, 5.0]
            .iter()
            .map(|&e| g.update(e))
            .collect();
        // 1.0 is not below 1.0: the count restarts; open on the third consecutive step
        assert_eq!(
            opened,
            [false, false, false, false, false, true, true, false]
        );
        g.update(0.1);
        assert_eq!(g.below(), 1);
        g.reset();
        assert_eq!(g.below(), 0);
        // a NaN error is not below anything
        assert!(!g.update(f64::NAN));
        assert_eq!(g.below(), 0);
    }

    #[test]
    fn moves_end_in_the_phase_their_purpose_names() {
        assert_eq!(after_move(Phase::Retract, false), Phase::Acquire);
        assert_eq!(after_move(Phase::Retract, true), Phase::Acquire);
        assert_eq!(after_move(Phase::Approach, false), Phase::Servo);
        assert_eq!(after_move(Phase::Approach, true), Phase::Track);
    }

    fn actuator(lag: f64) -> (Actuator, ArmState) {
        let chain = Chain::er20_1780(0.104).unwrap();
        let dt = 1e-3;
        let q0 = JointVec::from([0.0, -1.2, 0.4, 0.0, 0.8, 0.0]);
        (
            Actuator::new(JointIntegrator::new(&chain, dt).unwrap(), lag, dt),
            ArmState::at_rest(q0),
        )
    }

    /// With a lag τ the commanded velocity after n ticks is `u (1 − (1 − dt/τ)ⁿ)` (explicit Euler
    /// of `τ ṙ = u − r`), which the joint velocity follows while the acceleration allows.
    #[test]
    fn actuator_lag_is_a_first_order_step_response() {
        let (act, mut arm) = actuator(0.05);
        arm.cmd = JointVec::from([0.1, 0.0, 0.0, 0.0, 0.0, 0.0]);
        for n in 1..=50 {
            act.step(&mut arm).unwrap();
            let want = 0.1 * (1.0 - (1.0 - 1e-3 / 0.05f64).powi(n));
            assert!((arm.q_dot_ref[0] - want).abs() < 1e-15, "tick {n}");
            assert!((arm.q_dot[0] - want).abs() < 1e-12, "tick {n}");
        }
        assert_eq!(arm.q_dot[1], 0.0);
        // no lag: the command at once (within the acceleration limit)
        let (act, mut arm) = actuator(0.0);
        arm.cmd = JointVec::from([0.0, 0.0, 0.0, 0.0, 0.0, 1e-3]);
        act.step(&mut arm).unwrap();
        assert_eq!(arm.q_dot_ref, arm.cmd);
        assert_eq!(arm.q_dot, arm.cmd);
        assert!((arm.q[5] - 1e-6).abs() < 1e-18);
    }

    /// A step that would carry a joint past its position limit is refused by the integrator:
    /// the arm stops where it is and the error names the joint.
    #[test]
    fn actuator_stops_the_arm_on_a_refused_step() {
        let (act, mut arm) = actuator(0.0);
        let max = Chain::er20_1780(0.104).unwrap().limits()[0].max;
        arm.q[0] = max - 1e-5;
        let q = arm.q;
        arm.q_dot = JointVec::from([0.5, 0.0, 0.0, 0.0, 0.0, 0.0]);
        arm.cmd = arm.q_dot;
        let e = act.step(&mut arm).unwrap_err();
        assert!(e.starts_with("joint 1 position"), "{e}");
        assert_eq!(arm.q, q);
        assert_eq!(arm.q_dot, JointVec::zeros());
        assert_eq!(arm.q_dot_ref, JointVec::zeros());
    }
}
