//! Numeric inverse kinematics for any chain: Levenberg–Marquardt on the pose error.
//!
//! With `e(q) = (p* − p(q), θu(R* R(q)ᵀ))` in the base frame and `J` the base-frame geometric
//! Jacobian, each step solves the damped normal equations
//!
//! `(Jᵀ J + λ diag(Jᵀ J) + λ₀ I) Δq = Jᵀ e`
//!
//! accepts `q + Δq` (clamped into the joint limits) when it lowers `‖e‖²`, then divides λ by 10,
//! and otherwise multiplies λ by 10 (Marquardt 1963; Corke, *RVC* §8.2.2). λ → 0 gives
//! Gauss–Newton near the solution, large λ a short gradient step near singularities, so the
//! solver never divides by a vanishing singular value.

use crate::chain::{Chain, DOF};
use crate::error::{Error, Result};
use crate::math::{JointVec, Pose, Real, check_pose, pose_error};
use nalgebra::Matrix6;

/// Settings of the numeric solver.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct NumericIk {
    /// Iteration cap. Default 200.
    pub max_iterations: usize,
    /// Position tolerance (m). Default 1e-12.
    pub position_tolerance: Real,
    /// Orientation tolerance (rad). Default 1e-12.
    pub orientation_tolerance: Real,
    /// Initial Marquardt damping λ. Default 1e-3.
    pub initial_damping: Real,
    /// Keep every iterate within the joint limits. Default true.
    pub respect_limits: bool,
}

impl Default for NumericIk {
    fn default() -> Self {
        Self {
            max_iterations: 200,
            position_tolerance: 1e-12,
            orientation_tolerance: 1e-12,
            initial_damping: 1e-3,
            respect_limits: true,
        }
    }
}

/// The numeric solver's result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NumericSolution {
    /// Joint positions (rad).
    pub q: JointVec,
    /// Iterations used.
    pub iterations: usize,
    /// Final position residual (m).
    pub position_residual: Real,
    /// Final orientation residual (rad).
    pub orientation_residual: Real,
}

impl NumericIk {
    /// Solves `fk(q) = b_m_e` from `seed`; [`Error::NotConverged`] when the tolerances are not
    /// met within the iteration cap.
    pub fn solve(&self, chain: &Chain, b_m_e: &Pose, seed: &JointVec) -> Result<NumericSolution> {
        check_pose(b_m_e)?;
        crate::math::check_finite("seed joint", seed.as_slice())?;
        let limits = chain.limits();
        let clamp = |mut q: JointVec| {
            if self.respect_limits {
                for i in 0..DOF {
                    q[i] = q[i].clamp(limits[i].min, limits[i].max);
                }
            }
            q
        };
        let mut q = clamp(*seed);
        let (t, mut j) = chain.fk_jacobian(&q);
        let mut e = pose_error(&t, b_m_e);
        let mut cost = e.norm_squared();
        let mut lambda = self.initial_damping;
        let done = |e: &crate::math::Twist| {
            e.fixed_rows::<3>(0).norm() <= self.position_tolerance
                && e.fixed_rows::<3>(3).norm() <= self.orientation_tolerance
        };
        for it in 0..self.max_iterations {
            if done(&e) {
                return Ok(self.result(q, it, &e));
            }
            let jtj = j.transpose() * j;
            let g = j.transpose() * e;
            let mut improved = false;
            while lambda < 1e12 {
                let a = jtj
                    + Matrix6::from_diagonal(&(jtj.diagonal() * lambda))
                    + Matrix6::identity() * (1e-12 * lambda);
                let Some(dq) = a.cholesky().map(|c| c.solve(&g)) else {
                    lambda *= 10.0;
                    continue;
                };
                let qn = clamp(q + dq);
                let (tn, jn) = chain.fk_jacobian(&qn);
                let en = pose_error(&tn, b_m_e);
                let cn = en.norm_squared();
                if cn < cost {
                    (q, j, e, cost) = (qn, jn, en, cn);
                    lambda = (lambda / 10.0).max(1e-12);
                    improved = true;
                    break;
                }
                lambda *= 10.0;
            }
            if !improved {
                break;
            }
        }
        if done(&e) {
            return Ok(self.result(q, self.max_iterations, &e));
        }
        Err(Error::NotConverged {
            iterations: self.max_iterations,
            position: e.fixed_rows::<3>(0).norm(),
            orientation: e.fixed_rows::<3>(3).norm(),
        })
    }

    fn result(&self, q: JointVec, iterations: usize, e: &crate::math::Twist) -> NumericSolution {
        NumericSolution {
            q,
            iterations,
            position_residual: e.fixed_rows::<3>(0).norm(),
            orientation_residual: e.fixed_rows::<3>(3).norm(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{Vec3, pose_from_tu};

    #[test]
    fn converges_from_a_nearby_seed() {
        let c = Chain::er20_1780(0.104).unwrap();
        let solver = NumericIk {
            position_tolerance: 1e-11,
            orientation_tolerance: 1e-11,
            ..Default::default()
        };
        for k in 0..50 {
            let x = k as f64 * 0.37;
            let q = JointVec::new(
                x.sin(),
                0.5 * x.cos() - 0.4,
                0.3 + 0.5 * (2.0 * x).sin(),
                x.cos(),
                0.4 + 0.6 * x.sin(),
                2.0 * x.cos(),
            );
            let seed = q + JointVec::repeat(0.15);
            let s = solver.solve(&c, &c.fk(&q), &seed).unwrap();
            assert!(
                s.position_residual < 1e-11 && s.orientation_residual < 1e-11,
                "{s:?}"
            );
        }
    }

    #[test]
    fn unreachable_reports_not_converged() {
        let c = Chain::er20_1780(0.104).unwrap();
        let target = pose_from_tu(Vec3::new(4.0, 0.0, 0.5), Vec3::zeros());
        let e = NumericIk::default()
            .solve(&c, &target, &JointVec::zeros())
            .unwrap_err();
        assert!(matches!(e, Error::NotConverged { .. }), "{e}");
        assert!(e.to_string().contains("residual"));
    }
}
