//! # vservo-robot
//!
//! Exact kinematics of six-joint serial arms, the base every vservo crate builds on: chains
//! from standard DH tables or URDF files ([`chain`], [`urdf`]), forward kinematics and geometric
//! Jacobians ([`kinematics`]), closed-form IK for spherical-wrist arms ([`ik`]) and a
//! Levenberg–Marquardt solver for any chain ([`ik_numeric`]), and the Monte Carlo workspace
//! ([`workspace`]). The preset is the ESTUN ER20-1780 of Hao et al., *Electronics* 2024, 13, 3487
//! (Table 4, with the α4 sign corrected: see [`chain`]).
//!
//! Conventions are in [`math`]: SI units, poses `a_m_b`, twists `(v, ω)`.

pub mod chain;
pub mod error;
pub mod ik;
pub mod ik_numeric;
pub mod kinematics;
pub mod math;
pub mod solve;
pub mod urdf;
pub mod workspace;

pub use chain::{Chain, DOF, DhRow, Joint, JointLimits};
pub use error::{Error, Result, Unreachable};
pub use ik::{AnalyticIk, Branch, IkSolution, IkSolutions};
pub use ik_numeric::{NumericIk, NumericSolution};
pub use kinematics::Frame;
pub use solve::{PoseSolution, Solver, solve_pose};
