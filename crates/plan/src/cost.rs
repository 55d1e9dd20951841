//! The segment-duration problem: waypoints, limits and the cost every solver minimises.
//!
//! All six joints share the durations `t = (t1, t2, t3)`. With exact peaks `V_j(t)`, `A_j(t)` and
//! the position range of joint `j` ([`crate::spline`]), the relative excesses are
//! `e_j(t) = (V_j/v̄_j − 1)⁺ + (A_j/ā_j − 1)⁺ + d_j/(q̄_j − q_j)` where `d_j` is the distance by
//! which the position range leaves `[q_j, q̄_j]` (the last term only for finite position limits).
//! The cost is the total time with a graded (linear, so *exact*) penalty:
//!
//! `J(t) = T (1 + w Σ_j e_j(t))`, `T = t1 + t2 + t3`, default `w = 10`.
//!
//! Why `w > 1` suffices: at the constrained optimum the Lagrange multipliers of the relative
//! constraints sum to at most `T` (shrinking all durations by `1 − ε` saves `εT` and raises a
//! velocity excess by `ε`, an acceleration excess by `2ε`), so a penalty weight `wT` above every
//! multiplier makes the penalised minimum equal the constrained one (exact penalty), while every
//! infeasible candidate keeps a finite, graded cost for the swarm to descend. The argument holds
//! for velocity and acceleration, which time scaling repairs; it does not for position limits
//! (the quintic's overshoot depends on the duration ratios only), so their term is weighted far
//! more steeply, and the PSO result is repaired towards the equal split if it still overshoots
//! ([`crate::plan::optimise_pso`]).
//!
//! # Time scaling
//!
//! Durations `k t` have peaks `V/k`, `A/k²` and the same path, so for a fixed shape `t` the
//! shortest feasible scale is closed form:
//! `k*(t) = max_j max(V_j(t)/v̄_j, √(A_j(t)/ā_j))`, feasible iff the path stays within the
//! position limits ([`Problem::scale_to_limits`]).

use crate::error::{Error, Result, check_finite};
use crate::spline::{Durations, JointSpline, Spline353, check_durations, quintic};
use serde::{Deserialize, Serialize};
use vservo_robot::math::{JointVec, Real};
use vservo_robot::{DOF, JointLimits};

/// Default penalty weight `w` of [`Problem::cost`] (dimensionless, must exceed 1).
pub const DEFAULT_PENALTY_WEIGHT: Real = 10.0;

/// Weight of the relative position excess in [`Problem::cost`] (dimensionless): 1 mrad of
/// overshoot on a 2π range costs about 16% of the total time.
pub const POSITION_PENALTY_WEIGHT: Real = 1000.0;

/// Slack (rad) allowed on position limits when judging feasibility.
pub const POSITION_TOLERANCE: Real = 1e-9;

/// Checks velocity and acceleration limits are positive and finite, position limits an interval.
pub fn validate_limits(limits: &[JointLimits; DOF]) -> Result<()> {
    for (i, l) in limits.iter().enumerate() {
        let joint = i + 1;
        for (what, value) in [
            ("velocity", l.max_velocity),
            ("acceleration", l.max_acceleration),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(Error::InvalidLimit { joint, what, value });
            }
        }
        if l.min.is_nan() || l.max.is_nan() || l.min >= l.max {
            return Err(Error::InvalidPositionLimits {
                joint,
                min: l.min,
                max: l.max,
            });
        }
    }
    Ok(())
}

/// Limits with velocity scaled by `speed_scale` and acceleration by `speed_scale²`, so every
/// time-optimal duration scales by exactly `1/speed_scale`; positions unchanged.
#[must_use]
pub fn scale_limits(limits: &[JointLimits; DOF], speed_scale: Real) -> [JointLimits; DOF] {
    limits.map(|l| JointLimits {
        max_velocity: l.max_velocity * speed_scale,
        max_acceleration: l.max_acceleration * speed_scale * speed_scale,
        ..l
    })
}

/// What one candidate timing does to the limits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Total time `T` (s).
    pub total: Real,
    /// `Σ_j e_j(t)` (module doc), 0 when every limit holds.
    pub excess: Real,
    /// `max_j V_j/v̄_j`.
    pub velocity_usage: Real,
    /// `max_j A_j/ā_j`.
    pub acceleration_usage: Real,
    /// Largest distance (rad) by which a joint leaves its position limits.
    pub position_excess: Real,
    /// `Σ_j d_j/(q̄_j − q_j)`: the position part of the excess, kept apart because time scaling
    /// cannot repair it.
    pub position_relative: Real,
}

/// One segment-duration problem: four joint-space waypoints and the joint limits.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    knots: [[Real; 4]; DOF],
    limits: [JointLimits; DOF],
    inv_velocity: [Real; DOF],
    inv_acceleration: [Real; DOF],
    inv_range: [Real; DOF],
    check_positions: bool,
}

impl Problem {
    /// The problem for `waypoints` (start, via 1, via 2, end; rad) under `limits`; waypoints must
    /// be finite and within the position limits.
    pub fn try_new(waypoints: &[JointVec; 4], limits: &[JointLimits; DOF]) -> Result<Self> {
        validate_limits(limits)?;
        for (w, q) in waypoints.iter().enumerate() {
            check_finite("waypoint joint", q.as_slice())?;
            for j in 0..DOF {
                if !limits[j].contains(q[j]) {
                    return Err(Error::WaypointOutOfLimits {
                        waypoint: w,
                        joint: j + 1,
                        value: q[j],
                        min: limits[j].min,
                        max: limits[j].max,
                    });
                }
            }
        }
        Ok(Self {
            knots: std::array::from_fn(|j| std::array::from_fn(|w| waypoints[w][j])),
            limits: *limits,
            inv_velocity: limits.map(|l| 1.0 / l.max_velocity),
            inv_acceleration: limits.map(|l| 1.0 / l.max_acceleration),
            inv_range: limits.map(|l| {
                let r = l.max - l.min;
                if r.is_finite() { 1.0 / r } else { 0.0 }
            }),
            check_positions: limits
                .iter()
                .any(|l| l.min.is_finite() || l.max.is_finite()),
        })
    }

    /// The waypoints (rad).
    #[must_use]
    pub fn waypoints(&self) -> [JointVec; 4] {
        std::array::from_fn(|w| JointVec::from_fn(|j, _| self.knots[j][w]))
    }

    /// The limits.
    #[must_use]
    pub fn limits(&self) -> &[JointLimits; DOF] {
        &self.limits
    }

    /// The spline for durations `t` (assumed valid).
    #[must_use]
    pub fn spline(&self, t: Durations) -> Spline353 {
        Spline353::new(&self.waypoints(), t)
    }

    /// The exact limit usage of durations `t` (assumed valid; see [`Problem::try_evaluate`]):
    /// one candidate evaluation, six joints, exact peaks, no allocation.
    #[must_use]
    #[inline]
    pub fn evaluate(&self, t: &Durations) -> Evaluation {
        let mut e = Evaluation {
            total: t[0] + t[1] + t[2],
            excess: 0.0,
            velocity_usage: 0.0,
            acceleration_usage: 0.0,
            position_excess: 0.0,
            position_relative: 0.0,
        };
        for j in 0..DOF {
            let s = JointSpline::new(self.knots[j], *t);
            let (v, a) = s.velocity_acceleration_peaks();
            if self.check_positions {
                // The cubics are monotone between knots that lie within the limits, so only the
                // quintic can leave them; its Bernstein hull rules that out cheaply.
                let l = &self.limits[j];
                let (lo, hi) = quintic::bernstein_bounds(&s.middle, t[1]);
                if lo < l.min || hi > l.max {
                    let p = quintic::peaks(&s.middle, t[1]);
                    let d = (l.min - p.min_position)
                        .max(p.max_position - l.max)
                        .max(0.0);
                    e.position_excess = e.position_excess.max(d);
                    e.position_relative += d * self.inv_range[j];
                }
            }
            let (vu, au) = (v * self.inv_velocity[j], a * self.inv_acceleration[j]);
            e.velocity_usage = e.velocity_usage.max(vu);
            e.acceleration_usage = e.acceleration_usage.max(au);
            e.excess += (vu - 1.0).max(0.0) + (au - 1.0).max(0.0);
        }
        e
    }

    /// [`Problem::evaluate`] after checking the durations.
    pub fn try_evaluate(&self, t: &Durations) -> Result<Evaluation> {
        check_durations(t)?;
        Ok(self.evaluate(t))
    }

    /// The penalised cost `J(t) = T (1 + w Σ e_j + W_pos Σ p_j)` (module doc); `+∞` for invalid
    /// durations. Velocity and acceleration excesses `e_j` can be removed afterwards by time
    /// scaling, so the weight `w > 1` makes their penalty exact; a position excess `p_j` cannot
    /// (the path shape does not change with scale), so it gets the much steeper
    /// [`POSITION_PENALTY_WEIGHT`] and the swarm stays on position-feasible shapes.
    #[must_use]
    #[inline]
    pub fn cost(&self, t: &Durations, weight: Real) -> Real {
        if !t.iter().all(|x| x.is_finite() && *x > 0.0) {
            return Real::INFINITY;
        }
        let e = self.evaluate(t);
        e.total * (1.0 + weight * e.excess + POSITION_PENALTY_WEIGHT * e.position_relative)
    }

    /// The shortest feasible durations of the same shape as `t` (module doc), or `None` when the
    /// path of that shape leaves the position limits.
    #[must_use]
    pub fn scale_to_limits(&self, t: &Durations) -> Option<Durations> {
        if !t.iter().all(|x| x.is_finite() && *x > 0.0) {
            return None;
        }
        let e = self.evaluate(t);
        if e.position_excess > POSITION_TOLERANCE {
            return None;
        }
        let k = e.velocity_usage.max(e.acceleration_usage.sqrt());
        if !(k.is_finite() && k > 0.0) {
            return None;
        }
        Some(t.map(|x| x * k))
    }

    /// The "before" timing: the shortest equal split `t1 = t2 = t3` that meets every limit, or
    /// `None` when the equal-split path leaves the position limits.
    #[must_use]
    pub fn equal_split(&self) -> Option<Durations> {
        self.scale_to_limits(&[1.0; 3])
    }

    /// Whether durations `t` meet every limit, with relative slack `tol`.
    #[must_use]
    pub fn is_feasible(&self, t: &Durations, tol: Real) -> bool {
        let e = self.evaluate(t);
        e.velocity_usage <= 1.0 + tol
            && e.acceleration_usage <= 1.0 + tol
            && e.position_excess <= POSITION_TOLERANCE
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use vservo_robot::Chain;

    pub(crate) fn case() -> ([JointVec; 4], [JointLimits; DOF]) {
        let w = [
            JointVec::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
            JointVec::new(0.6, -0.3, 0.4, 1.0, -0.5, 0.8),
            JointVec::new(1.2, 0.2, 0.1, -0.4, 0.6, 2.0),
            JointVec::new(0.9, 0.5, -0.2, 0.3, 1.0, 1.0),
        ];
        let c = Chain::er20_1780(0.104).unwrap();
        (w, c.limits())
    }

    #[test]
    fn equal_split_touches_a_limit() {
        let (w, l) = case();
        let p = Problem::try_new(&w, &l).unwrap();
        let t = p.equal_split().unwrap();
        assert!((t[0] - t[1]).abs() < 1e-15 && (t[1] - t[2]).abs() < 1e-15);
        let e = p.evaluate(&t);
        let top = e.velocity_usage.max(e.acceleration_usage);
        assert!((top - 1.0).abs() < 1e-12, "{e:?}");
        assert!((p.cost(&t, 10.0) - e.total).abs() < 1e-12 * e.total);
        assert!(p.cost(&t.map(|x| 0.9 * x), 10.0) > e.total);
        assert_eq!(p.cost(&[1.0, 0.0, 1.0], 10.0), Real::INFINITY);
    }

    #[test]
    fn fast_evaluation_agrees_with_full_peaks() {
        let (w, mut l) = case();
        // Tight position limits so that the quintic's overshoot matters.
        for j in 0..DOF {
            let lo = (0..4).map(|k| w[k][j]).fold(Real::INFINITY, Real::min);
            let hi = (0..4).map(|k| w[k][j]).fold(Real::NEG_INFINITY, Real::max);
            l[j].min = lo - 0.01;
            l[j].max = hi + 0.01;
        }
        let p = Problem::try_new(&w, &l).unwrap();
        let mut overshoots = 0;
        for k in 0..200 {
            let a = 0.05 + (k as Real * 0.618_033_988_75).fract();
            let b = 0.05 + (k as Real * 0.414_213_562_37).fract();
            let t = [a, b, 0.7];
            let e = p.evaluate(&t);
            let u = p.spline(t).limit_usage(&l);
            let vmax = u.velocity.iter().copied().fold(0.0, Real::max);
            let amax = u.acceleration.iter().copied().fold(0.0, Real::max);
            let dmax = u.position_excess.iter().copied().fold(0.0, Real::max);
            assert!((e.velocity_usage - vmax).abs() < 1e-12 * vmax);
            assert!((e.acceleration_usage - amax).abs() < 1e-12 * amax);
            assert!((e.position_excess - dmax).abs() < 1e-12, "{e:?} vs {dmax}");
            overshoots += usize::from(dmax > 0.0);
        }
        assert!(
            overshoots > 10,
            "the case exercises the position check ({overshoots})"
        );
    }

    #[test]
    fn bad_limits_and_waypoints_are_typed_errors() {
        let (w, mut l) = case();
        l[2].max_velocity = 0.0;
        assert!(matches!(
            Problem::try_new(&w, &l),
            Err(Error::InvalidLimit {
                joint: 3,
                what: "velocity",
                ..
            })
        ));
        let (w, mut l) = case();
        l[4].max_acceleration = Real::NAN;
        assert!(matches!(
            Problem::try_new(&w, &l),
            Err(Error::InvalidLimit {
                joint: 5,
                what: "acceleration",
                ..
            })
        ));
        let (mut w, l) = case();
        w[2][1] = Real::NAN;
        assert!(matches!(
            Problem::try_new(&w, &l),
            Err(Error::NonFinite { .. })
        ));
        let (mut w, l) = case();
        w[3][1] = 3.0;
        assert!(matches!(
            Problem::try_new(&w, &l),
            Err(Error::WaypointOutOfLimits {
                waypoint: 3,
                joint: 2,
                ..
            })
        ));
        let (w, l) = case();
        let p = Problem::try_new(&w, &l).unwrap();
        assert!(p.try_evaluate(&[1.0, -1.0, 1.0]).is_err());
    }
}
