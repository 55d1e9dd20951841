//! Serial chains of six revolute joints: the robot model every other crate drives.
//!
//! A chain is stored in one general form that both standard DH tables and URDF files map onto
//! exactly:
//!
//! `b_m_e(q) = base · Π_{i=1..6} [ Rot(axis_i, q_i + offset_i) · after_i ]`
//!
//! For a standard DH row `(d, a, α, offset)`, `axis = z` and `after = Tz(d) · Tx(a) · Rx(α)`, so the
//! partial product up to joint `i` is exactly DH frame `i` (Corke, *Robotics, Vision and Control*,
//! §7.1). A URDF joint's origin is the `after` of the joint before it (and the chain's `base` for
//! the first joint). The flange frame `e` is frame 6; the tool `t` and the camera `c` hang off it
//! as fixed transforms `e_m_t`, `e_m_c`.
//!
//! # The ER20-1780 preset and its correction
//!
//! The paper's Table 4 (Hao et al., *Electronics* 2024, 13, 3487) lists, per joint,
//! `d = [0.5, 0, 0, 0.78, 0, 0.104]`, `a = [0.2, 0.79, 0.14, 0, 0, 0]`,
//! `α = [π/2, 0, π/2, π/2, π/2, 0]`, `offset = [0, π/2, 0, 0, 0, 0]`. As printed, α4 = +π/2 folds the
//! wrist back into the forearm at q = 0 (joints 4 and 6 no longer meet the usual wrist layout). We
//! use **α4 = −π/2**, which gives the straight ESTUN wrist: the flange sits at (1.084, 0, 1.430) m
//! for q = 0, the wrist centre reaches 1.7825 m, and joints 4-5-6 form the Z-Y-Z spherical wrist
//! the analytic solver expects. `d6` stays a parameter: 0.104 m in the paper, 0.124 m to the
//! manufacturer's URDF flange.
//!
//! Joint limits (in these DH joint senses, which are the manufacturer's URDF senses negated), in
//! degrees: q1 ±180, q2 −160…+95, q3 −80…+170, q4 ±180, q5 ±140, q6 ±360; speeds
//! 185, 185, 210, 480, 410, 705 °/s; accelerations 1000, 900, 1350, 3000, 2100, 4600 °/s².

use crate::error::{Error, Result};
use crate::math::{JointVec, Pose, Real, Vec3, check_finite};
use nalgebra::{Translation3, Unit, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use std::f64::consts::FRAC_PI_2;

/// Number of joints of every vservo chain.
pub const DOF: usize = 6;

/// Limits of one joint. Position bounds may be infinite (continuous joints).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct JointLimits {
    /// Lower position bound (rad).
    pub min: Real,
    /// Upper position bound (rad), `> min`.
    pub max: Real,
    /// Maximum |velocity| (rad/s), `> 0`.
    pub max_velocity: Real,
    /// Maximum |acceleration| (rad/s²), `> 0`; infinite when the source gives none (URDF).
    pub max_acceleration: Real,
}

impl JointLimits {
    /// Limits from degrees, as data sheets give them.
    #[must_use]
    pub fn from_deg(min: Real, max: Real, velocity: Real, acceleration: Real) -> Self {
        Self {
            min: min.to_radians(),
            max: max.to_radians(),
            max_velocity: velocity.to_radians(),
            max_acceleration: acceleration.to_radians(),
        }
    }

    fn validate(&self, joint: usize) -> Result<()> {
        let bad = |m: String| Err(Error::InvalidModel(format!("joint {joint}: {m}")));
        if self.min.is_nan() || self.max.is_nan() || self.min >= self.max {
            return bad(format!(
                "position limits [{}, {}] are not an interval",
                self.min, self.max
            ));
        }
        if self.max_velocity.is_nan() || self.max_velocity <= 0.0 {
            return bad(format!(
                "velocity limit {} rad/s must be positive",
                self.max_velocity
            ));
        }
        if self.max_acceleration.is_nan() || self.max_acceleration <= 0.0 {
            return bad(format!(
                "acceleration limit {} rad/s² must be positive",
                self.max_acceleration
            ));
        }
        Ok(())
    }

    /// Whether `q` (rad) lies within `[min, max]`.
    #[must_use]
    pub fn contains(&self, q: Real) -> bool {
        q >= self.min && q <= self.max
    }
}

/// One row of a standard Denavit–Hartenberg table: `A_i = Rz(q + offset) · Tz(d) · Tx(a) · Rx(α)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DhRow {
    /// Link offset along the previous z (m).
    pub d: Real,
    /// Link length along the new x (m).
    pub a: Real,
    /// Link twist about the new x (rad).
    pub alpha: Real,
    /// Joint angle offset added to q (rad).
    pub offset: Real,
}

impl DhRow {
    /// The fixed part `Tz(d) · Tx(a) · Rx(α)` of the row.
    #[must_use]
    pub fn after(&self) -> Pose {
        Pose::from_parts(
            Translation3::new(self.a, 0.0, self.d),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), self.alpha),
        )
    }
}

/// One revolute joint in the chain's general form.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    /// Joint name (URDF name, or `joint_i`).
    pub name: String,
    /// Rotation axis in the frame just before the joint.
    pub axis: Unit<Vec3>,
    /// Angle added to q before rotating (rad).
    pub offset: Real,
    /// Fixed transform from the rotated joint frame to the next joint frame (frame i).
    pub after: Pose,
    /// Joint limits.
    pub limits: JointLimits,
}

/// A serial chain of six revolute joints with a tool and an eye-in-hand camera on its flange.
#[derive(Debug, Clone, PartialEq)]
pub struct Chain {
    name: String,
    base: Pose,
    joints: [Joint; DOF],
    e_m_t: Pose,
    e_m_c: Pose,
    dh: Option<[DhRow; DOF]>,
    /// Precomputed `(cos α, sin α, a, d, offset)` of the DH rows, for the FK fast path.
    dh_consts: Option<[DhConst; DOF]>,
}

/// A DH row with `cos α`, `sin α` precomputed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct DhConst {
    pub cos_alpha: Real,
    pub sin_alpha: Real,
    pub a: Real,
    pub d: Real,
    pub offset: Real,
}

/// The default flange-to-camera mount of the presets: 8 cm along the flange's x, 4 cm forward
/// along its z, optical axis (camera z) along the flange's z.
#[must_use]
pub fn default_e_m_c() -> Pose {
    Pose::translation(0.08, 0.0, 0.04)
}

impl Chain {
    /// A chain from a standard DH table with per-joint limits. Base, tool and camera are
    /// identity except the camera, at [`default_e_m_c`].
    pub fn from_dh(name: &str, rows: [DhRow; DOF], limits: [JointLimits; DOF]) -> Result<Self> {
        for (i, r) in rows.iter().enumerate() {
            if ![r.d, r.a, r.alpha, r.offset].iter().all(|v| v.is_finite()) {
                return Err(Error::InvalidModel(format!(
                    "DH row {} has a non-finite entry",
                    i + 1
                )));
            }
        }
        let joints = std::array::from_fn(|i| Joint {
            name: format!("joint_{}", i + 1),
            axis: Vector3::z_axis(),
            offset: rows[i].offset,
            after: rows[i].after(),
            limits: limits[i],
        });
        let mut chain = Self::from_joints(name, Pose::identity(), joints)?;
        chain.dh = Some(rows);
        chain.dh_consts = Some(rows.map(|r| DhConst {
            cos_alpha: r.alpha.cos(),
            sin_alpha: r.alpha.sin(),
            a: r.a,
            d: r.d,
            offset: r.offset,
        }));
        Ok(chain)
    }

    /// A chain from joints in the general form (see the module doc).
    pub fn from_joints(name: &str, base: Pose, joints: [Joint; DOF]) -> Result<Self> {
        for (i, j) in joints.iter().enumerate() {
            j.limits.validate(i + 1)?;
            if !(j.offset.is_finite() && j.axis.iter().all(|v| v.is_finite())) {
                return Err(Error::InvalidModel(format!(
                    "joint {} has a non-finite axis or offset",
                    i + 1
                )));
            }
        }
        Ok(Self {
            name: name.to_owned(),
            base,
            joints,
            e_m_t: Pose::identity(),
            e_m_c: default_e_m_c(),
            dh: None,
            dh_consts: None,
        })
    }

    /// The ESTUN ER20-1780 of the paper's Table 4, with the α4 correction (module doc) and the
    /// flange offset `d6` (m): 0.104 in the paper, 0.124 in the manufacturer's URDF.
    pub fn er20_1780(d6: Real) -> Result<Self> {
        if !(d6.is_finite() && d6 >= 0.0) {
            return Err(Error::InvalidModel(format!(
                "d6 = {d6} m must be finite and non-negative"
            )));
        }
        let row = |d, a, alpha, offset| DhRow {
            d,
            a,
            alpha,
            offset,
        };
        let rows = [
            row(0.5, 0.2, FRAC_PI_2, 0.0),
            row(0.0, 0.79, 0.0, FRAC_PI_2),
            row(0.0, 0.14, FRAC_PI_2, 0.0),
            row(0.78, 0.0, -FRAC_PI_2, 0.0),
            row(0.0, 0.0, FRAC_PI_2, 0.0),
            row(d6, 0.0, 0.0, 0.0),
        ];
        let l = JointLimits::from_deg;
        let limits = [
            l(-180.0, 180.0, 185.0, 1000.0),
            l(-160.0, 95.0, 185.0, 900.0),
            l(-80.0, 170.0, 210.0, 1350.0),
            l(-180.0, 180.0, 480.0, 3000.0),
            l(-140.0, 140.0, 410.0, 2100.0),
            l(-360.0, 360.0, 705.0, 4600.0),
        ];
        Self::from_dh("er20-1780", rows, limits)
    }

    /// Names of the built-in presets, for `--robot`.
    pub const PRESETS: &'static [&'static str] = &["er20-1780"];

    /// A preset by name (see [`Chain::PRESETS`]) with flange offset `d6` (m).
    pub fn preset(name: &str, d6: Real) -> Result<Self> {
        match name {
            "er20-1780" | "er20" => Self::er20_1780(d6),
            other => Err(Error::InvalidModel(format!(
                "unknown robot preset `{other}` (known: {})",
                Self::PRESETS.join(", ")
            ))),
        }
    }

    /// The arm `robot` names, as `--robot` takes it: a URDF file (a name ending in `.urdf`, or
    /// any existing file; `tip` names its flange link) or a preset with flange offset `d6` (m).
    ///
    /// # Errors
    /// The URDF's read and parse errors, or an unknown preset.
    pub fn load(robot: &str, d6: Real, tip: Option<&str>) -> Result<Self> {
        let path = std::path::Path::new(robot);
        if robot.ends_with(".urdf") || path.is_file() {
            Self::from_urdf_file(path, tip)
        } else {
            Self::preset(robot, d6)
        }
    }

    /// Replaces the flange-to-tool transform `e_m_t`.
    #[must_use]
    pub fn with_tool(mut self, e_m_t: Pose) -> Self {
        self.e_m_t = e_m_t;
        self
    }

    /// Replaces the flange-to-camera transform `e_m_c` (eye-in-hand mount).
    #[must_use]
    pub fn with_camera(mut self, e_m_c: Pose) -> Self {
        self.e_m_c = e_m_c;
        self
    }

    /// Replaces the pose of the base in the world, `w_m_b`, which all FK results include.
    #[must_use]
    pub fn with_base(mut self, base: Pose) -> Self {
        self.base = base;
        self
    }

    /// The chain's name.
    #[must_use]
    pub fn name(&self) -> &str {
        &self.name
    }
    /// The base transform (first joint frame before its rotation).
    #[must_use]
    pub fn base(&self) -> &Pose {
        &self.base
    }
    /// The joints, base to flange.
    #[must_use]
    pub fn joints(&self) -> &[Joint; DOF] {
        &self.joints
    }
    /// The flange-to-tool transform `e_m_t`.
    #[must_use]
    pub fn e_m_t(&self) -> &Pose {
        &self.e_m_t
    }
    /// The flange-to-camera transform `e_m_c`.
    #[must_use]
    pub fn e_m_c(&self) -> &Pose {
        &self.e_m_c
    }
    /// The DH table, when the chain was built from one.
    #[must_use]
    pub fn dh(&self) -> Option<&[DhRow; DOF]> {
        self.dh.as_ref()
    }

    pub(crate) fn dh_consts(&self) -> Option<&[DhConst; DOF]> {
        self.dh_consts.as_ref()
    }

    /// The joint limits, base to flange.
    #[must_use]
    pub fn limits(&self) -> [JointLimits; DOF] {
        std::array::from_fn(|i| self.joints[i].limits)
    }

    /// Checks that `q` is finite and within the position limits.
    pub fn check_configuration(&self, q: &JointVec) -> Result<()> {
        check_finite("joint", q.as_slice())?;
        for (i, (&v, j)) in q.iter().zip(&self.joints).enumerate() {
            if !j.limits.contains(v) {
                return Err(Error::JointOutOfLimits {
                    joint: i + 1,
                    value: v,
                    min: j.limits.min,
                    max: j.limits.max,
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn er20_limits_in_radians() {
        let c = Chain::er20_1780(0.104).unwrap();
        let l = c.limits();
        assert!((l[1].min - (-160f64).to_radians()).abs() < 1e-15);
        assert!((l[5].max_acceleration - 4600f64.to_radians()).abs() < 1e-12);
    }

    #[test]
    fn bad_models_are_rejected() {
        assert!(Chain::er20_1780(f64::NAN).is_err());
        let c = Chain::er20_1780(0.104).unwrap();
        let mut joints = c.joints().clone();
        joints[2].limits.max_velocity = 0.0;
        let err = Chain::from_joints("x", Pose::identity(), joints).unwrap_err();
        assert!(err.to_string().contains("joint 3"), "{err}");
        assert!(
            Chain::preset("ur5", 0.1)
                .unwrap_err()
                .to_string()
                .contains("er20-1780")
        );
    }

    #[test]
    fn configuration_check_names_joint() {
        let c = Chain::er20_1780(0.104).unwrap();
        let mut q = JointVec::zeros();
        q[2] = -2.0;
        let e = c.check_configuration(&q).unwrap_err();
        assert!(matches!(e, Error::JointOutOfLimits { joint: 3, .. }), "{e}");
        q[2] = f64::NAN;
        assert!(matches!(
            c.check_configuration(&q),
            Err(Error::NonFinite { index: 3, .. })
        ));
    }
}
