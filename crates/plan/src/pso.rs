//! A generic, seedable particle swarm optimiser (PSO) over a box in `ℝ^D`.
//!
//! Each particle `i` keeps a position `x_i`, a velocity `v_i` and its best position `p_i`; the
//! swarm keeps the best of all, `g`. One iteration updates every particle (per dimension, with
//! fresh `r1, r2 ~ U[0, 1)`):
//!
//! `v ← ω v + c1 r1 (p − x) + c2 r2 (g − x)`, `|v_d| ≤ κ (hi_d − lo_d)`, `x ← x + v`,
//!
//! then bound handling ([`BoundHandling`]), evaluation, and the update of `p_i` and (after the
//! whole sweep: synchronous PSO) of `g`. The inertia `ω` is constant or decreases linearly from
//! `ω_ini` to `ω_end` over the iterations (Hao et al. 2024, §3.3.1):
//! `ω(k) = ω_ini − (ω_ini − ω_end) k/(K − 1)`.
//!
//! # The paper's Table 7, and the choice of c1, c2
//!
//! Table 7 lists 20 particles, 200 iterations, dimension 3, inertia 0.7, control period 0.05 s
//! and `c1 = c2 = 4` ([`PsoConfig::table7_as_printed`]). With `φ = c1 + c2 = 8` that is far
//! outside the region where the swarm's mean trajectory converges, `0 < φ < 2(1 + ω) = 3.4` for
//! `ω = 0.7`; the particles then only stay in the box through the velocity clamp. The usual
//! reading is `c1 + c2 = 4`, and the default here is `c1 = c2 = 2` ([`PsoConfig::table7`]).
//! Strictly, `φ = 4` is also beyond `3.4` at `ω = 0.7` (the clamp `κ` still keeps it bounded and
//! it converges well on the duration problem, see the tests); Clerc's constriction
//! `ω = 0.7298, c1 = c2 = 1.49618` ([`PsoConfig::clerc`]) lies inside the region.
//!
//! Determinism: all random numbers come from the caller's generator in a fixed order, so a seeded
//! generator gives identical results on every run and thread.

use crate::error::{Error, Result};
use rand::Rng;
use serde::{Deserialize, Serialize};
use vservo_robot::math::Real;

/// The control period of the paper's Table 7 (s): rows of the dataset are this far apart.
pub const CONTROL_PERIOD: Real = 0.05;

/// The inertia weight schedule.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
#[non_exhaustive]
pub enum Inertia {
    /// The same `ω` every iteration (Table 7: 0.7).
    Constant {
        /// `ω ≥ 0`.
        value: Real,
    },
    /// `ω` decreasing linearly from `start` (`ω_ini`) to `end` (`ω_end`).
    Linear {
        /// `ω_ini ≥ 0`.
        start: Real,
        /// `ω_end ≥ 0`.
        end: Real,
    },
}

impl Inertia {
    /// `ω` at iteration `k` of `iterations` (0-based).
    #[must_use]
    pub fn at(&self, k: usize, iterations: usize) -> Real {
        match *self {
            Self::Constant { value } => value,
            Self::Linear { start, end } => {
                if iterations <= 1 {
                    start
                } else {
                    start - (start - end) * k as Real / (iterations - 1) as Real
                }
            }
        }
    }
}

/// What happens to a particle that leaves the box.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum BoundHandling {
    /// Put it on the bound and zero that velocity component ("absorbing wall").
    Clamp,
    /// Mirror it back into the box and reverse that velocity component.
    Reflect,
}

/// PSO settings (module doc); `Default` is [`PsoConfig::table7`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PsoConfig {
    /// Swarm size, ≥ 1 (default 20).
    pub particles: usize,
    /// Iterations after the initial evaluation, ≥ 1 (default 200).
    pub iterations: usize,
    /// Inertia schedule (default constant 0.7).
    pub inertia: Inertia,
    /// Cognitive coefficient `c1 ≥ 0` (default 2; Table 7 prints 4).
    pub c1: Real,
    /// Social coefficient `c2 ≥ 0` (default 2; Table 7 prints 4).
    pub c2: Real,
    /// Velocity clamp `κ`, a fraction of the box width per dimension, in (0, 1] (default 0.2).
    pub velocity_clamp: Real,
    /// Bound handling (default clamp).
    pub bounds: BoundHandling,
}

impl Default for PsoConfig {
    fn default() -> Self {
        Self::table7()
    }
}

impl PsoConfig {
    /// Table 7 with `c1 = c2 = 2` (module doc): 20 particles, 200 iterations, `ω = 0.7`.
    #[must_use]
    pub fn table7() -> Self {
        Self {
            particles: 20,
            iterations: 200,
            inertia: Inertia::Constant { value: 0.7 },
            c1: 2.0,
            c2: 2.0,
            velocity_clamp: 0.2,
            bounds: BoundHandling::Clamp,
        }
    }

    /// Table 7 exactly as printed, `c1 = c2 = 4` (outside the stability region, module doc).
    #[must_use]
    pub fn table7_as_printed() -> Self {
        Self {
            c1: 4.0,
            c2: 4.0,
            ..Self::table7()
        }
    }

    /// Clerc's constriction: `ω = 0.7298`, `c1 = c2 = 1.49618`, otherwise Table 7.
    #[must_use]
    pub fn clerc() -> Self {
        Self {
            inertia: Inertia::Constant { value: 0.7298 },
            c1: 1.49618,
            c2: 1.49618,
            ..Self::table7()
        }
    }

    /// Checks every field's range.
    pub fn validate(&self) -> Result<()> {
        let bad = |name, value: Real, expected| {
            Err(Error::InvalidParameter {
                name,
                value,
                expected,
            })
        };
        if self.particles == 0 {
            return bad("particles", 0.0, "at least 1");
        }
        if self.iterations == 0 {
            return bad("iterations", 0.0, "at least 1");
        }
        let omegas = match self.inertia {
            Inertia::Constant { value } => [value, value],
            Inertia::Linear { start, end } => [start, end],
        };
        for w in omegas {
            if !(w.is_finite() && w >= 0.0) {
                return bad("inertia", w, "finite and non-negative");
            }
        }
        for (name, c) in [("c1", self.c1), ("c2", self.c2)] {
            if !(c.is_finite() && c >= 0.0) {
                return bad(name, c, "finite and non-negative");
            }
        }
        if !(self.velocity_clamp > 0.0 && self.velocity_clamp <= 1.0) {
            return bad("velocity_clamp", self.velocity_clamp, "in (0, 1]");
        }
        Ok(())
    }
}

/// The result of one PSO run.
#[derive(Debug, Clone, PartialEq)]
pub struct PsoOutcome<const D: usize> {
    /// The best position found.
    pub best: [Real; D],
    /// Its cost.
    pub best_cost: Real,
    /// The swarm's best cost after the initial evaluation (entry 0) and after each iteration
    /// (entries 1..=iterations): non-increasing, the paper's Fig. 36.
    pub history: Vec<Real>,
    /// Number of cost evaluations made.
    pub evaluations: usize,
}

/// Minimises `f` over the box `[lo, hi]` (module doc). Particles start uniformly in the box
/// (the first ones at `init`, clamped into it), velocities uniformly in `±κ (hi − lo)`. A cost
/// that is NaN counts as `+∞`.
pub fn minimize<const D: usize, R: Rng + ?Sized>(
    cfg: &PsoConfig,
    lo: [Real; D],
    hi: [Real; D],
    init: &[[Real; D]],
    rng: &mut R,
    mut f: impl FnMut(&[Real; D]) -> Real,
) -> Result<PsoOutcome<D>> {
    cfg.validate()?;
    for d in 0..D {
        if !(lo[d].is_finite() && hi[d].is_finite() && lo[d] < hi[d]) {
            return Err(Error::InvalidParameter {
                name: "search box",
                value: hi[d] - lo[d],
                expected: "finite bounds with lo < hi in every dimension",
            });
        }
    }
    let vmax: [Real; D] = std::array::from_fn(|d| cfg.velocity_clamp * (hi[d] - lo[d]));
    let mut cost = |x: &[Real; D]| {
        let c = f(x);
        if c.is_nan() { Real::INFINITY } else { c }
    };
    let n = cfg.particles;
    let mut x: Vec<[Real; D]> = (0..n)
        .map(|i| match init.get(i) {
            Some(p) => std::array::from_fn(|d| p[d].clamp(lo[d], hi[d])),
            None => std::array::from_fn(|d| rng.random_range(lo[d]..hi[d])),
        })
        .collect();
    let mut v: Vec<[Real; D]> = (0..n)
        .map(|_| std::array::from_fn(|d| rng.random_range(-vmax[d]..vmax[d])))
        .collect();
    let mut p = x.clone();
    let mut pc: Vec<Real> = x.iter().map(&mut cost).collect();
    let mut evaluations = n;
    let mut g = 0;
    for i in 1..n {
        if pc[i] < pc[g] {
            g = i;
        }
    }
    let (mut gbest, mut gcost) = (p[g], pc[g]);
    let mut history = Vec::with_capacity(cfg.iterations + 1);
    history.push(gcost);
    for k in 0..cfg.iterations {
        let w = cfg.inertia.at(k, cfg.iterations);
        for i in 0..n {
            for d in 0..D {
                let (r1, r2): (Real, Real) = (rng.random(), rng.random());
                let vd = w * v[i][d]
                    + cfg.c1 * r1 * (p[i][d] - x[i][d])
                    + cfg.c2 * r2 * (gbest[d] - x[i][d]);
                let mut vd = vd.clamp(-vmax[d], vmax[d]);
                let mut xd = x[i][d] + vd;
                match cfg.bounds {
                    BoundHandling::Clamp => {
                        if xd < lo[d] || xd > hi[d] {
                            xd = xd.clamp(lo[d], hi[d]);
                            vd = 0.0;
                        }
                    }
                    BoundHandling::Reflect => {
                        if xd < lo[d] {
                            xd = (2.0 * lo[d] - xd).min(hi[d]);
                            vd = -vd;
                        } else if xd > hi[d] {
                            xd = (2.0 * hi[d] - xd).max(lo[d]);
                            vd = -vd;
                        }
                    }
                }
                x[i][d] = xd;
                v[i][d] = vd;
            }
            let c = cost(&x[i]);
            evaluations += 1;
            if c < pc[i] {
                pc[i] = c;
                p[i] = x[i];
            }
        }
        for i in 0..n {
            if pc[i] < gcost {
                gcost = pc[i];
                gbest = p[i];
            }
        }
        history.push(gcost);
    }
    Ok(PsoOutcome {
        best: gbest,
        best_cost: gcost,
        history,
        evaluations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn sphere(x: &[Real; 3]) -> Real {
        x.iter().map(|v| (v - 0.3) * (v - 0.3)).sum()
    }

    #[test]
    fn finds_sphere_minimum_deterministically() {
        for cfg in [
            PsoConfig::table7(),
            PsoConfig::clerc(),
            PsoConfig {
                inertia: Inertia::Linear {
                    start: 0.9,
                    end: 0.4,
                },
                bounds: BoundHandling::Reflect,
                ..PsoConfig::table7()
            },
        ] {
            let run = |seed| {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                minimize(&cfg, [-1.0; 3], [2.0; 3], &[], &mut rng, sphere).unwrap()
            };
            let a = run(1);
            assert_eq!(a, run(1), "same seed, same run");
            assert!(a.best_cost < 1e-10, "{cfg:?}: {}", a.best_cost);
            assert_eq!(a.history.len(), cfg.iterations + 1);
            assert!(a.history.windows(2).all(|w| w[1] <= w[0]));
            assert_eq!(a.evaluations, cfg.particles * (cfg.iterations + 1));
        }
    }

    #[test]
    fn bad_settings_are_typed_errors() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut cfg = PsoConfig::table7();
        cfg.particles = 0;
        assert!(minimize(&cfg, [0.0; 3], [1.0; 3], &[], &mut rng, sphere).is_err());
        let cfg = PsoConfig {
            c1: Real::NAN,
            ..PsoConfig::table7()
        };
        assert!(matches!(
            minimize(&cfg, [0.0; 3], [1.0; 3], &[], &mut rng, sphere),
            Err(Error::InvalidParameter { name: "c1", .. })
        ));
        let cfg = PsoConfig::table7();
        assert!(minimize(&cfg, [0.0; 3], [0.0, 1.0, 1.0], &[], &mut rng, sphere).is_err());
        // NaN costs are survivable.
        let out = minimize(&cfg, [0.0; 3], [1.0; 3], &[], &mut rng, |_| Real::NAN).unwrap();
        assert_eq!(out.best_cost, Real::INFINITY);
    }
}
