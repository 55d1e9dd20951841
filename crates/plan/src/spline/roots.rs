//! Real roots of low-order polynomials on an interval, the tool behind the exact peaks.
//!
//! Polynomials are coefficient arrays in ascending powers, `p(s) = Σ c_k s^k`. A quadratic is
//! solved in closed form with the cancellation-free formula `q = −(b + sign(b)√(b² − 4ac))/2`,
//! roots `q/a` and `c/q`. Higher orders are solved *by their critical points*: between two
//! consecutive roots of `p′` the polynomial is monotone, so it has at most one root there, and
//! that root is bracketed by a sign change and found by safeguarded Newton (a Newton step that
//! leaves the bracket is replaced by bisection) to the last bits of `f64`. Roots of even
//! multiplicity (touching zero without a sign change) are not extrema of the integral and are
//! skipped on purpose.

use vservo_robot::math::Real;

/// Up to `N` roots in ascending order, without allocation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Roots<const N: usize> {
    items: [Real; N],
    len: usize,
}

impl<const N: usize> Roots<N> {
    const fn empty() -> Self {
        Self {
            items: [0.0; N],
            len: 0,
        }
    }
    fn push(&mut self, r: Real) {
        if self.len < N {
            self.items[self.len] = r;
            self.len += 1;
        }
    }
    /// The roots, ascending.
    #[must_use]
    pub fn as_slice(&self) -> &[Real] {
        &self.items[..self.len]
    }
}

/// Evaluates `Σ c_k s^k` by Horner's rule.
#[must_use]
#[inline]
pub fn eval<const N: usize>(c: &[Real; N], s: Real) -> Real {
    c.iter().rev().fold(0.0, |acc, &ck| acc * s + ck)
}

/// The derivative's coefficients, one order lower (the last entry is 0).
#[must_use]
#[inline]
pub fn derivative<const N: usize>(c: &[Real; N]) -> [Real; N] {
    std::array::from_fn(|k| {
        if k + 1 < N {
            c[k + 1] * (k + 1) as Real
        } else {
            0.0
        }
    })
}

/// The real roots of `c0 + c1 s + c2 s²` strictly inside `(lo, hi)`, ascending.
#[must_use]
pub fn quadratic_in(c: [Real; 3], lo: Real, hi: Real) -> Roots<2> {
    let [c0, c1, c2] = c;
    let mut out = Roots::empty();
    let mut keep = |r: Real| {
        if r > lo && r < hi {
            out.push(r);
        }
    };
    if c2 == 0.0 {
        if c1 != 0.0 {
            keep(-c0 / c1);
        }
    } else {
        let disc = c1 * c1 - 4.0 * c2 * c0;
        if disc >= 0.0 {
            let q = -0.5 * (c1 + c1.signum() * disc.sqrt());
            if q == 0.0 {
                keep(0.0);
            } else {
                let (a, b) = (q / c2, c0 / q);
                let (a, b) = if a <= b { (a, b) } else { (b, a) };
                keep(a);
                if b != a {
                    keep(b);
                }
            }
        }
    }
    out
}

/// The sign-changing roots of `f` on `[lo, hi]`, given the points where `f` may turn
/// (`turns`, ascending, inside `(lo, hi)`): `f` is monotone between consecutive points of
/// `lo, turns…, hi`, so each piece holds at most one root.
fn roots_between<const N: usize, const M: usize>(
    c: &[Real; N],
    d: &[Real; N],
    turns: &[Real],
    lo: Real,
    hi: Real,
) -> Roots<M> {
    let mut out = Roots::empty();
    let mut a = lo;
    let mut fa = eval(c, a);
    for &b in turns.iter().chain(std::iter::once(&hi)) {
        let fb = eval(c, b);
        if fa == 0.0 {
            if a > lo {
                out.push(a);
            }
        } else if fb != 0.0 && (fa < 0.0) != (fb < 0.0) {
            out.push(newton_bracketed(c, d, a, b, fa, fb));
        }
        a = b;
        fa = fb;
    }
    out
}

/// The root of `f` (coefficients `c`, derivative `d`) in `[a, b]`, where `f(a)` and `f(b)` have
/// opposite signs and `f` is monotone.
fn newton_bracketed<const N: usize>(
    c: &[Real; N],
    d: &[Real; N],
    mut a: Real,
    mut b: Real,
    fa: Real,
    fb: Real,
) -> Real {
    let a_negative = fa < 0.0;
    // Start at the secant point (inside the bracket since f(a), f(b) differ in sign).
    let mut x = a + (b - a) * fa / (fa - fb);
    if x.is_nan() || x <= a || x >= b {
        x = 0.5 * (a + b);
    }
    for _ in 0..100 {
        let fx = eval(c, x);
        if fx == 0.0 {
            return x;
        }
        if (fx < 0.0) == a_negative {
            a = x;
        } else {
            b = x;
        }
        let dx = eval(d, x);
        let newton = x - fx / dx;
        let next = if dx != 0.0 && newton > a && newton < b {
            newton
        } else {
            0.5 * (a + b)
        };
        if (next - x).abs() <= 4.0 * Real::EPSILON * x.abs().max(1e-300) || b - a <= 0.0 {
            return next;
        }
        x = next;
    }
    x
}

/// The sign-changing real roots of the cubic `c` inside `(lo, hi)`, ascending.
#[must_use]
pub fn cubic_in(c: [Real; 4], lo: Real, hi: Real) -> Roots<3> {
    let d = derivative(&c);
    let turns = quadratic_in([d[0], d[1], d[2]], lo, hi);
    roots_between(&c, &d, turns.as_slice(), lo, hi)
}

/// The sign-changing real roots of the cubic `c` inside `(lo, hi)`, given the roots of its
/// derivative there (`turns`, ascending).
#[must_use]
#[inline]
pub fn cubic_in_with_turns(c: [Real; 4], turns: &[Real], lo: Real, hi: Real) -> Roots<3> {
    let d = derivative(&c);
    roots_between(&c, &d, turns, lo, hi)
}

/// The sign-changing real roots of the quartic `c` inside `(lo, hi)`, ascending, given the
/// sign-changing roots of its derivative there (`turns`; a touching root of the derivative is no
/// turn of the quartic).
#[must_use]
pub fn quartic_in_with_turns(c: [Real; 5], turns: &[Real], lo: Real, hi: Real) -> Roots<4> {
    let d = derivative(&c);
    roots_between(&c, &d, turns, lo, hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quadratic_cancellation_free() {
        // (s − 1e-9)(s − 1): the small root survives where the textbook formula loses it.
        let r = quadratic_in([1e-9, -(1.0 + 1e-9), 1.0], -1.0, 2.0);
        assert_eq!(r.as_slice().len(), 2);
        assert!((r.as_slice()[0] - 1e-9).abs() < 1e-22);
        assert!((r.as_slice()[1] - 1.0).abs() < 1e-15);
        assert!(
            quadratic_in([1.0, 0.0, 1.0], -5.0, 5.0)
                .as_slice()
                .is_empty()
        );
        assert_eq!(quadratic_in([-1.0, 2.0, 0.0], 0.0, 1.0).as_slice(), &[0.5]);
    }

    #[test]
    fn cubic_three_roots() {
        // (s − 0.1)(s − 0.5)(s − 0.9) = s³ − 1.5 s² + 0.59 s − 0.045
        let r = cubic_in([-0.045, 0.59, -1.5, 1.0], 0.0, 1.0);
        let want = [0.1, 0.5, 0.9];
        assert_eq!(r.as_slice().len(), 3);
        for (a, b) in r.as_slice().iter().zip(want) {
            assert!((a - b).abs() < 1e-14, "{a} vs {b}");
        }
        // A double root touches zero and is skipped; the simple root is kept.
        // (s − 0.5)² (s − 0.2) = s³ − 1.2 s² + 0.45 s − 0.05
        let r = cubic_in([-0.05, 0.45, -1.2, 1.0], 0.0, 1.0);
        assert_eq!(r.as_slice().len(), 1);
        assert!((r.as_slice()[0] - 0.2).abs() < 1e-14);
    }

    #[test]
    fn quartic_four_roots() {
        // Roots 0.1, 0.3, 0.6, 0.8.
        let roots = [0.1, 0.3, 0.6, 0.8];
        let mut c = [1.0, 0.0, 0.0, 0.0, 0.0];
        for r in roots {
            let mut n = [0.0; 5];
            for k in 0..5 {
                n[k] -= r * c[k];
                if k > 0 {
                    n[k] += c[k - 1];
                }
            }
            c = n;
        }
        let d = derivative(&c);
        let turns = cubic_in([d[0], d[1], d[2], d[3]], 0.0, 1.0);
        let r = quartic_in_with_turns(c, turns.as_slice(), 0.0, 1.0);
        assert_eq!(r.as_slice().len(), 4);
        for (a, b) in r.as_slice().iter().zip(roots) {
            assert!((a - b).abs() < 1e-13, "{a} vs {b}");
        }
    }
}
