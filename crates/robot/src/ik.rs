//! Closed-form inverse kinematics of six-joint arms with a spherical wrist, in the DH geometry of
//! the ER20-1780 (and of most industrial 6R arms):
//! `α = [+π/2, 0, +π/2, −π/2, +π/2, 0]`, `a4 = a5 = a6 = d5 = 0`; `d1, a1, a2, a3, d4, d6` free, and
//! a lateral shoulder offset `D = d2 + d3` allowed. Joint offsets are free.
//!
//! With `θ_i = q_i + offset_i` (Pieper's decoupling):
//! 1. Wrist centre `p_w = p_e − d6 · z_e` (joints 4, 5, 6 meet there).
//! 2. Shoulder: `(p_wx, p_wy) = Rz(θ1) · (r, −D)` gives `r = ±√(p_wx² + p_wy² − D²)` (front/back)
//!    and `θ1 = atan2(p_wy, p_wx) − atan2(−D, r)`.
//! 3. Elbow, planar in the arm plane with `x = r − a1`, `y = p_wz − d1`: the forearm is a link of
//!    length `L3 = √(a3² + d4²)` at angle `φ = atan2(d4, a3)`, so
//!    `cos(θ3 − φ) = (x² + y² − a2² − L3²) / (2 a2 L3)` (up/down) and
//!    `θ2 = atan2(y, x) − atan2(L3 sin(θ3 − φ), a2 + L3 cos(θ3 − φ))`.
//! 4. Wrist: `³R₆ = (⁰R₃)ᵀ ⁰R₆ = Rz(θ4) Ry(θ5) Rz(θ6)`, a Z-Y-Z Euler set: `θ5 = ±atan2(√(r02² + r12²), r22)`
//!    (no flip / flip), `θ4 = atan2(±r12, ±r02)`, and `θ6` solved from `Rz(θ6) = (Rz(θ4) Ry(θ5))ᵀ ³R₆`,
//!    so the orientation is exact even near the wrist singularity.
//!
//! Singularities: at the wrist singularity (`θ5 = 0`) only `θ4 + θ6` is defined; `θ4` keeps the
//! seed's value. At the shoulder singularity (wrist centre on joint 1's axis, `D = 0`) `θ1` keeps
//! the seed's value. At the elbow singularity (stretched or folded arm) the two elbow branches
//! coincide. Each joint is then moved by multiples of 2π to the copy nearest the seed that lies
//! within its limits (q4, q6 have several).

use crate::chain::{Chain, DOF, JointLimits};
use crate::error::{Error, Result, Unreachable};
use crate::math::{JointVec, Pose, Real, Vec3, check_pose, wrap_pi};
use nalgebra::{Matrix3, Rotation3, Vector3};
use std::f64::consts::{FRAC_PI_2, PI, TAU};

/// Shoulder branch: wrist centre in front of joint 1's axis (`r > 0`) or behind it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Shoulder {
    /// `r ≥ 0`.
    Front,
    /// `r < 0` (the arm reaches over its back).
    Back,
}
/// Elbow branch, by the sign of `θ3 − φ` (up is the zero configuration's side).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Elbow {
    /// `θ3 − φ ≤ 0`.
    Up,
    /// `θ3 − φ > 0`.
    Down,
}
/// Wrist branch, by the sign of `θ5`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Wrist {
    /// `θ5 ≥ 0`.
    NoFlip,
    /// `θ5 < 0`.
    Flip,
}

/// One of the eight geometric branches.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
pub struct Branch {
    /// Shoulder branch.
    pub shoulder: Shoulder,
    /// Elbow branch.
    pub elbow: Elbow,
    /// Wrist branch.
    pub wrist: Wrist,
}

/// One IK solution.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct IkSolution {
    /// Joint positions (rad), each the 2π copy nearest the seed (within limits when possible).
    pub q: JointVec,
    /// The branch it belongs to.
    pub branch: Branch,
    /// Whether every joint lies within its position limits.
    pub within_limits: bool,
}

/// Up to eight solutions, without allocation.
#[derive(Debug, Clone, Copy)]
pub struct IkSolutions {
    items: [IkSolution; 8],
    len: usize,
}

impl IkSolutions {
    /// The solutions as a slice.
    #[must_use]
    pub fn as_slice(&self) -> &[IkSolution] {
        &self.items[..self.len]
    }
    /// Number of solutions.
    #[must_use]
    pub fn len(&self) -> usize {
        self.len
    }
    /// Whether there is none.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    /// Iterates over the solutions.
    pub fn iter(&self) -> std::slice::Iter<'_, IkSolution> {
        self.as_slice().iter()
    }
}

/// The closed-form solver for one chain (geometry checked once, at construction).
#[derive(Debug, Clone)]
pub struct AnalyticIk {
    base_inv: Pose,
    d1: Real,
    a1: Real,
    a2: Real,
    lateral: Real,
    l3: Real,
    phi: Real,
    d6: Real,
    alpha1: Real,
    alpha3: Real,
    offsets: [Real; DOF],
    limits: [JointLimits; DOF],
}

const GEOM_EPS: Real = 1e-12;
/// Below this `sin θ5` the wrist is treated as singular.
const WRIST_SINGULAR: Real = 1e-10;

impl AnalyticIk {
    /// Checks the chain's DH geometry (module doc) and precomputes its constants.
    pub fn try_new(chain: &Chain) -> Result<Self> {
        let unsupported = |m: &str| Err(Error::AnalyticIkUnsupported(m.to_owned()));
        let Some(dh) = chain.dh() else {
            return unsupported(
                "the chain has no DH table (loaded from URDF?); use the numeric solver",
            );
        };
        let want = [FRAC_PI_2, 0.0, FRAC_PI_2, -FRAC_PI_2, FRAC_PI_2, 0.0];
        for (i, (r, w)) in dh.iter().zip(want).enumerate() {
            if (wrap_pi(r.alpha - w)).abs() > GEOM_EPS {
                return Err(Error::AnalyticIkUnsupported(format!(
                    "α{} = {:.6} rad, expected {w:.6}",
                    i + 1,
                    r.alpha
                )));
            }
        }
        if dh[3].a.abs() > GEOM_EPS
            || dh[4].a.abs() > GEOM_EPS
            || dh[5].a.abs() > GEOM_EPS
            || dh[4].d.abs() > GEOM_EPS
        {
            return unsupported("the wrist is not spherical (a4, a5, a6 and d5 must be 0)");
        }
        let (a2, a3, d4) = (dh[1].a, dh[2].a, dh[3].d);
        let l3 = a3.hypot(d4);
        if a2.abs() < GEOM_EPS || l3 < GEOM_EPS {
            return unsupported("upper arm a2 and forearm √(a3² + d4²) must be non-zero");
        }
        Ok(Self {
            base_inv: chain.base().inverse(),
            d1: dh[0].d,
            a1: dh[0].a,
            a2,
            lateral: dh[1].d + dh[2].d,
            l3,
            phi: d4.atan2(a3),
            d6: dh[5].d,
            alpha1: dh[0].alpha,
            alpha3: dh[2].alpha,
            offsets: std::array::from_fn(|i| dh[i].offset),
            limits: chain.limits(),
        })
    }

    /// All geometric branches (up to 8) reaching the flange pose `b_m_e`, each joint moved to the
    /// 2π copy nearest `seed`, within limits where one exists. Fails only when no branch reaches
    /// the pose at all; use [`IkSolution::within_limits`] to filter.
    pub fn solve_all(&self, b_m_e: &Pose, seed: &JointVec) -> Result<IkSolutions> {
        check_pose(b_m_e)?;
        crate::math::check_finite("seed joint", seed.as_slice())?;
        let target = self.base_inv * b_m_e;
        let r06: Matrix3<Real> = *target.rotation.to_rotation_matrix().matrix();
        let pw = target.translation.vector - self.d6 * r06.column(2);
        let seed_theta: [Real; DOF] = std::array::from_fn(|i| seed[i] + self.offsets[i]);

        let dummy = IkSolution {
            q: JointVec::zeros(),
            branch: Branch {
                shoulder: Shoulder::Front,
                elbow: Elbow::Up,
                wrist: Wrist::NoFlip,
            },
            within_limits: false,
        };
        let mut out = IkSolutions {
            items: [dummy; 8],
            len: 0,
        };
        let mut first_err = None;

        let rho2 = pw.x * pw.x + pw.y * pw.y - self.lateral * self.lateral;
        if rho2 < -GEOM_EPS {
            return Err(Error::Unreachable(Unreachable::InsideShoulderOffset {
                radius: pw.x.hypot(pw.y),
                offset: self.lateral.abs(),
            }));
        }
        let rho = rho2.max(0.0).sqrt();
        let azimuth = if pw.x.hypot(pw.y) < GEOM_EPS {
            seed_theta[0]
        } else {
            pw.y.atan2(pw.x)
        };
        for shoulder in [Shoulder::Front, Shoulder::Back] {
            let r = if shoulder == Shoulder::Front {
                rho
            } else {
                -rho
            };
            let th1 = azimuth - (-self.lateral).atan2(r);
            let (x, y) = (r - self.a1, pw.z - self.d1);
            let dist2 = x * x + y * y;
            let c = (dist2 - self.a2 * self.a2 - self.l3 * self.l3) / (2.0 * self.a2 * self.l3);
            if c > 1.0 + 1e-12 {
                first_err.get_or_insert(Unreachable::TooFar {
                    distance: dist2.sqrt(),
                    reach: self.a2.abs() + self.l3,
                });
                continue;
            }
            if c < -1.0 - 1e-12 {
                first_err.get_or_insert(Unreachable::TooClose {
                    distance: dist2.sqrt(),
                    min_reach: (self.a2.abs() - self.l3).abs(),
                });
                continue;
            }
            let beta_abs = c.clamp(-1.0, 1.0).acos();
            for elbow in [Elbow::Up, Elbow::Down] {
                let beta = if elbow == Elbow::Up {
                    -beta_abs
                } else {
                    beta_abs
                };
                let th3 = self.phi + beta;
                let th2 = y.atan2(x) - (self.l3 * beta.sin()).atan2(self.a2 + self.l3 * beta.cos());
                let r03 = Rotation3::from_axis_angle(&Vector3::z_axis(), th1)
                    * Rotation3::from_axis_angle(&Vector3::x_axis(), self.alpha1)
                    * Rotation3::from_axis_angle(&Vector3::z_axis(), th2 + th3)
                    * Rotation3::from_axis_angle(&Vector3::x_axis(), self.alpha3);
                let m = r03.matrix().transpose() * r06;
                let s5 = m[(0, 2)].hypot(m[(1, 2)]);
                let th5 = s5.atan2(m[(2, 2)]);
                let th4 = if s5 < WRIST_SINGULAR {
                    seed_theta[3]
                } else {
                    m[(1, 2)].atan2(m[(0, 2)])
                };
                for wrist in [Wrist::NoFlip, Wrist::Flip] {
                    let (t4, t5) = if wrist == Wrist::NoFlip {
                        (th4, th5)
                    } else {
                        (th4 + PI, -th5)
                    };
                    // Rz(θ6) = (Rz(θ4) Ry(θ5))ᵀ ³R₆, exact for any θ5.
                    let n = Rotation3::from_axis_angle(&Vector3::y_axis(), -t5)
                        * Rotation3::from_axis_angle(&Vector3::z_axis(), -t4)
                        * Rotation3::from_matrix_unchecked(m);
                    let t6 = n.matrix()[(1, 0)].atan2(n.matrix()[(0, 0)]);
                    let theta = [th1, th2, th3, t4, t5, t6];
                    let mut q = JointVec::zeros();
                    let mut within_limits = true;
                    for i in 0..DOF {
                        let (v, ok) =
                            nearest_copy(theta[i] - self.offsets[i], seed[i], &self.limits[i]);
                        q[i] = v;
                        within_limits &= ok;
                    }
                    out.items[out.len] = IkSolution {
                        q,
                        branch: Branch {
                            shoulder,
                            elbow,
                            wrist,
                        },
                        within_limits,
                    };
                    out.len += 1;
                }
            }
        }
        match (out.len, first_err) {
            (0, Some(e)) => Err(Error::Unreachable(e)),
            _ => Ok(out),
        }
    }

    /// The solution within limits nearest `seed` (Euclidean in joint space).
    pub fn solve_nearest(&self, b_m_e: &Pose, seed: &JointVec) -> Result<IkSolution> {
        let all = self.solve_all(b_m_e, seed)?;
        let dist = |s: &IkSolution| (s.q - seed).norm_squared();
        if let Some(best) = all
            .iter()
            .filter(|s| s.within_limits)
            .min_by(|a, b| dist(a).total_cmp(&dist(b)))
        {
            return Ok(*best);
        }
        let nearest = all
            .iter()
            .min_by(|a, b| dist(a).total_cmp(&dist(b)))
            .copied()
            .unwrap_or(all.items[0]);
        let (joint, lim) = (0..DOF)
            .map(|i| (i, self.limits[i]))
            .find(|(i, l)| !l.contains(nearest.q[*i]))
            .unwrap_or((0, self.limits[0]));
        Err(Error::OutOfLimits {
            branches: all.len(),
            joint: joint + 1,
            value: nearest.q[joint],
            min: lim.min,
            max: lim.max,
        })
    }
}

/// The copy `θ + 2πk` nearest `seed` within `limits`; when none lies within them, the copy
/// nearest the limits' interval and `false`.
fn nearest_copy(theta: Real, seed: Real, limits: &JointLimits) -> (Real, bool) {
    let k0 = ((seed - theta) / TAU).round();
    let mut best: Option<Real> = None;
    for dk in -2..=2 {
        let v = theta + TAU * (k0 + Real::from(dk));
        if limits.contains(v) && best.is_none_or(|b| (v - seed).abs() < (b - seed).abs()) {
            best = Some(v);
        }
    }
    match best {
        Some(v) => (v, true),
        None => {
            let w = wrap_pi(theta);
            let dist = |v: Real| {
                if v < limits.min {
                    limits.min - v
                } else {
                    (v - limits.max).max(0.0)
                }
            };
            let v = [w - TAU, w, w + TAU]
                .into_iter()
                .min_by(|a, b| dist(*a).total_cmp(&dist(*b)))
                .unwrap_or(w);
            (v, false)
        }
    }
}

impl Chain {
    /// The analytic solver for this chain (see [`AnalyticIk`]); build it once and reuse it in loops.
    pub fn analytic_ik(&self) -> Result<AnalyticIk> {
        AnalyticIk::try_new(self)
    }
}

/// The shoulder-to-wrist-centre vector, exposed for diagnostics.
#[must_use]
pub fn wrist_centre(b_m_e: &Pose, d6: Real) -> Vec3 {
    b_m_e.translation.vector - d6 * (b_m_e.rotation * Vec3::z())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{pose_error, pose_from_tu};
    use rand::{Rng, SeedableRng};

    fn random_q(rng: &mut impl Rng, c: &Chain) -> JointVec {
        let l = c.limits();
        JointVec::from_fn(|i, _| rng.random_range(l[i].min..l[i].max))
    }

    fn same_angles(a: &JointVec, b: &JointVec, tol: Real) -> bool {
        a.iter()
            .zip(b.iter())
            .all(|(x, y)| wrap_pi(x - y).abs() < tol)
    }

    #[test]
    fn round_trip_10000_random_configurations() {
        let c = Chain::er20_1780(0.104).unwrap();
        let ik = c.analytic_ik().unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut worst: Real = 0.0;
        for _ in 0..10_000 {
            let q = random_q(&mut rng, &c);
            let seed = random_q(&mut rng, &c);
            let target = c.fk(&q);
            let sols = ik.solve_all(&target, &seed).unwrap();
            // Four branches always; the back branches too when the wrist centre is near enough.
            assert!(
                sols.len() == 4 || sols.len() == 8,
                "{} branches",
                sols.len()
            );
            for s in sols.iter() {
                let e = pose_error(&c.fk(&s.q), &target);
                worst = worst.max(e.fixed_rows::<3>(0).norm());
                assert!(
                    e.fixed_rows::<3>(0).norm() < 1e-10,
                    "branch {:?} residual {e}",
                    s.branch
                );
                assert!(
                    e.fixed_rows::<3>(3).norm() < 1e-9,
                    "branch {:?} rotation residual {e}",
                    s.branch
                );
            }
            assert!(
                sols.iter().any(|s| same_angles(&s.q, &q, 1e-7)),
                "q = {q} not among {:?}",
                sols.as_slice()
            );
        }
        assert!(worst < 1e-10, "worst residual {worst}");
    }

    #[test]
    fn nearest_returns_seed_branch_and_honours_copies() {
        let c = Chain::er20_1780(0.104).unwrap();
        let ik = c.analytic_ik().unwrap();
        let q = JointVec::new(0.3, -0.5, 0.9, 2.5, 0.8, -5.5);
        let s = ik
            .solve_nearest(&c.fk(&q), &(q + JointVec::repeat(0.01)))
            .unwrap();
        assert!((s.q - q).norm() < 1e-9, "{} vs {}", s.q, q);
        // Seeded far away, q6 takes the other 2π copy.
        let s = ik
            .solve_nearest(&c.fk(&q), &JointVec::new(0.3, -0.5, 0.9, 2.5, 0.8, 1.0))
            .unwrap();
        assert!((s.q[5] - (q[5] + TAU)).abs() < 1e-9);
    }

    #[test]
    fn wrist_singularity_keeps_seed_q4() {
        let c = Chain::er20_1780(0.104).unwrap();
        let ik = c.analytic_ik().unwrap();
        let q = JointVec::new(0.2, -0.3, 0.4, 0.7, 0.0, -0.2);
        let seed = JointVec::new(0.2, -0.3, 0.4, 0.1, 0.0, 0.0);
        let target = c.fk(&q);
        let s = ik.solve_nearest(&target, &seed).unwrap();
        assert!((s.q[3] - 0.1).abs() < 1e-12);
        assert!(pose_error(&c.fk(&s.q), &target).norm() < 1e-10);
        assert!((s.q[3] + s.q[5] - (q[3] + q[5])).abs() < 1e-9);
    }

    #[test]
    fn shoulder_singularity_keeps_seed_q1() {
        let c = Chain::er20_1780(0.104).unwrap();
        let ik = c.analytic_ik().unwrap();
        // Wrist centre on the base axis: flange pointing down, 0.104 above the centre.
        let target = pose_from_tu(Vec3::new(0.0, 0.0, 1.6 + 0.104), Vec3::new(0.0, 0.0, 0.0));
        let seed = JointVec::new(0.5, 0.0, 0.0, 0.0, 0.5, 0.0);
        for s in ik.solve_all(&target, &seed).unwrap().iter() {
            assert!(pose_error(&c.fk(&s.q), &target).norm() < 1e-10, "{:?}", s);
        }
        let s = ik.solve_nearest(&target, &seed).unwrap();
        assert!((s.q[0] - 0.5).abs() < 1e-12);
    }

    #[test]
    fn elbow_singularity_stretched_arm() {
        let c = Chain::er20_1780(0.104).unwrap();
        let ik = c.analytic_ik().unwrap();
        // θ3 = φ: forearm in line with the upper arm.
        let phi = 0.78f64.atan2(0.14);
        let q = JointVec::new(0.1, -0.2, phi, 0.3, 0.6, 0.1);
        let target = c.fk(&q);
        let sols = ik.solve_all(&target, &q).unwrap();
        for s in sols.iter() {
            assert!(pose_error(&c.fk(&s.q), &target).norm() < 1e-7, "{:?}", s);
        }
        assert!(sols.iter().any(|s| same_angles(&s.q, &q, 1e-6)));
    }

    #[test]
    fn unreachable_targets_are_typed() {
        let c = Chain::er20_1780(0.104).unwrap();
        let ik = c.analytic_ik().unwrap();
        let far = pose_from_tu(Vec3::new(3.0, 0.0, 1.0), Vec3::zeros());
        assert!(matches!(
            ik.solve_all(&far, &JointVec::zeros()),
            Err(Error::Unreachable(Unreachable::TooFar { .. }))
        ));
        let nan = pose_from_tu(Vec3::new(f64::NAN, 0.0, 1.0), Vec3::zeros());
        assert!(matches!(
            ik.solve_all(&nan, &JointVec::zeros()),
            Err(Error::NonFinite { .. })
        ));
        // Geometrically reachable, but the folded elbow needs q3 below its −80° limit: the
        // flange pointing down 0.3 m above the base.
        let folded = pose_from_tu(Vec3::new(0.0, 0.0, 0.3), Vec3::new(PI, 0.0, 0.0));
        match ik.solve_nearest(&folded, &JointVec::zeros()) {
            Err(Error::OutOfLimits { joint: 3, .. }) => {}
            other => panic!("expected joint 3 out of limits, got {other:?}"),
        }
    }

    #[test]
    fn other_geometry_is_refused() {
        let c = Chain::er20_1780(0.104).unwrap();
        let mut rows = *c.dh().unwrap();
        rows[3].alpha = FRAC_PI_2; // the paper's uncorrected table
        let bad = Chain::from_dh("paper", rows, c.limits()).unwrap();
        assert!(matches!(
            bad.analytic_ik(),
            Err(Error::AnalyticIkUnsupported(_))
        ));
    }
}
