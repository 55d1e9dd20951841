//! The quintic middle segment of a 3-5-3 joint spline, in local time `τ ∈ [0, T]`.
//!
//! Given the two end states `(q0, v0, a0)` at `τ = 0` and `(q1, v1, a1)` at `τ = T` (handed over
//! by the cubics, see [`super::cubic`]), the quintic `q(τ) = Σ_{k=0..5} c_k τ^k` is the unique
//! solution of the 6 × 6 Hermite system. The first three coefficients are the start state,
//! `c0 = q0, c1 = v0, c2 = a0/2`; with `h = q1 − q0` the remaining 3 × 3 system
//! `[T³ T⁴ T⁵; 3T² 4T³ 5T⁴; 6T 12T² 20T³] [c3 c4 c5]ᵀ = [h − v0T − a0T²/2; v1 − v0 − a0T; a1 − a0]`
//! solves in closed form to
//!
//! - `c3 = (20h − (8v1 + 12v0)T − (3a0 − a1)T²) / (2T³)`
//! - `c4 = (−30h + (14v1 + 16v0)T + (3a0 − 2a1)T²) / (2T⁴)`
//! - `c5 = (12h − 6(v1 + v0)T + (a1 − a0)T²) / (2T⁵)`
//!
//! Exact peaks on `[0, T]`: the jerk `6c3 + 24c4τ + 60c5τ²` is a quadratic, so `|q̈|` peaks at an
//! end or at one of its (closed-form) roots; `|q̇|` peaks at an end or at a sign-changing root of
//! the cubic `q̈`, bracketed between the jerk roots; `q` peaks at an end or at a sign-changing
//! root of the quartic `q̇`, bracketed between the roots of `q̈` (see [`super::roots`]).

use super::SegmentPeaks;
use super::roots::{cubic_in_with_turns, eval, quadratic_in, quartic_in_with_turns};
use vservo_robot::math::Real;

/// The quintic (ascending powers of `τ`) joining `start = (q, q̇, q̈)` at 0 to `end` at `t` (s).
#[must_use]
#[inline]
pub fn hermite(start: [Real; 3], end: [Real; 3], t: Real) -> [Real; 6] {
    let [q0, v0, a0] = start;
    let [q1, v1, a1] = end;
    let h = q1 - q0;
    let t2 = t * t;
    let t3 = t2 * t;
    [
        q0,
        v0,
        0.5 * a0,
        (20.0 * h - (8.0 * v1 + 12.0 * v0) * t - (3.0 * a0 - a1) * t2) / (2.0 * t3),
        (-30.0 * h + (14.0 * v1 + 16.0 * v0) * t + (3.0 * a0 - 2.0 * a1) * t2) / (2.0 * t3 * t),
        (12.0 * h - 6.0 * (v1 + v0) * t + (a1 - a0) * t2) / (2.0 * t3 * t2),
    ]
}

#[inline]
fn velocity_poly(c: &[Real; 6]) -> [Real; 5] {
    [c[1], 2.0 * c[2], 3.0 * c[3], 4.0 * c[4], 5.0 * c[5]]
}
#[inline]
fn acceleration_poly(c: &[Real; 6]) -> [Real; 4] {
    [2.0 * c[2], 6.0 * c[3], 12.0 * c[4], 20.0 * c[5]]
}

/// Exact peaks of `|q̇|` and `|q̈|` of the quintic on `[0, t]`, without the position range (the
/// hot path of the duration search).
#[must_use]
#[inline]
pub fn velocity_acceleration_peaks(c: &[Real; 6], t: Real) -> (Real, Real) {
    let v = velocity_poly(c);
    let a = acceleration_poly(c);
    let mut vp = eval(&v, 0.0).abs().max(eval(&v, t).abs());
    let mut ap = eval(&a, 0.0).abs().max(eval(&a, t).abs());
    let jerk_roots = quadratic_in([a[1], 2.0 * a[2], 3.0 * a[3]], 0.0, t);
    for s in jerk_roots.as_slice() {
        ap = ap.max(eval(&a, *s).abs());
    }
    for s in cubic_in_with_turns(a, jerk_roots.as_slice(), 0.0, t).as_slice() {
        vp = vp.max(eval(&v, *s).abs());
    }
    (vp, ap)
}

/// Bounds `[lo, hi]` on the quintic's values over `[0, t]` from the convex-hull property of its
/// Bernstein form: with `a_k = c_k t^k`, the Bernstein coefficients are
/// `β_i = Σ_{k≤i} C(i, k)/C(5, k) a_k`, and `q([0, t]) ⊂ [min β_i, max β_i]`. A cheap, safe test
/// that the position range cannot leave the limits.
#[must_use]
#[inline]
pub fn bernstein_bounds(c: &[Real; 6], t: Real) -> (Real, Real) {
    // C(i, k) / C(5, k) for i, k ≤ 5.
    const W: [[Real; 6]; 6] = [
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [1.0, 0.2, 0.0, 0.0, 0.0, 0.0],
        [1.0, 0.4, 0.1, 0.0, 0.0, 0.0],
        [1.0, 0.6, 0.3, 0.1, 0.0, 0.0],
        [1.0, 0.8, 0.6, 0.4, 0.2, 0.0],
        [1.0, 1.0, 1.0, 1.0, 1.0, 1.0],
    ];
    let mut a = *c;
    let mut tk = 1.0;
    for ak in &mut a {
        *ak *= tk;
        tk *= t;
    }
    let (mut lo, mut hi) = (Real::INFINITY, Real::NEG_INFINITY);
    for row in &W {
        let b: Real = row.iter().zip(&a).map(|(w, x)| w * x).sum();
        lo = lo.min(b);
        hi = hi.max(b);
    }
    (lo, hi)
}

/// Exact peaks of the quintic on `[0, t]`, position range included (module doc).
#[must_use]
pub fn peaks(c: &[Real; 6], t: Real) -> SegmentPeaks {
    let v = velocity_poly(c);
    let a = acceleration_poly(c);
    let mut p = SegmentPeaks::at_ends(eval(c, 0.0), eval(c, t));
    p.velocity = eval(&v, 0.0).abs().max(eval(&v, t).abs());
    p.acceleration = eval(&a, 0.0).abs().max(eval(&a, t).abs());
    let jerk_roots = quadratic_in([a[1], 2.0 * a[2], 3.0 * a[3]], 0.0, t);
    for s in jerk_roots.as_slice() {
        p.acceleration = p.acceleration.max(eval(&a, *s).abs());
    }
    let turns = cubic_in_with_turns(a, jerk_roots.as_slice(), 0.0, t);
    for s in turns.as_slice() {
        p.velocity = p.velocity.max(eval(&v, *s).abs());
    }
    for s in quartic_in_with_turns(v, turns.as_slice(), 0.0, t).as_slice() {
        p.include_position(eval(c, *s));
    }
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bernstein_bounds_contain_the_exact_range() {
        let c = hermite([0.2, 1.1, -3.0], [-0.7, 0.4, 2.5], 1.7);
        let p = peaks(&c, 1.7);
        let (lo, hi) = bernstein_bounds(&c, 1.7);
        assert!(
            lo <= p.min_position && hi >= p.max_position,
            "{lo} {hi} {p:?}"
        );
    }

    #[test]
    fn hermite_meets_both_states() {
        let (s, e, t) = ([0.2, 1.1, -3.0], [-0.7, 0.4, 2.5], 1.7);
        let c = hermite(s, e, t);
        let v = velocity_poly(&c);
        let a = acceleration_poly(&c);
        for (got, want) in [
            (eval(&c, 0.0), s[0]),
            (eval(&v, 0.0), s[1]),
            (eval(&a, 0.0), s[2]),
            (eval(&c, t), e[0]),
            (eval(&v, t), e[1]),
            (eval(&a, t), e[2]),
        ] {
            assert!((got - want).abs() < 1e-12, "{got} vs {want}");
        }
    }
}
