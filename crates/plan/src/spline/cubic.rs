//! The cubic end segments of a 3-5-3 joint spline, in local time `τ ∈ [0, t]`.
//!
//! Segment 1 starts at rest, `q(0) = p0, q̇(0) = 0, q̈(0) = 0`, which leaves only the cubic term:
//! `q(τ) = p0 + (p1 − p0)(τ/t1)³`. Reaching `q(t1) = p1` fixes it, so segment 1 hands the quintic
//! the state `(p1, 3(p1 − p0)/t1, 6(p1 − p0)/t1²)`.
//!
//! Segment 3 ends at rest, `q(t3) = p3, q̇(t3) = 0, q̈(t3) = 0`, so `q(τ) = p3 + (p3 − p2)((τ − t3)/t3)³`,
//! and leaving `q(0) = p2` fixes it: the quintic must arrive with
//! `(p2, 3(p3 − p2)/t3, −6(p3 − p2)/t3²)`. In ascending powers of `τ`:
//! `[p2, 3Δ/t3, −3Δ/t3², Δ/t3³]` with `Δ = p3 − p2`.
//!
//! Peaks of any cubic `c0 + c1 τ + c2 τ² + c3 τ³` on `[0, t]`: the acceleration `2c2 + 6c3 τ` is
//! linear, so `|q̈|` peaks at an end; `|q̇|` peaks at an end or where `q̈ = 0`; `q` peaks at an end
//! or where `q̇ = 0` (a quadratic).

use super::SegmentPeaks;
use super::roots::{eval, quadratic_in};
use vservo_robot::math::Real;

/// Coefficients (ascending powers of `τ`, rad) of segment 1 from rest at `p0` to `p1` in `t1` s.
#[must_use]
#[inline]
pub fn first(p0: Real, p1: Real, t1: Real) -> [Real; 4] {
    [p0, 0.0, 0.0, (p1 - p0) / (t1 * t1 * t1)]
}

/// Coefficients (ascending powers of `τ`, rad) of segment 3 from `p2` to rest at `p3` in `t3` s.
#[must_use]
#[inline]
pub fn last(p2: Real, p3: Real, t3: Real) -> [Real; 4] {
    let d = p3 - p2;
    [p2, 3.0 * d / t3, -3.0 * d / (t3 * t3), d / (t3 * t3 * t3)]
}

/// Exact peaks of a cubic on `[0, t]` (module doc).
#[must_use]
pub fn peaks(c: &[Real; 4], t: Real) -> SegmentPeaks {
    let vel = |s: Real| c[1] + s * (2.0 * c[2] + 3.0 * c[3] * s);
    let acc = |s: Real| 2.0 * c[2] + 6.0 * c[3] * s;
    let mut p = SegmentPeaks::at_ends(eval(c, 0.0), eval(c, t));
    p.velocity = vel(0.0).abs().max(vel(t).abs());
    p.acceleration = acc(0.0).abs().max(acc(t).abs());
    if c[3] != 0.0 {
        let s = -c[2] / (3.0 * c[3]);
        if s > 0.0 && s < t {
            p.velocity = p.velocity.max(vel(s).abs());
        }
    }
    for s in quadratic_in([c[1], 2.0 * c[2], 3.0 * c[3]], 0.0, t).as_slice() {
        p.include_position(eval(c, *s));
    }
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn end_states() {
        let (p0, p1, t1) = (0.3, -0.5, 0.7);
        let c = first(p0, p1, t1);
        assert!((eval(&c, t1) - p1).abs() < 1e-15);
        let (p2, p3, t3) = (1.2, -0.4, 1.3);
        let c = last(p2, p3, t3);
        assert_eq!(eval(&c, 0.0), p2);
        assert!((eval(&c, t3) - p3).abs() < 1e-14);
        let v = c[1] + 2.0 * c[2] * t3 + 3.0 * c[3] * t3 * t3;
        let a = 2.0 * c[2] + 6.0 * c[3] * t3;
        assert!(v.abs() < 1e-14 && a.abs() < 1e-14);
    }
}
