//! Eye-in-hand servoing on a six-joint arm: the law in joint space, a joint-limit-avoidance
//! secondary task in the task's null space, singularity slow-down, and whole-vector scaling to
//! the joint limits; [`JointIntegrator`] integrates under the acceleration limits.
//!
//! Stages of [`ArmController::command`], in order (frames: `c` camera, `e` flange, `b` base):
//!
//! 1. **Jacobian**: `c_J(q) = c_V_e · e_J_e(q)`, the camera twist per joint rate, taken at the
//!    camera origin and expressed in the camera frame (the robot crate's
//!    `jacobian_local(q, Frame::Camera)`; `c_V_e` is the twist transform of `c_m_e = e_m_c⁻¹`).
//! 2. **Main task**: with `J = L̂ c_J` the law of [`crate::task`] gives
//!    `q̇₁ = −λ J⁺ e` (equivalently `c_J⁺ v_c` for a full-rank task: `(L̂ c_J)⁺ = c_J⁻¹ L̂⁺`).
//! 3. **Secondary task**: `q̇ = q̇₁ + (I − J⁺J) q̇₂`, with `q̇₂ = −k g(q)` pushing joints out of
//!    an activation band of width `ρ (q_max − q_min)` at each end of their range:
//!    `g_i = (q_i − q_i^hi)/Δ_i` above `q_i^hi = q_max − ρΔ_i`, `(q_i − q_i^lo)/Δ_i` below
//!    `q_i^lo = q_min + ρΔ_i`, 0 between (Chaumette & Marchand, *A redundancy-based iterative
//!    approach for avoiding joint limits*, IEEE TRA 2001). The projector `I − J⁺J` keeps the main
//!    task unaffected to first order. **With a 6-DOF arm and a rank-6 task (four points) the null
//!    space is empty, `I − J⁺J = 0`, and the secondary task does nothing**; it acts for tasks of
//!    lower rank (e.g. one centred point, rank 2: a 4-dimensional null space) or when the task
//!    loses rank.
//! 4. **Singularity**: with `c_J = U Σ Vᵀ` and `κ = σ_max/σ_min` its 2-norm condition number
//!    (mixed units, metres and radians: thresholds are for this arm and camera mount), one of
//!    ([`SingularityHandling`]):
//!    - **damped** (the default): with `ε = σ_max/κ_lo`, the command's component along each
//!      right singular vector `v_i` with `σ_i < ε` is scaled by `(σ_i/ε)²`,
//!      `q̇ ← q̇ − Σ_{σ_i<ε} (1 − σ_i²/ε²)(v_iᵀq̇) v_i`; the other components are untouched.
//!      That is damped least squares (Nakamura & Hanafusa 1986, Wampler 1986),
//!      `q̇ ← c_J^# c_J q̇` with `c_J^# = Σ σ_i/(σ_i² + λ_i²) v_i u_iᵀ`, with a damping per
//!      direction `λ_i² = ε² − σ_i²` that is 0 at `σ_i = ε` and grows towards the singularity
//!      (variable damping as in Maciejewski & Klein 1988, per direction as in Buss & Kim's
//!      selectively damped least squares). The joint rate along `v_i` is then at most
//!      `|u_iᵀ v_c| σ_i/ε²` instead of `|u_iᵀ v_c|/σ_i`: near the singularity the arm gives up
//!      only the camera motion it can hardly make and keeps the rest, so it moves on through or
//!      away from the singularity instead of halting there.
//!    - **slowdown** (MoveIt Servo's): if the command moves towards the singularity
//!      (`κ(q + q̇ Δt) > κ(q)`), it is scaled by `1 − (κ − κ_lo)/(κ_stop − κ_lo)` for
//!      `κ_lo < κ < κ_stop` and stopped beyond `κ_stop`; commands moving away are not scaled.
//!      Safe, but it can hold the arm at `κ_stop` for good: every command that would reduce the
//!      feature error may point further into the singularity.
//!
//!    The reported factor is `‖q̇_after‖/‖q̇_before‖` in both cases.
//! 5. **Joint velocity limits**: one factor `min_i(q̇_max,i / |q̇_i|)` for the whole vector
//!    ([`crate::saturation`]): no joint is clipped on its own.
//! 6. **Joint position limits**: each joint moving towards a limit at distance `d_i` may move at
//!    most `min(d_i/Δt, √(2 a_max,i d_i))` (it must still be able to brake), again as one factor
//!    for the whole vector ([`PositionLimitHandling::Scale`], the default). A joint at its limit
//!    that the task drives outward then holds the whole arm still. With
//!    [`PositionLimitHandling::Clamp`] such a joint is first held at the rate it may still move
//!    and the other joints make the camera twist by least squares ([`clamp_at_limits`], the
//!    clamping step of Saturation in the Null Space, Flacco, De Luca & Khatib 2012), then the
//!    velocity and position factors apply to what is left.
//!
//! Every factor is reported; none is hidden.

use crate::error::{Error, Result, check_positive};
use crate::features::Feature;
use crate::saturation::saturation_scale;
use crate::task::{LawInput, LawOutput, Task, Workspace};
use nalgebra::Vector6;
use serde::{Deserialize, Serialize};
use vservo_robot::kinematics::condition_number;
use vservo_robot::math::{Jacobian, JointVec, Twist};
use vservo_robot::{Chain, Frame, JointLimits};

/// The joint-limit-avoidance secondary task (module doc, stage 3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct JointLimitAvoidance {
    /// Gain `k` (rad/s per unit of normalized excursion), `> 0`. Default 1.
    pub gain: f64,
    /// Activation band `ρ` as a fraction of each joint's range, in (0, 0.5). Default 0.1.
    pub activation: f64,
}

impl Default for JointLimitAvoidance {
    fn default() -> Self {
        Self {
            gain: 1.0,
            activation: 0.1,
        }
    }
}

impl JointLimitAvoidance {
    /// `q̇₂ = −k g(q)` (rad/s); joints with infinite limits contribute 0.
    #[must_use]
    pub fn command(&self, q: &JointVec, limits: &[JointLimits; 6]) -> JointVec {
        JointVec::from_fn(|i, _| {
            let l = &limits[i];
            let range = l.max - l.min;
            if !range.is_finite() {
                return 0.0;
            }
            let (lo, hi) = (
                l.min + self.activation * range,
                l.max - self.activation * range,
            );
            let g = if q[i] > hi {
                (q[i] - hi) / range
            } else if q[i] < lo {
                (q[i] - lo) / range
            } else {
                0.0
            };
            -self.gain * g
        })
    }
}

/// How stage 4 of [`ArmController::command`] treats commands near a singularity of `c_J`
/// (module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SingularityHandling {
    /// Damped least squares on the directions with `σ_i < σ_max/κ_lo` only (the default).
    #[default]
    Damped,
    /// The whole command scaled when it moves towards the singularity, stopped at `κ_stop`.
    Slowdown,
}

/// How stage 6 of [`ArmController::command`] keeps the joints inside their position limits
/// (module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PositionLimitHandling {
    /// One factor for the whole vector (the default): the direction is kept, but a joint at
    /// its limit that the task drives outward holds the whole arm still, for good when nothing
    /// else changes.
    #[default]
    Scale,
    /// Clamp that joint at the rate it may still move and let the others make the camera twist
    /// by least squares, then the whole-vector factor for what is left (module doc).
    Clamp,
}

/// Configuration of the eye-in-hand controller.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ArmConfig {
    /// Control period Δt (s), `> 0`. Default 0.04.
    pub dt: f64,
    /// Stage 4's behaviour near a singularity. Default [`SingularityHandling::Damped`].
    pub singularity: SingularityHandling,
    /// `κ_lo`: the condition number of `c_J` above which stage 4 acts (damped: directions with
    /// `σ_i < σ_max/κ_lo` are damped; slowdown: commands towards the singularity slow down).
    /// Default 30 (the ER20 with the default camera mount has κ ≈ 5–10 in its usual workspace
    /// and κ ≈ 50 at q5 = 0.1 rad).
    pub condition_slowdown: f64,
    /// `κ_stop`: with [`SingularityHandling::Slowdown`], the condition number at which commands
    /// towards the singularity stop, `> condition_slowdown`. Default 60.
    pub condition_stop: f64,
    /// The secondary task; `None` to disable. Default enabled.
    pub joint_limit_avoidance: Option<JointLimitAvoidance>,
    /// Stage 6's behaviour at a joint's position limit. Default
    /// [`PositionLimitHandling::Scale`].
    pub position_limits: PositionLimitHandling,
}

impl Default for ArmConfig {
    fn default() -> Self {
        Self {
            dt: 0.04,
            singularity: SingularityHandling::Damped,
            condition_slowdown: 30.0,
            condition_stop: 60.0,
            joint_limit_avoidance: Some(JointLimitAvoidance::default()),
            position_limits: PositionLimitHandling::Scale,
        }
    }
}

impl ArmConfig {
    /// Checks every parameter's range.
    pub fn validate(&self) -> Result<()> {
        check_positive("arm.dt", self.dt)?;
        check_positive("arm.condition_slowdown", self.condition_slowdown)?;
        if self.condition_stop.is_nan() || self.condition_stop <= self.condition_slowdown {
            return Err(Error::InvalidParameter {
                name: "arm.condition_stop",
                value: self.condition_stop,
                reason: "must be > condition_slowdown",
            });
        }
        if let Some(j) = &self.joint_limit_avoidance {
            check_positive("arm.joint_limit_avoidance.gain", j.gain)?;
            if !(j.activation > 0.0 && j.activation < 0.5) {
                return Err(Error::InvalidParameter {
                    name: "arm.joint_limit_avoidance.activation",
                    value: j.activation,
                    reason: "must lie in (0, 0.5)",
                });
            }
        }
        Ok(())
    }
}

/// The joint command of one period and why it is what it is.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ArmCommand {
    /// The joint velocity to apply (rad/s), after every scaling.
    pub q_dot: JointVec,
    /// The law's output (its `v` is the unscaled main-task joint velocity `q̇₁`).
    pub law: LawOutput,
    /// The secondary-task contribution after projection, `(I − J⁺J) q̇₂` (rad/s).
    pub secondary: JointVec,
    /// Dimension of the task's null space, `6 − rank`.
    pub null_space_dim: usize,
    /// κ(c_J) at `q`.
    pub condition: f64,
    /// Singularity factor in [0, 1] (stage 4).
    pub singularity_scale: f64,
    /// Velocity-limit factor in (0, 1] (stage 5).
    pub velocity_scale: f64,
    /// Position-limit factor in [0, 1] (stage 6, after any clamping).
    pub position_scale: f64,
    /// Joints clamped at their position limits by [`PositionLimitHandling::Clamp`] (stage 6).
    pub clamped: usize,
    /// `c_J q̇`: the camera twist the command produces (m/s, rad/s, camera frame).
    pub camera_twist: Twist,
}

/// The eye-in-hand controller of one arm (module doc). Pure: [`ArmController::command`] is a
/// function of the configuration, the joint state and the features.
#[derive(Debug, Clone)]
pub struct ArmController {
    chain: Chain,
    config: ArmConfig,
}

impl ArmController {
    /// A controller for `chain` (its `e_m_c` is the camera mount).
    pub fn new(chain: Chain, config: ArmConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self { chain, config })
    }

    /// The chain.
    #[must_use]
    pub fn chain(&self) -> &Chain {
        &self.chain
    }
    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &ArmConfig {
        &self.config
    }

    /// The joint velocity for the current features seen at `q` (stages 1–6 of the module doc).
    /// `input.c_j` is ignored (computed here); its other fields pass to the law.
    pub fn command(
        &self,
        q: &JointVec,
        task: &Task,
        current: &[Feature],
        input: &LawInput<'_>,
        ws: &mut Workspace,
    ) -> Result<ArmCommand> {
        self.chain.check_configuration(q)?;
        let limits = self.chain.limits();
        // 1. Jacobian.
        let c_j = self.chain.jacobian_local(q, Frame::Camera);
        // 2. Main task in joint space.
        let law = task.compute(
            current,
            &LawInput {
                c_j: Some(&c_j),
                ..*input
            },
            ws,
        )?;
        // 3. Secondary task in the null space.
        let secondary = match &self.config.joint_limit_avoidance {
            Some(jla) if law.rank < 6 => ws.null_space_projector() * jla.command(q, &limits),
            _ => JointVec::zeros(),
        };
        let mut q_dot = law.v + secondary;
        // 4. Singularity.
        let svd = c_j.svd(false, true);
        let condition = condition_of(&svd.singular_values);
        let before = q_dot.norm();
        match self.config.singularity {
            SingularityHandling::Damped => {
                q_dot = damp_singular_directions(&svd, &q_dot, self.config.condition_slowdown);
            }
            SingularityHandling::Slowdown => {
                q_dot *= self.slowdown_scale(q, &q_dot, condition);
            }
        }
        let singularity_scale = if before > 0.0 {
            (q_dot.norm() / before).min(1.0)
        } else {
            1.0
        };
        // 5. Velocity limits.
        let v_max = Vector6::from_fn(|i, _| limits[i].max_velocity);
        let velocity_scale = saturation_scale(&q_dot, &v_max);
        q_dot *= velocity_scale;
        // 6. Position limits (with room to brake).
        let mut clamped = 0;
        if self.config.position_limits == PositionLimitHandling::Clamp {
            (q_dot, clamped) = clamp_at_limits(q, &q_dot, &c_j, &limits, self.config.dt);
            q_dot *= saturation_scale(&q_dot, &v_max);
        }
        let position_scale = position_scale(q, &q_dot, &limits, self.config.dt);
        q_dot *= position_scale;
        Ok(ArmCommand {
            q_dot,
            law,
            secondary,
            null_space_dim: 6 - law.rank,
            condition,
            singularity_scale,
            velocity_scale,
            position_scale,
            clamped,
            camera_twist: c_j * q_dot,
        })
    }

    fn slowdown_scale(&self, q: &JointVec, q_dot: &JointVec, condition: f64) -> f64 {
        let (lo, stop) = (self.config.condition_slowdown, self.config.condition_stop);
        if condition <= lo {
            return 1.0;
        }
        let ahead = condition_number(
            &self
                .chain
                .jacobian_local(&(q + q_dot * self.config.dt), Frame::Camera),
        );
        if ahead.is_nan() || ahead <= condition {
            return 1.0;
        }
        if condition >= stop {
            0.0
        } else {
            1.0 - (condition - lo) / (stop - lo)
        }
    }
}

/// `σ_max/σ_min`; `∞` when `σ_min` is 0 (as `vservo_robot::kinematics::condition_number`).
fn condition_of(s: &Vector6<f64>) -> f64 {
    let (mx, mn) = (s.max(), s.min());
    if mn <= 0.0 { f64::INFINITY } else { mx / mn }
}

/// Stage 4, damped: `q̇ − Σ_{σ_i<ε} (1 − σ_i²/ε²)(v_iᵀq̇) v_i` with `ε = σ_max/κ_lo`, from the
/// SVD of `c_J` with `Vᵀ` (module doc). A NaN singular value leaves the command to the later
/// checks unchanged.
#[must_use]
pub fn damp_singular_directions(
    svd: &nalgebra::SVD<f64, nalgebra::U6, nalgebra::U6>,
    q_dot: &JointVec,
    condition_slowdown: f64,
) -> JointVec {
    let s = &svd.singular_values;
    let Some(v_t) = &svd.v_t else {
        return *q_dot;
    };
    let eps = s.max() / condition_slowdown;
    let mut out = *q_dot;
    for i in 0..6 {
        if s[i] < eps {
            let v = v_t.row(i).transpose();
            let keep = (s[i] / eps).powi(2);
            out -= v * ((1.0 - keep) * v.dot(q_dot));
        }
    }
    out
}

/// The rate joint `i` may move at in the direction of `v` and still stop before its limit:
/// `min(d/Δt, √(2 a_max d))` at distance `d` (∞ for `v = 0`).
fn allowed_rate(q: f64, v: f64, l: &JointLimits, dt: f64) -> f64 {
    let d = if v > 0.0 {
        l.max - q
    } else if v < 0.0 {
        q - l.min
    } else {
        return f64::INFINITY;
    };
    let d = d.max(0.0);
    (d / dt).min((2.0 * l.max_acceleration * d).sqrt())
}

/// Stage 6, clamp: while some joint is driven towards its limit faster than it can brake, the
/// joint with the largest excess `|q̇_j|/allowed_j` is held at its allowed rate and the twist
/// `c_J q̇` is solved again by the free joints, `q̇_F = (c_J P_F)⁺ (c_J q̇ − c_J q̇_C)` (`P_F`
/// keeps the free columns, `q̇_C` the clamped rates): the joint-clamping step of Saturation in
/// the Null Space (Flacco, De Luca & Khatib, ICRA 2012), here for a non-redundant arm, where
/// the clamped joint's share of the twist is lost in the least-squares sense (twists in mixed
/// units, m/s and rad/s, as everywhere in stage 4). Returns the command and the joints
/// clamped.
#[must_use]
pub fn clamp_at_limits(
    q: &JointVec,
    q_dot: &JointVec,
    c_j: &Jacobian,
    limits: &[JointLimits; 6],
    dt: f64,
) -> (JointVec, usize) {
    let twist = c_j * q_dot;
    let mut out = *q_dot;
    let mut fixed = JointVec::zeros();
    let mut free = [true; 6];
    let mut clamped = 0;
    while clamped < 5 {
        let worst = (0..6)
            .filter(|&i| free[i])
            .map(|i| (i, out[i].abs() / allowed_rate(q[i], out[i], &limits[i], dt)))
            .filter(|&(_, r)| r > 1.0)
            .max_by(|a, b| a.1.total_cmp(&b.1));
        let Some((j, _)) = worst else { break };
        fixed[j] = out[j].signum() * allowed_rate(q[j], out[j], &limits[j], dt);
        free[j] = false;
        clamped += 1;
        let mut j_free = *c_j;
        for (i, _) in free.iter().enumerate().filter(|(_, f)| !**f) {
            j_free.column_mut(i).fill(0.0);
        }
        let Ok(pinv) = j_free.pseudo_inverse(1e-9) else {
            break;
        };
        out = fixed + pinv * (twist - c_j * fixed);
        for (i, _) in free.iter().enumerate().filter(|(_, f)| !**f) {
            out[i] = fixed[i];
        }
    }
    (out, clamped)
}

/// Stage 6: the factor that keeps every joint able to stop before its position limit.
#[must_use]
pub fn position_scale(q: &JointVec, q_dot: &JointVec, limits: &[JointLimits; 6], dt: f64) -> f64 {
    (0..6).fold(1.0, |scale: f64, i| {
        let (v, allowed) = (q_dot[i].abs(), allowed_rate(q[i], q_dot[i], &limits[i], dt));
        if v > allowed {
            scale.min(allowed / v)
        } else {
            scale
        }
    })
}

/// A joint-space integrator under the robot's limits: `q̇ ← q̇_prev + s (q̇_cmd − q̇_prev)` with
/// one factor `s` keeping every `|Δq̇_i| ≤ a_max,i Δt`, then `q ← q + q̇ Δt`; the result is checked
/// against the position and velocity limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointIntegrator {
    limits: [JointLimits; 6],
    dt: f64,
}

/// The joint state after one [`JointIntegrator::step`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct JointStep {
    /// Positions (rad).
    pub q: JointVec,
    /// Velocities applied (rad/s).
    pub q_dot: JointVec,
    /// Acceleration factor in [0, 1] (1: the command was reached).
    pub acceleration_scale: f64,
}

impl JointIntegrator {
    /// An integrator with the chain's limits and period `dt` (s, `> 0`).
    pub fn new(chain: &Chain, dt: f64) -> Result<Self> {
        check_positive("dt", dt)?;
        Ok(Self {
            limits: chain.limits(),
            dt,
        })
    }

    /// One period from `(q, q_dot_prev)` towards `q_dot_cmd`. Errors when a joint would leave its
    /// position limits or exceed its velocity limit (the controller's stages prevent both).
    pub fn step(
        &self,
        q: &JointVec,
        q_dot_prev: &JointVec,
        q_dot_cmd: &JointVec,
    ) -> Result<JointStep> {
        let dv = q_dot_cmd - q_dot_prev;
        let a_max = Vector6::from_fn(|i, _| self.limits[i].max_acceleration * self.dt);
        let acceleration_scale = saturation_scale(&dv, &a_max);
        let q_dot = q_dot_prev + dv * acceleration_scale;
        let q_next = q + q_dot * self.dt;
        for i in 0..6 {
            let l = &self.limits[i];
            if !l.contains(q_next[i]) {
                return Err(Error::JointLimitViolated {
                    joint: i + 1,
                    value: q_next[i],
                    min: l.min,
                    max: l.max,
                });
            }
            if q_dot[i].abs() > l.max_velocity * (1.0 + 1e-12) {
                return Err(Error::JointVelocityExceeded {
                    joint: i + 1,
                    value: q_dot[i],
                    max: l.max_velocity,
                });
            }
        }
        Ok(JointStep {
            q: q_next,
            q_dot,
            acceleration_scale,
        })
    }
}

/// `c_J(q)` of `chain` (camera frame, camera origin), re-exported for callers that build their
/// own loop.
#[must_use]
pub fn camera_jacobian(chain: &Chain, q: &JointVec) -> Jacobian {
    chain.jacobian_local(q, Frame::Camera)
}
