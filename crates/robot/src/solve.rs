//! One entry point for "which joints reach this pose": the closed-form solver of [`crate::ik`]
//! where the arm's geometry allows it, else Levenberg–Marquardt ([`crate::ik_numeric`]), with
//! each solution's residual against the target.
//!
//! Residuals follow [`crate::math::pose_error`]: the position residual is `‖p* − p(q)‖` (m), the
//! orientation residual the angle of `R* R(q)ᵀ` (rad).

use crate::Chain;
use crate::error::Result;
use crate::ik::Branch;
use crate::ik_numeric::NumericIk;
use crate::math::{JointVec, Pose, pose_error};
use serde::Serialize;

/// The solver [`solve_pose`] used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Solver {
    /// Closed form (Pieper's decoupling).
    Analytic,
    /// Damped Gauss–Newton from the seed.
    LevenbergMarquardt,
}

impl Solver {
    /// Its name in reports (`analytic`, `levenberg-marquardt`).
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Analytic => "analytic",
            Self::LevenbergMarquardt => "levenberg-marquardt",
        }
    }
}

/// One solution with its residual.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseSolution {
    /// Joint positions (rad).
    pub q: JointVec,
    /// The analytic branch, when the closed form found it.
    pub branch: Option<Branch>,
    /// Whether every joint lies within its limits.
    pub within_limits: bool,
    /// `‖p* − p(q)‖` (m).
    pub position_residual: f64,
    /// Angle of `R* R(q)ᵀ` (rad).
    pub orientation_residual: f64,
}

/// The joints placing the flange at `target`: every analytic solution (`all`), or the one
/// nearest `seed`; `numeric` (or an arm without a closed form) uses Levenberg–Marquardt from
/// `seed`. Errors are the solvers' (unreachable pose, non-finite input, no convergence).
pub fn solve_pose(
    chain: &Chain,
    target: &Pose,
    seed: &JointVec,
    all: bool,
    numeric: bool,
) -> Result<(Solver, Vec<PoseSolution>)> {
    let with_residual = |q: &JointVec, branch, within_limits| {
        let e = pose_error(&chain.fk(q), target);
        PoseSolution {
            q: *q,
            branch,
            within_limits,
            position_residual: e.fixed_rows::<3>(0).norm(),
            orientation_residual: e.fixed_rows::<3>(3).norm(),
        }
    };
    let analytic = if numeric {
        None
    } else {
        chain.analytic_ik().ok()
    };
    Ok(match analytic {
        Some(ik) if all => (
            Solver::Analytic,
            ik.solve_all(target, seed)?
                .iter()
                .map(|s| with_residual(&s.q, Some(s.branch), s.within_limits))
                .collect(),
        ),
        Some(ik) => {
            let s = ik.solve_nearest(target, seed)?;
            (
                Solver::Analytic,
                vec![with_residual(&s.q, Some(s.branch), s.within_limits)],
            )
        }
        None => {
            let s = NumericIk::default().solve(chain, target, seed)?;
            (
                Solver::LevenbergMarquardt,
                vec![with_residual(
                    &s.q,
                    None,
                    chain.check_configuration(&s.q).is_ok(),
                )],
            )
        }
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn both_solvers_reach_a_reachable_pose() {
        let chain = Chain::er20_1780(0.104).unwrap();
        let q = JointVec::new(0.3, -0.4, 0.5, 0.2, 0.8, -0.3);
        let target = chain.fk(&q);
        let (solver, all) = solve_pose(&chain, &target, &q, true, false).unwrap();
        assert_eq!(solver, Solver::Analytic);
        assert!(all.len() >= 2);
        assert!(
            all.iter()
                .all(|s| s.position_residual < 1e-9 && s.orientation_residual < 1e-9)
        );
        let (_, near) = solve_pose(&chain, &target, &q, false, false).unwrap();
        assert!(
            (near[0].q - q).amax() < 1e-9,
            "the nearest is the seed's own"
        );
        let seed = q + JointVec::repeat(0.05);
        let (solver, num) = solve_pose(&chain, &target, &seed, false, true).unwrap();
        assert_eq!(solver.name(), "levenberg-marquardt");
        assert!(num[0].position_residual < 1e-9 && num[0].within_limits);
        let far = Pose::translation(10.0, 0.0, 0.0);
        assert!(solve_pose(&chain, &far, &q, false, false).is_err());
    }
}
