//! The 3-5-3 joint spline: a cubic, a quintic and a cubic through four knots, per joint.
//!
//! For joint `j` with knots `p0, p1, p2, p3` (start, via 1, via 2, end; rad) and segment
//! durations `t1, t2, t3` (s), each segment is a polynomial in its local time `τ ∈ [0, t_k]`
//! (Hao et al., *Electronics* 2024, 13, 3487, §3.3.1, after their ref. [45]):
//!
//! `l1(τ) = a0 + a1τ + a2τ² + a3τ³`, `l2(τ) = b0 + … + b5τ⁵`, `l3(τ) = c0 + c1τ + c2τ² + c3τ³`.
//!
//! The 14 coefficients satisfy 14 conditions: the positions at the four knots (six equations:
//! each via ends one segment and starts the next), rest at both ends (`l̇1(0) = l̈1(0) = 0`,
//! `l̇3(t3) = l̈3(t3) = 0`) and continuity of velocity and acceleration at both vias.
//!
//! # Closed form
//!
//! The system decouples. Segment 1 has four unknowns and four conditions of its own
//! (`l1(0) = p0, l̇1(0) = 0, l̈1(0) = 0, l1(t1) = p1`), so `a = [p0, 0, 0, (p1 − p0)/t1³]`; the
//! same holds for segment 3 from its end, `l3(τ) = p3 + (p3 − p2)((τ − t3)/t3)³`
//! ([`cubic`]). The four continuity conditions then prescribe the quintic's state at both of
//! its ends, `(p1, 3Δ1/t1, 6Δ1/t1²)` and `(p2, 3Δ3/t3, −6Δ3/t3²)` with `Δ1 = p1 − p0`,
//! `Δ3 = p3 − p2`, and together with `l2(0) = p1, l2(t2) = p2` these are the six conditions of a
//! quintic Hermite interpolant, solved by explicit formulas in [`quintic`]. No 14 × 14 solve is
//! needed; the tests check the closed form against one (nalgebra LU) to 1e-9.
//!
//! Consequences worth knowing: the velocity at via 1 is three times the mean speed of segment 1
//! (`3Δ1/t1`), and the jerk jumps at the vias (`6a3` against `6b3` at via 1,
//! `l2‴(t2)` against `6c3` at via 2, see [`JointSpline::jerk_jumps`]).
//!
//! # Exact peaks
//!
//! [`JointSpline::peaks`] gives the peaks of `|q̇|` and `|q̈|` and the position range over the whole
//! trajectory from the knots and the real roots of the derivative polynomials inside each segment
//! ([`roots`]), not from samples.
//!
//! # Time scaling
//!
//! Scaling all durations by `k` keeps the path and scales `q̇` by `1/k`, `q̈` by `1/k²` (the
//! position range does not change): the basis of [`crate::ratio`].

pub mod cubic;
pub mod quintic;
pub mod roots;

use crate::error::{Error, Result, check_finite};
use serde::{Deserialize, Serialize};
use vservo_robot::math::{JointVec, Real};
use vservo_robot::{DOF, JointLimits};

/// Segment durations `[t1, t2, t3]` (s), each positive and finite.
pub type Durations = [Real; 3];

/// Checks durations are positive and finite.
pub fn check_durations(t: &Durations) -> Result<()> {
    for (k, &v) in t.iter().enumerate() {
        if !(v.is_finite() && v > 0.0) {
            return Err(Error::InvalidDuration {
                segment: k + 1,
                value: v,
            });
        }
    }
    Ok(())
}

/// Exact extremes of one joint over a segment or a whole trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Peaks {
    /// Peak `|q̇|` (rad/s).
    pub velocity: Real,
    /// Peak `|q̈|` (rad/s²).
    pub acceleration: Real,
    /// Lowest position reached (rad).
    pub min_position: Real,
    /// Highest position reached (rad).
    pub max_position: Real,
}

/// The peaks of one segment (same quantities as [`Peaks`]).
pub type SegmentPeaks = Peaks;

impl Peaks {
    fn at_ends(q0: Real, q1: Real) -> Self {
        Self {
            velocity: 0.0,
            acceleration: 0.0,
            min_position: q0.min(q1),
            max_position: q0.max(q1),
        }
    }
    fn include_position(&mut self, q: Real) {
        self.min_position = self.min_position.min(q);
        self.max_position = self.max_position.max(q);
    }
    fn merge(self, o: Self) -> Self {
        Self {
            velocity: self.velocity.max(o.velocity),
            acceleration: self.acceleration.max(o.acceleration),
            min_position: self.min_position.min(o.min_position),
            max_position: self.max_position.max(o.max_position),
        }
    }
}

/// One joint's 3-5-3 spline: 14 coefficients in the segments' local times (module doc).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct JointSpline {
    /// Segment 1 coefficients `a0..a3`, ascending powers of `τ ∈ [0, t1]`.
    pub first: [Real; 4],
    /// Segment 2 coefficients `b0..b5`, ascending powers of `τ ∈ [0, t2]`.
    pub middle: [Real; 6],
    /// Segment 3 coefficients `c0..c3`, ascending powers of `τ ∈ [0, t3]`.
    pub last: [Real; 4],
    /// Segment durations (s).
    pub durations: Durations,
}

impl JointSpline {
    /// The spline through knots `p` (rad) with durations `t` (s), in closed form. Inputs are
    /// taken as valid (finite, `t > 0`; see [`JointSpline::try_new`]): invalid ones give
    /// non-finite coefficients, never a panic.
    #[must_use]
    #[inline]
    pub fn new(p: [Real; 4], t: Durations) -> Self {
        let d1 = p[1] - p[0];
        let d3 = p[3] - p[2];
        let start = [p[1], 3.0 * d1 / t[0], 6.0 * d1 / (t[0] * t[0])];
        let end = [p[2], 3.0 * d3 / t[2], -6.0 * d3 / (t[2] * t[2])];
        Self {
            first: cubic::first(p[0], p[1], t[0]),
            middle: quintic::hermite(start, end, t[1]),
            last: cubic::last(p[2], p[3], t[2]),
            durations: t,
        }
    }

    /// Like [`JointSpline::new`], after checking the knots are finite and the durations valid.
    pub fn try_new(p: [Real; 4], t: Durations) -> Result<Self> {
        check_finite("knot", &p)?;
        check_durations(&t)?;
        Ok(Self::new(p, t))
    }

    /// The 14 coefficients `[a0..a3, b0..b5, c0..c3]`.
    #[must_use]
    pub fn coefficients(&self) -> [Real; 14] {
        let mut out = [0.0; 14];
        out[..4].copy_from_slice(&self.first);
        out[4..10].copy_from_slice(&self.middle);
        out[10..].copy_from_slice(&self.last);
        out
    }

    /// Total duration `t1 + t2 + t3` (s).
    #[must_use]
    pub fn duration(&self) -> Real {
        self.durations.iter().sum()
    }

    /// `(q, q̇, q̈)` at time `t` (s) from the start, clamped to `[0, duration]`.
    #[must_use]
    pub fn state_at(&self, t: Real) -> [Real; 3] {
        let [t1, t2, t3] = self.durations;
        if t < t1 {
            state4(&self.first, t.max(0.0))
        } else if t < t1 + t2 {
            state6(&self.middle, t - t1)
        } else {
            state4(&self.last, (t - t1 - t2).min(t3))
        }
    }

    /// Exact peaks of `|q̇|`, `|q̈|` over the whole trajectory (hot path, no position range):
    /// the cubics peak at the vias, `3|Δ|/t` and `6|Δ|/t²`; the quintic by [`quintic`].
    #[must_use]
    #[inline]
    pub fn velocity_acceleration_peaks(&self) -> (Real, Real) {
        let [t1, t2, t3] = self.durations;
        let d1 = self.first[3] * t1 * t1 * t1;
        let d3 = self.last[3] * t3 * t3 * t3;
        let (vm, am) = quintic::velocity_acceleration_peaks(&self.middle, t2);
        let v = (3.0 * d1.abs() / t1).max(3.0 * d3.abs() / t3).max(vm);
        let a = (6.0 * d1.abs() / (t1 * t1))
            .max(6.0 * d3.abs() / (t3 * t3))
            .max(am);
        (v, a)
    }

    /// Exact peaks and position range over the whole trajectory (module doc).
    #[must_use]
    pub fn peaks(&self) -> Peaks {
        let [t1, t2, t3] = self.durations;
        cubic::peaks(&self.first, t1)
            .merge(quintic::peaks(&self.middle, t2))
            .merge(cubic::peaks(&self.last, t3))
    }

    /// The jerk jumps `q⃛(t⁺) − q⃛(t⁻)` at via 1 and via 2 (rad/s³).
    #[must_use]
    pub fn jerk_jumps(&self) -> [Real; 2] {
        let b = &self.middle;
        let t2 = self.durations[1];
        let j2_start = 6.0 * b[3];
        let j2_end = 6.0 * b[3] + 24.0 * b[4] * t2 + 60.0 * b[5] * t2 * t2;
        [j2_start - 6.0 * self.first[3], 6.0 * self.last[3] - j2_end]
    }
}

#[inline]
fn state4(c: &[Real; 4], s: Real) -> [Real; 3] {
    [
        roots::eval(c, s),
        c[1] + s * (2.0 * c[2] + 3.0 * c[3] * s),
        2.0 * c[2] + 6.0 * c[3] * s,
    ]
}

#[inline]
fn state6(c: &[Real; 6], s: Real) -> [Real; 3] {
    [
        roots::eval(c, s),
        roots::eval(&[c[1], 2.0 * c[2], 3.0 * c[3], 4.0 * c[4], 5.0 * c[5]], s),
        roots::eval(&[2.0 * c[2], 6.0 * c[3], 12.0 * c[4], 20.0 * c[5]], s),
    ]
}

/// How much of each limit a trajectory uses: peak over limit per joint (≤ 1 is within), and
/// how far the position range leaves the position limits (rad, 0 when inside).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LimitUsage {
    /// Peak `|q̇|` over `max_velocity`, per joint.
    pub velocity: [Real; DOF],
    /// Peak `|q̈|` over `max_acceleration`, per joint.
    pub acceleration: [Real; DOF],
    /// Distance (rad) by which the position range leaves `[min, max]`, per joint.
    pub position_excess: [Real; DOF],
}

impl LimitUsage {
    /// Whether every limit holds, with a relative slack `tol` on velocity and acceleration
    /// (e.g. `1e-9`) and an absolute slack `tol` (rad) on positions.
    #[must_use]
    pub fn is_within(&self, tol: Real) -> bool {
        (0..DOF).all(|j| {
            self.velocity[j] <= 1.0 + tol
                && self.acceleration[j] <= 1.0 + tol
                && self.position_excess[j] <= tol
        })
    }
}

/// The six joint splines of one arm motion through four joint-space waypoints.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Spline353 {
    joints: [JointSpline; DOF],
}

impl Spline353 {
    /// The spline through `waypoints` (start, via 1, via 2, end; rad) with `durations` (s),
    /// inputs taken as valid (see [`Spline353::try_new`]).
    #[must_use]
    #[inline]
    pub fn new(waypoints: &[JointVec; 4], durations: Durations) -> Self {
        Self {
            joints: std::array::from_fn(|j| {
                JointSpline::new(
                    [
                        waypoints[0][j],
                        waypoints[1][j],
                        waypoints[2][j],
                        waypoints[3][j],
                    ],
                    durations,
                )
            }),
        }
    }

    /// Like [`Spline353::new`], after checking waypoints and durations.
    pub fn try_new(waypoints: &[JointVec; 4], durations: Durations) -> Result<Self> {
        for w in waypoints {
            check_finite("waypoint joint", w.as_slice())?;
        }
        check_durations(&durations)?;
        Ok(Self::new(waypoints, durations))
    }

    /// The per-joint splines.
    #[must_use]
    pub fn joints(&self) -> &[JointSpline; DOF] {
        &self.joints
    }

    /// The segment durations (s).
    #[must_use]
    pub fn durations(&self) -> Durations {
        self.joints[0].durations
    }

    /// Total duration (s).
    #[must_use]
    pub fn duration(&self) -> Real {
        self.joints[0].duration()
    }

    /// Times of the four knots from the start (s): `[0, t1, t1 + t2, t1 + t2 + t3]`.
    #[must_use]
    pub fn knot_times(&self) -> [Real; 4] {
        let [t1, t2, t3] = self.durations();
        [0.0, t1, t1 + t2, t1 + t2 + t3]
    }

    /// `(q, q̇, q̈)` of all joints at time `t` (s), clamped to `[0, duration]`.
    #[must_use]
    pub fn state_at(&self, t: Real) -> (JointVec, JointVec, JointVec) {
        let mut out = (JointVec::zeros(), JointVec::zeros(), JointVec::zeros());
        for (j, s) in self.joints.iter().enumerate() {
            let [q, v, a] = s.state_at(t);
            out.0[j] = q;
            out.1[j] = v;
            out.2[j] = a;
        }
        out
    }

    /// Exact peaks per joint.
    #[must_use]
    pub fn peaks(&self) -> [Peaks; DOF] {
        std::array::from_fn(|j| self.joints[j].peaks())
    }

    /// Jerk jumps at via 1 and via 2 per joint (rad/s³).
    #[must_use]
    pub fn jerk_jumps(&self) -> [[Real; 2]; DOF] {
        std::array::from_fn(|j| self.joints[j].jerk_jumps())
    }

    /// How much of each limit the trajectory uses, from the exact peaks.
    #[must_use]
    pub fn limit_usage(&self, limits: &[JointLimits; DOF]) -> LimitUsage {
        let p = self.peaks();
        LimitUsage {
            velocity: std::array::from_fn(|j| p[j].velocity / limits[j].max_velocity),
            acceleration: std::array::from_fn(|j| p[j].acceleration / limits[j].max_acceleration),
            position_excess: std::array::from_fn(|j| {
                (limits[j].min - p[j].min_position)
                    .max(p[j].max_position - limits[j].max)
                    .max(0.0)
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The general 14 × 14 system of the module doc, rows in the order listed there.
    fn solve_general(p: [Real; 4], t: Durations) -> [Real; 14] {
        let mut m = DMatrix::<Real>::zeros(14, 14);
        let mut rhs = DVector::<Real>::zeros(14);
        // Row helpers: derivative `d` of the monomial basis of a segment at time `s`.
        let basis = |order: usize, d: usize, s: Real| -> Vec<Real> {
            (0..=order)
                .map(|k| {
                    if k < d {
                        0.0
                    } else {
                        let f: Real = ((k - d + 1)..=k).map(|x| x as Real).product();
                        f * s.powi((k - d) as i32)
                    }
                })
                .collect()
        };
        let offs = [0usize, 4, 10];
        let orders = [3usize, 5, 3];
        let mut row = 0;
        let put = |m: &mut DMatrix<Real>, seg: usize, d: usize, s: Real, sign: Real, row: usize| {
            for (k, v) in basis(orders[seg], d, s).into_iter().enumerate() {
                m[(row, offs[seg] + k)] += sign * v;
            }
        };
        // Positions at the knots (6).
        for (seg, s, val) in [
            (0, 0.0, p[0]),
            (0, t[0], p[1]),
            (1, 0.0, p[1]),
            (1, t[1], p[2]),
            (2, 0.0, p[2]),
            (2, t[2], p[3]),
        ] {
            put(&mut m, seg, 0, s, 1.0, row);
            rhs[row] = val;
            row += 1;
        }
        // Rest at both ends (4).
        for (seg, s) in [(0, 0.0), (2, t[2])] {
            for d in 1..=2 {
                put(&mut m, seg, d, s, 1.0, row);
                row += 1;
            }
        }
        // Continuity at the vias (4).
        for (a, sa, b) in [(0, t[0], 1), (1, t[1], 2)] {
            for d in 1..=2 {
                put(&mut m, a, d, sa, 1.0, row);
                put(&mut m, b, d, 0.0, -1.0, row);
                row += 1;
            }
        }
        assert_eq!(row, 14);
        let x = m.lu().solve(&rhs).unwrap();
        std::array::from_fn(|i| x[i])
    }

    fn random_case(rng: &mut ChaCha8Rng) -> ([Real; 4], Durations) {
        let p = std::array::from_fn(|_| rng.random_range(-3.0..3.0));
        let t = std::array::from_fn(|_| rng.random_range(0.2..3.0));
        (p, t)
    }

    #[test]
    fn closed_form_equals_general_14x14_solve() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..200 {
            let (p, t) = random_case(&mut rng);
            let closed = JointSpline::new(p, t).coefficients();
            let general = solve_general(p, t);
            for (k, (a, b)) in closed.iter().zip(general).enumerate() {
                assert!(
                    (a - b).abs() <= 1e-9 * (1.0 + b.abs()),
                    "coefficient {k}: {a} vs {b} for p = {p:?}, t = {t:?}"
                );
            }
        }
    }

    #[test]
    fn continuity_and_rest() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        for _ in 0..200 {
            let (p, t) = random_case(&mut rng);
            let s = JointSpline::new(p, t);
            let e1 = state4(&s.first, t[0]);
            let b0 = state6(&s.middle, 0.0);
            let e2 = state6(&s.middle, t[1]);
            let c0 = state4(&s.last, 0.0);
            let end = state4(&s.last, t[2]);
            let start = state4(&s.first, 0.0);
            for k in 0..3 {
                assert!((e1[k] - b0[k]).abs() < 1e-9, "via 1, derivative {k}");
                assert!((e2[k] - c0[k]).abs() < 1e-9, "via 2, derivative {k}");
            }
            assert!((e1[0] - p[1]).abs() < 1e-9 && (e2[0] - p[2]).abs() < 1e-9);
            assert!((start[0] - p[0]).abs() < 1e-12 && (end[0] - p[3]).abs() < 1e-9);
            assert!(start[1].abs() < 1e-12 && start[2].abs() < 1e-12);
            assert!(end[1].abs() < 1e-9 && end[2].abs() < 1e-9);
        }
    }

    #[test]
    fn peaks_match_dense_sampling_never_below() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for _ in 0..300 {
            let (p, t) = random_case(&mut rng);
            let s = JointSpline::new(p, t);
            let exact = s.peaks();
            let (v_fast, a_fast) = s.velocity_acceleration_peaks();
            assert!((v_fast - exact.velocity).abs() <= 1e-12 * (1.0 + exact.velocity));
            assert!((a_fast - exact.acceleration).abs() <= 1e-12 * (1.0 + exact.acceleration));
            // Dense grid with the knots included.
            let total = s.duration();
            let n = 20_000;
            let mut dense = Peaks::at_ends(p[0], p[3]);
            let knots = [0.0, t[0], t[0] + t[1], total];
            let times = (0..=n)
                .map(|i| total * i as Real / n as Real)
                .chain(knots.iter().copied());
            for tt in times {
                let [q, v, a] = s.state_at(tt);
                dense.velocity = dense.velocity.max(v.abs());
                dense.acceleration = dense.acceleration.max(a.abs());
                dense.include_position(q);
            }
            // Also the left limits at the vias (state_at picks the right segment there).
            let [_, v, a] = state4(&s.first, t[0]);
            dense.velocity = dense.velocity.max(v.abs());
            dense.acceleration = dense.acceleration.max(a.abs());
            let h = total / n as Real;
            // Sampling error bound: a smooth extremum is missed by at most ½ f'' (h/2)².
            let tol = |scale: Real| 1e-9 * (1.0 + scale) + scale * 1e-3 + 1e3 * h * h;
            assert!(exact.velocity >= dense.velocity - 1e-12 * (1.0 + dense.velocity));
            assert!(exact.acceleration >= dense.acceleration - 1e-12 * (1.0 + dense.acceleration));
            assert!(exact.min_position <= dense.min_position + 1e-12);
            assert!(exact.max_position >= dense.max_position - 1e-12);
            assert!(
                exact.velocity - dense.velocity <= tol(exact.velocity),
                "{exact:?} vs {dense:?}"
            );
            assert!(exact.acceleration - dense.acceleration <= tol(exact.acceleration));
            assert!(dense.min_position - exact.min_position <= tol(1.0));
            assert!(exact.max_position - dense.max_position <= tol(1.0));
        }
    }

    #[test]
    fn time_scaling_law() {
        let (p, t) = ([0.1, 1.0, -0.5, 0.4], [0.8, 1.1, 0.6]);
        let s1 = JointSpline::new(p, t).peaks();
        let k = 2.5;
        let s2 = JointSpline::new(p, t.map(|x| k * x)).peaks();
        assert!((s2.velocity * k - s1.velocity).abs() < 1e-12);
        assert!((s2.acceleration * k * k - s1.acceleration).abs() < 1e-12);
        assert!((s2.max_position - s1.max_position).abs() < 1e-12);
    }

    #[test]
    fn jerk_jumps_match_finite_differences() {
        let (p, t) = ([0.1, 1.0, -0.5, 0.4], [0.8, 1.1, 0.6]);
        let s = JointSpline::new(p, t);
        let jumps = s.jerk_jumps();
        let jerk = |tt: Real| {
            let h = 1e-4;
            (s.state_at(tt + h)[2] - s.state_at(tt - h)[2]) / (2.0 * h)
        };
        let eps = 1e-3;
        let j1 = jerk(t[0] + eps) - jerk(t[0] - eps);
        let j2 = jerk(t[0] + t[1] + eps) - jerk(t[0] + t[1] - eps);
        assert!(
            (j1 - jumps[0]).abs() < 0.05 * (1.0 + jumps[0].abs()),
            "{j1} vs {jumps:?}"
        );
        assert!(
            (j2 - jumps[1]).abs() < 0.05 * (1.0 + jumps[1].abs()),
            "{j2} vs {jumps:?}"
        );
    }

    #[test]
    fn bad_inputs_are_typed_errors() {
        assert!(matches!(
            JointSpline::try_new([0.0, 1.0, 2.0, 3.0], [1.0, 0.0, 1.0]),
            Err(Error::InvalidDuration { segment: 2, .. })
        ));
        assert!(matches!(
            JointSpline::try_new([0.0, Real::NAN, 2.0, 3.0], [1.0, 1.0, 1.0]),
            Err(Error::NonFinite { index: 2, .. })
        ));
        assert!(matches!(
            JointSpline::try_new([0.0, 1.0, 2.0, 3.0], [1.0, 1.0, -2.0]),
            Err(Error::InvalidDuration { segment: 3, .. })
        ));
        let w = [JointVec::zeros(); 4];
        assert!(Spline353::try_new(&w, [1.0, Real::INFINITY, 1.0]).is_err());
    }
}
