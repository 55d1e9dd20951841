//! Random waypoints from the reachable workspace, on one consistent IK branch.
//!
//! A waypoint is drawn as a flange pose `b_m_e` in the base frame:
//! - position in a cylindrical sector about joint 1's axis: radius `ρ` with `ρ²` uniform in
//!   `[ρ_min², ρ_max²]` (uniform over the annulus), azimuth `φ` and height `z` uniform (m, rad);
//! - orientation "tool pointing down, tilted": `b_r_e = Rot(n, θ) · Rx(π) · Rz(ψ)` with `ψ`
//!   uniform in `[−π, π)`, the tilt axis `n` horizontal with uniform direction, and
//!   `θ = θ_max √u` (uniform over the spherical cap, small-angle).
//!
//! The start is solved by the analytic IK nearest the `home` configuration, and its
//! [`Branch`] (shoulder, elbow, wrist) is kept for the vias and the end, each solved nearest the
//! previous waypoint. A draw is rejected and redrawn when no branch reaches the pose
//! (`unreachable`), when the start's branch needs a joint beyond its limits or no within-limits
//! start exists (`out_of_limits`), or when the Jacobian's condition number exceeds
//! `max_condition` (`near_singular`); every rejection is counted in [`Rejections`].

use crate::error::{Error, Result};
use nalgebra::{Unit, UnitQuaternion, Vector3};
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use vservo_robot::ik::AnalyticIk;
use vservo_robot::math::{JointVec, Pose, Real, Vec3};
use vservo_robot::{Branch, Chain, DOF, IkSolution};

/// Where and how waypoints are drawn (module doc). Lengths in m, angles in rad.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct WaypointConfig {
    /// Flange distance from joint 1's axis `[ρ_min, ρ_max]` (m, default `[0.7, 1.6]`).
    pub radius: [Real; 2],
    /// Flange height range (m, default `[0.2, 1.6]`).
    pub height: [Real; 2],
    /// Azimuth range about the base z axis (rad, default `[−π, π]`).
    pub azimuth: [Real; 2],
    /// Largest tilt of the flange z axis from straight down, in `[0, π]` (rad, default 0.5).
    pub max_tilt: Real,
    /// Largest accepted condition number of the base Jacobian, `> 1` (default 1000).
    pub max_condition: Real,
    /// Draws allowed per trajectory before giving up, ≥ 1 (default 10 000).
    pub max_attempts: usize,
    /// Seed configuration of the start's IK (rad, default all zeros: upper arm vertical).
    pub home: [Real; DOF],
}

impl Default for WaypointConfig {
    fn default() -> Self {
        Self {
            radius: [0.7, 1.6],
            height: [0.2, 1.6],
            azimuth: [-PI, PI],
            max_tilt: 0.5,
            max_condition: 1000.0,
            max_attempts: 10_000,
            home: [0.0; DOF],
        }
    }
}

impl WaypointConfig {
    /// Checks every field's range.
    pub fn validate(&self) -> Result<()> {
        let bad = |name, value: Real, expected| {
            Err(Error::InvalidParameter {
                name,
                value,
                expected,
            })
        };
        for (name, [a, b]) in [
            ("radius", self.radius),
            ("height", self.height),
            ("azimuth", self.azimuth),
        ] {
            if !(a.is_finite() && b.is_finite() && a <= b) {
                return bad(name, b - a, "a finite range [min, max] with min ≤ max");
            }
        }
        if self.radius[0] < 0.0 {
            return bad("radius", self.radius[0], "non-negative");
        }
        if !(0.0..=PI).contains(&self.max_tilt) {
            return bad("max_tilt", self.max_tilt, "in [0, π]");
        }
        if self.max_condition.is_nan() || self.max_condition <= 1.0 {
            return bad("max_condition", self.max_condition, "greater than 1");
        }
        if self.max_attempts == 0 {
            return bad("max_attempts", 0.0, "at least 1");
        }
        Ok(crate::error::check_finite("home joint", &self.home)?)
    }
}

/// Counts of rejected draws, by reason (module doc).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Rejections {
    /// No IK branch reaches the pose.
    pub unreachable: usize,
    /// The start's branch (or every start solution) violates a joint position limit.
    pub out_of_limits: usize,
    /// Condition number above `max_condition`.
    pub near_singular: usize,
    /// The 3-5-3 path through otherwise good waypoints leaves the position limits (quintic
    /// overshoot at the equal split); the whole set is redrawn.
    pub path_out_of_limits: usize,
}

impl Rejections {
    /// Total rejections.
    #[must_use]
    pub fn total(&self) -> usize {
        self.unreachable + self.out_of_limits + self.near_singular + self.path_out_of_limits
    }
    /// Adds another count.
    pub fn add(&mut self, o: &Self) {
        self.unreachable += o.unreachable;
        self.out_of_limits += o.out_of_limits;
        self.near_singular += o.near_singular;
        self.path_out_of_limits += o.path_out_of_limits;
    }
}

/// Four waypoints on one IK branch.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Waypoints {
    /// Joint positions of start, via 1, via 2, end (rad).
    pub q: [JointVec; 4],
    /// Their flange poses `b_m_e`.
    pub b_m_e: [Pose; 4],
    /// The branch they share (the start's).
    pub branch: Branch,
}

impl Waypoints {
    /// Flange positions in the base frame (m).
    #[must_use]
    pub fn positions(&self) -> [Vec3; 4] {
        self.b_m_e.map(|p| p.translation.vector)
    }
}

/// Draws one flange pose (module doc).
#[must_use]
pub fn draw_pose<R: Rng + ?Sized>(cfg: &WaypointConfig, rng: &mut R) -> Pose {
    let u = |rng: &mut R, [a, b]: [Real; 2]| if a < b { rng.random_range(a..b) } else { a };
    let rho = u(rng, [cfg.radius[0].powi(2), cfg.radius[1].powi(2)]).sqrt();
    let phi = u(rng, cfg.azimuth);
    let z = u(rng, cfg.height);
    let psi = u(rng, [-PI, PI]);
    let dir = u(rng, [-PI, PI]);
    let theta = cfg.max_tilt * rng.random::<Real>().sqrt();
    let n = Unit::new_unchecked(Vector3::new(dir.cos(), dir.sin(), 0.0));
    let r = UnitQuaternion::from_axis_angle(&n, theta)
        * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI)
        * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), psi);
    Pose::from_parts(
        nalgebra::Translation3::new(rho * phi.cos(), rho * phi.sin(), z),
        r,
    )
}

/// Why one pose was refused.
enum Refusal {
    Unreachable(vservo_robot::Error),
    OutOfLimits(vservo_robot::Error),
    OtherBranch,
    Singular,
}

/// Solves `pose` on `branch` (or, for the start, `None`: nearest `seed` within limits).
fn solve(
    chain: &Chain,
    ik: &AnalyticIk,
    pose: &Pose,
    seed: &JointVec,
    branch: Option<Branch>,
    max_condition: Real,
) -> std::result::Result<IkSolution, Refusal> {
    let sol = match branch {
        None => ik.solve_nearest(pose, seed).map_err(|e| match e {
            vservo_robot::Error::OutOfLimits { .. } => Refusal::OutOfLimits(e),
            e => Refusal::Unreachable(e),
        })?,
        Some(b) => {
            let all = ik.solve_all(pose, seed).map_err(Refusal::Unreachable)?;
            let same = all.iter().find(|s| s.branch == b).copied();
            match same {
                Some(s) if s.within_limits => s,
                Some(_) => return Err(Refusal::OtherBranch),
                None => return Err(Refusal::OtherBranch),
            }
        }
    };
    let k = chain.condition_number(&sol.q);
    if k.is_nan() || k > max_condition {
        return Err(Refusal::Singular);
    }
    Ok(sol)
}

/// Draws start, vias and end (module doc), redrawing refused poses and counting them; fails with
/// [`Error::TooManyRejections`] after `max_attempts` draws. `trajectory` only labels the error.
pub fn draw<R: Rng + ?Sized>(
    chain: &Chain,
    ik: &AnalyticIk,
    cfg: &WaypointConfig,
    rng: &mut R,
    rejections: &mut Rejections,
    trajectory: usize,
) -> Result<Waypoints> {
    let home = JointVec::from_row_slice(&cfg.home);
    let mut attempts = 0;
    let mut q = [JointVec::zeros(); 4];
    let mut poses = [Pose::identity(); 4];
    let mut branch = None;
    let mut k = 0;
    while k < 4 {
        if attempts >= cfg.max_attempts {
            return Err(Error::TooManyRejections {
                trajectory,
                attempts,
            });
        }
        attempts += 1;
        let pose = draw_pose(cfg, rng);
        let seed = if k == 0 { home } else { q[k - 1] };
        match solve(chain, ik, &pose, &seed, branch, cfg.max_condition) {
            Ok(s) => {
                q[k] = s.q;
                poses[k] = pose;
                branch = Some(s.branch);
                k += 1;
            }
            Err(Refusal::Unreachable(_)) => rejections.unreachable += 1,
            Err(Refusal::OutOfLimits(_) | Refusal::OtherBranch) => rejections.out_of_limits += 1,
            Err(Refusal::Singular) => rejections.near_singular += 1,
        }
    }
    Ok(Waypoints {
        q,
        b_m_e: poses,
        branch: branch.map_or(
            Branch {
                shoulder: vservo_robot::ik::Shoulder::Front,
                elbow: vservo_robot::ik::Elbow::Up,
                wrist: vservo_robot::ik::Wrist::NoFlip,
            },
            |b| b,
        ),
    })
}

/// Solves four given flange poses on the start's branch (start nearest `home`), with typed
/// errors naming the waypoint: [`Error::Unreachable`] or [`Error::BranchUnavailable`]; a
/// near-singular waypoint is accepted here (the caller chose it).
pub fn from_poses(chain: &Chain, poses: &[Pose; 4], home: &JointVec) -> Result<Waypoints> {
    let ik = chain.analytic_ik()?;
    let mut q = [JointVec::zeros(); 4];
    let mut branch = None;
    for (k, pose) in poses.iter().enumerate() {
        let seed = if k == 0 { *home } else { q[k - 1] };
        match solve(chain, &ik, pose, &seed, branch, Real::INFINITY) {
            Ok(s) => {
                q[k] = s.q;
                branch = Some(s.branch);
            }
            Err(Refusal::Unreachable(source) | Refusal::OutOfLimits(source)) => {
                return Err(Error::Unreachable {
                    waypoint: k,
                    source,
                });
            }
            Err(Refusal::OtherBranch | Refusal::Singular) => {
                return Err(Error::BranchUnavailable { waypoint: k });
            }
        }
    }
    let Some(branch) = branch else {
        return Err(Error::BranchUnavailable { waypoint: 0 });
    };
    Ok(Waypoints {
        q,
        b_m_e: *poses,
        branch,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn draws_reach_their_poses_on_one_branch() {
        let chain = Chain::er20_1780(0.104).unwrap();
        let ik = chain.analytic_ik().unwrap();
        let cfg = WaypointConfig::default();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut rej = Rejections::default();
        for t in 0..50 {
            let w = draw(&chain, &ik, &cfg, &mut rng, &mut rej, t).unwrap();
            for k in 0..4 {
                let fk = chain.fk(&w.q[k]);
                assert!((fk.translation.vector - w.b_m_e[k].translation.vector).norm() < 1e-9);
                assert!(chain.check_configuration(&w.q[k]).is_ok());
                assert!(chain.condition_number(&w.q[k]) <= cfg.max_condition);
            }
        }
        eprintln!("rejections: {rej:?}");
    }

    #[test]
    fn unreachable_given_pose_is_a_typed_error() {
        let chain = Chain::er20_1780(0.104).unwrap();
        let good = chain.fk(&JointVec::new(0.1, 0.2, 0.3, 0.4, 0.5, 0.6));
        let far = Pose::translation(5.0, 0.0, 1.0);
        let err = from_poses(&chain, &[good, good, far, good], &JointVec::zeros()).unwrap_err();
        assert!(
            matches!(err, Error::Unreachable { waypoint: 2, .. }),
            "{err}"
        );
        assert!(err.to_string().contains("waypoint 2"));
        let ok = from_poses(&chain, &[good; 4], &JointVec::zeros()).unwrap();
        assert!((ok.q[3] - ok.q[0]).norm() < 1e-9);
        let bad = WaypointConfig {
            max_tilt: Real::NAN,
            ..WaypointConfig::default()
        };
        assert!(bad.validate().is_err());
    }
}
