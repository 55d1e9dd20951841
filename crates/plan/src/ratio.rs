//! The exact minimum-time durations by a deterministic search over the duration *ratios*.
//!
//! Write `t = T r` with `r = (r1, r2, r3)`, `r_k > 0`, `Σ r_k = 1`. By time scaling
//! ([`crate::cost`]) the shortest feasible total for the shape `r` is closed form,
//!
//! `T*(r) = max_j max(V_j(r)/v̄_j, √(A_j(r)/ā_j))` (`+∞` where the path leaves the position
//! limits),
//!
//! with `V_j(r)`, `A_j(r)` the exact peaks of the spline timed by `r` itself. The minimum-time
//! problem in three durations is thus `min_r T*(r)` over a 2-D triangle, which this module
//! solves without randomness:
//!
//! 1. a grid over the triangle, `r = (i, j, N − i − j)/N` for `1 ≤ i, j` and `i + j ≤ N − 1`
//!    (default `N = 48`);
//! 2. from each of the best few grid points (default 4), a zooming grid: the 9 × 9 lattice of
//!    half-width `h` around the incumbent is evaluated, the incumbent moves to its best point,
//!    and `h` halves whenever the incumbent stays at the centre, until `h < 1e-10`.
//!
//! `T*(r)` is a maximum of smooth functions, so its minimum usually sits on a kink where two
//! joints' limits are active at once; a lattice (unlike a gradient method) is not misled there.
//! The result is feasible by construction (its scale is the closed-form minimum), and serves as
//! the reference that [`crate::pso`] is measured against.

use crate::cost::Problem;
use crate::error::{Error, Result};
use crate::spline::Durations;
use serde::{Deserialize, Serialize};
use vservo_robot::math::Real;

/// Settings of the ratio search (module doc).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RatioSearchConfig {
    /// Coarse grid divisions `N ≥ 4` (default 48).
    pub grid: usize,
    /// How many of the best grid points are refined, ≥ 1 (default 4).
    pub starts: usize,
    /// Stop when the lattice half-width falls below this (default 1e-10).
    pub tolerance: Real,
}

impl Default for RatioSearchConfig {
    fn default() -> Self {
        Self {
            grid: 48,
            starts: 4,
            tolerance: 1e-10,
        }
    }
}

impl RatioSearchConfig {
    /// Checks every field's range.
    pub fn validate(&self) -> Result<()> {
        if self.grid < 4 {
            return Err(Error::InvalidParameter {
                name: "grid",
                value: self.grid as Real,
                expected: "at least 4",
            });
        }
        if self.starts == 0 {
            return Err(Error::InvalidParameter {
                name: "starts",
                value: 0.0,
                expected: "at least 1",
            });
        }
        if !(self.tolerance > 0.0 && self.tolerance < 0.1) {
            return Err(Error::InvalidParameter {
                name: "tolerance",
                value: self.tolerance,
                expected: "in (0, 0.1)",
            });
        }
        Ok(())
    }
}

/// The minimum-time durations found by the ratio search.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RatioOptimum {
    /// The durations (s), feasible, with at least one limit active.
    pub durations: Durations,
    /// Their total `T*` (s).
    pub total: Real,
    /// Number of candidate evaluations.
    pub evaluations: usize,
}

/// `T*(r)` of the module doc for `r = (r1, r2, 1 − r1 − r2)`; `+∞` outside the triangle or where
/// the positions leave their limits.
#[must_use]
pub fn min_total_for_ratios(problem: &Problem, r1: Real, r2: Real) -> Real {
    let r3 = 1.0 - r1 - r2;
    if !(r1 > 0.0 && r2 > 0.0 && r3 > 0.0) {
        return Real::INFINITY;
    }
    match problem.scale_to_limits(&[r1, r2, r3]) {
        Some(t) => t[0] + t[1] + t[2],
        None => Real::INFINITY,
    }
}

/// Finds `min_r T*(r)` (module doc). Fails with [`Error::PositionInfeasible`] when every grid
/// shape leaves the position limits.
pub fn search(problem: &Problem, cfg: &RatioSearchConfig) -> Result<RatioOptimum> {
    cfg.validate()?;
    let n = cfg.grid;
    let mut evaluations = 0usize;
    let mut eval = |r1: Real, r2: Real| {
        evaluations += 1;
        min_total_for_ratios(problem, r1, r2)
    };
    let mut coarse: Vec<(Real, Real, Real)> = Vec::with_capacity(n * n / 2);
    for i in 1..n {
        for j in 1..(n - i) {
            let (r1, r2) = (i as Real / n as Real, j as Real / n as Real);
            let c = eval(r1, r2);
            if c.is_finite() {
                coarse.push((c, r1, r2));
            }
        }
    }
    if coarse.is_empty() {
        return Err(position_infeasible(problem));
    }
    coarse.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut best = coarse[0];
    for &(c0, r1, r2) in coarse.iter().take(cfg.starts) {
        let (mut c, mut x, mut y) = (c0, r1, r2);
        let mut h = 1.0 / n as Real;
        let mut guard = 0;
        while h >= cfg.tolerance && guard < 400 {
            guard += 1;
            let (mut bc, mut bx, mut by) = (c, x, y);
            for a in -4i32..=4 {
                for b in -4i32..=4 {
                    if a == 0 && b == 0 {
                        continue;
                    }
                    let (px, py) = (x + h * a as Real / 4.0, y + h * b as Real / 4.0);
                    let pc = eval(px, py);
                    if pc < bc {
                        (bc, bx, by) = (pc, px, py);
                    }
                }
            }
            if bx == x && by == y {
                h *= 0.5;
            }
            (c, x, y) = (bc, bx, by);
        }
        if c < best.0 {
            best = (c, x, y);
        }
    }
    let (_, r1, r2) = best;
    let durations = problem
        .scale_to_limits(&[r1, r2, 1.0 - r1 - r2])
        .ok_or_else(|| position_infeasible(problem))?;
    Ok(RatioOptimum {
        durations,
        total: durations.iter().sum(),
        evaluations,
    })
}

fn position_infeasible(problem: &Problem) -> Error {
    let e = problem.spline([1.0; 3]).peaks();
    let l = problem.limits();
    let (j, v) = (0..e.len())
        .map(|j| {
            let lo = l[j].min - e[j].min_position;
            let hi = e[j].max_position - l[j].max;
            if lo > hi {
                (j, (lo, e[j].min_position))
            } else {
                (j, (hi, e[j].max_position))
            }
        })
        .max_by(|a, b| a.1.0.total_cmp(&b.1.0))
        .map_or((0, 0.0), |(j, (_, v))| (j, v));
    Error::PositionInfeasible {
        joint: j + 1,
        value: v,
        min: l[j].min,
        max: l[j].max,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cost::tests::case;

    #[test]
    fn optimum_is_feasible_tight_and_beats_equal_split() {
        let (w, l) = case();
        let p = Problem::try_new(&w, &l).unwrap();
        let opt = search(&p, &RatioSearchConfig::default()).unwrap();
        assert!(p.is_feasible(&opt.durations, 1e-12));
        let e = p.evaluate(&opt.durations);
        assert!((e.velocity_usage.max(e.acceleration_usage) - 1.0).abs() < 1e-12);
        let eq = p.equal_split().unwrap();
        assert!(opt.total <= eq.iter().sum::<Real>());
        // No better shape nearby on a fine random scatter.
        for k in 0..2000 {
            let a = (k as Real * 0.618_033_988_75).fract();
            let b = (k as Real * 0.414_213_562_37).fract();
            let t = min_total_for_ratios(&p, a, b * (1.0 - a));
            assert!(t >= opt.total * (1.0 - 1e-9), "{t} < {}", opt.total);
        }
    }
}
