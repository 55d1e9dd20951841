//! Forward kinematics, geometric Jacobians and dexterity measures.
//!
//! One pass over the joints (see [`crate::chain`] for the chain's form) gives every frame:
//! `T_i = T_{i−1} · Rot(axis_i, q_i + offset_i) · after_i`, `T_0 = base`. The geometric Jacobian
//! in the base frame, for the flange origin `p_e`, has column `i`
//!
//! `J_i = [ z_i × (p_e − p_i) ; z_i ]`
//!
//! where `z_i` is joint `i`'s axis and `p_i` a point on it, both in the base frame (Siciliano et
//! al., *Robotics*, §3.1). Rows are `vx vy vz ωx ωy ωz`, as in roboticstoolbox's `jacob0`.
//! Expressed in a frame `f` rigidly attached to the flange and taken at its origin,
//! `f_J = f_V_e · [[Rᵀ, 0], [0, Rᵀ]] · J` with `R = b_r_e` and `f_V_e` the twist transform of `f_m_e`
//! (roboticstoolbox's `jacobe` for `f = e`).

use crate::chain::{Chain, DOF};
use crate::math::{Jacobian, JointVec, Pose, Real, Vec3, twist_rotation, twist_transform};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector6};
use serde::{Deserialize, Serialize};

/// A frame rigidly attached to the flange.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, Hash)]
#[serde(rename_all = "lowercase")]
pub enum Frame {
    /// The flange, DH frame 6 (`e`).
    #[default]
    Flange,
    /// The tool centre point (`t`), at `e_m_t`.
    Tool,
    /// The eye-in-hand camera (`c`), at `e_m_c`; optical axis along its z.
    Camera,
}

impl Frame {
    /// The frame's name as the CLI and the JSON outputs spell it.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Frame::Flange => "flange",
            Frame::Tool => "tool",
            Frame::Camera => "camera",
        }
    }
}

impl Chain {
    /// One FK pass; `visit(i, R, p)` sees the frame just before joint `i` rotates (0-based), as
    /// a rotation matrix and an origin. DH chains take a fast path on 3×4 matrices:
    /// `R_i = R_{i−1} · Rz(θ) Rx(α)`, whose columns are `cθ x + sθ y`, `cα (−sθ x + cθ y) + sα z`,
    /// `sα (sθ x − cθ y) + cα z` for the columns `x, y, z` of `R_{i−1}`, and
    /// `p_i = p_{i−1} + a (cθ x + sθ y) + d z`.
    #[inline]
    fn pass(
        &self,
        q: &JointVec,
        mut visit: impl FnMut(usize, &Matrix3<Real>, &Vec3),
    ) -> (Matrix3<Real>, Vec3) {
        let base = self.base();
        let mut r: Matrix3<Real> = *base.rotation.to_rotation_matrix().matrix();
        let mut p = base.translation.vector;
        if let Some(dh) = self.dh_consts() {
            for (i, c) in dh.iter().enumerate() {
                visit(i, &r, &p);
                let (s, co) = (q[i] + c.offset).sin_cos();
                let (x, y, z) = (
                    r.column(0).into_owned(),
                    r.column(1).into_owned(),
                    r.column(2).into_owned(),
                );
                let nx = x * co + y * s;
                let ny = (y * co - x * s) * c.cos_alpha + z * c.sin_alpha;
                let nz = (x * s - y * co) * c.sin_alpha + z * c.cos_alpha;
                p += nx * c.a + z * c.d;
                r = Matrix3::from_columns(&[nx, ny, nz]);
            }
            return (r, p);
        }
        let mut t = *base;
        for (i, j) in self.joints().iter().enumerate() {
            let m = t.rotation.to_rotation_matrix();
            visit(i, m.matrix(), &t.translation.vector);
            t.rotation *= UnitQuaternion::from_axis_angle(&j.axis, q[i] + j.offset);
            t *= j.after;
        }
        r = *t.rotation.to_rotation_matrix().matrix();
        p = t.translation.vector;
        (r, p)
    }

    fn to_pose(r: &Matrix3<Real>, p: &Vec3) -> Pose {
        Pose::from_parts(
            (*p).into(),
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r)),
        )
    }

    /// The flange pose in the base frame, `b_m_e(q)`.
    #[must_use]
    pub fn fk(&self, q: &JointVec) -> Pose {
        let (r, p) = self.pass(q, |_, _, _| {});
        Self::to_pose(&r, &p)
    }

    /// The flange-to-`frame` transform.
    #[must_use]
    pub fn e_m(&self, frame: Frame) -> Pose {
        match frame {
            Frame::Flange => Pose::identity(),
            Frame::Tool => *self.e_m_t(),
            Frame::Camera => *self.e_m_c(),
        }
    }

    /// The pose of `frame` in the base frame.
    #[must_use]
    pub fn fk_frame(&self, q: &JointVec, frame: Frame) -> Pose {
        match frame {
            Frame::Flange => self.fk(q),
            _ => self.fk(q) * self.e_m(frame),
        }
    }

    /// Every link frame 1…6 in the base frame (frame 6 is the flange).
    #[must_use]
    pub fn fk_links(&self, q: &JointVec) -> [Pose; DOF] {
        let mut frames = [Pose::identity(); DOF];
        let (r, p) = self.pass(q, |i, r, p| {
            if i > 0 {
                frames[i - 1] = Self::to_pose(r, p);
            }
        });
        frames[DOF - 1] = Self::to_pose(&r, &p);
        frames
    }

    /// The flange pose and the geometric Jacobian in the base frame at the flange origin, from
    /// one pass.
    #[must_use]
    pub fn fk_jacobian(&self, q: &JointVec) -> (Pose, Jacobian) {
        let mut axes = [(Vec3::zeros(), Vec3::zeros()); DOF];
        let joints = self.joints();
        let (r, pe) = self.pass(q, |i, r, p| axes[i] = (r * joints[i].axis.into_inner(), *p));
        let mut jac = Jacobian::zeros();
        for (i, (z, p)) in axes.iter().enumerate() {
            let v = z.cross(&(pe - p));
            jac.set_column(i, &Vector6::new(v.x, v.y, v.z, z.x, z.y, z.z));
        }
        (Self::to_pose(&r, &pe), jac)
    }

    /// The geometric Jacobian in the base frame at the flange origin (roboticstoolbox `jacob0`).
    #[must_use]
    pub fn jacobian(&self, q: &JointVec) -> Jacobian {
        self.fk_jacobian(q).1
    }

    /// The Jacobian of `frame`, expressed in that frame and taken at its origin
    /// (`e_J` for the flange is roboticstoolbox `jacobe`; `c_J` drives eye-in-hand servoing).
    #[must_use]
    pub fn jacobian_local(&self, q: &JointVec, frame: Frame) -> Jacobian {
        let (b_m_e, j) = self.fk_jacobian(q);
        let e_j = twist_rotation(&b_m_e.rotation.inverse().to_rotation_matrix()) * j;
        match frame {
            Frame::Flange => e_j,
            _ => twist_transform(&self.e_m(frame).inverse()) * e_j,
        }
    }

    /// The Jacobian in the base frame taken at the origin of `frame` (same rows as
    /// [`Chain::jacobian`], linear part moved to that point).
    #[must_use]
    pub fn jacobian_base(&self, q: &JointVec, frame: Frame) -> Jacobian {
        let (b_m_e, mut j) = self.fk_jacobian(q);
        if frame != Frame::Flange {
            // v_f = v_e + ω × (p_f − p_e)
            let r = b_m_e.rotation * self.e_m(frame).translation.vector;
            for mut col in j.column_iter_mut() {
                let w = Vec3::new(col[3], col[4], col[5]);
                let dv = w.cross(&r);
                col[0] += dv.x;
                col[1] += dv.y;
                col[2] += dv.z;
            }
        }
        j
    }

    /// Yoshikawa's manipulability `√det(J Jᵀ) = |det J|` of the base-frame Jacobian
    /// (0 at a singularity).
    #[must_use]
    pub fn manipulability(&self, q: &JointVec) -> Real {
        self.jacobian(q).determinant().abs()
    }

    /// The 2-norm condition number `σ_max / σ_min` of the base-frame Jacobian (∞ at a
    /// singularity). Mixed units (m and rad): compare values of one arm only.
    #[must_use]
    pub fn condition_number(&self, q: &JointVec) -> Real {
        condition_number(&self.jacobian(q))
    }
}

/// `σ_max / σ_min` of a 6×6 matrix by SVD; `∞` when `σ_min` is 0.
#[must_use]
pub fn condition_number(j: &Jacobian) -> Real {
    let s = j.singular_values();
    let (mx, mn) = (s.max(), s.min());
    if mn <= 0.0 { Real::INFINITY } else { mx / mn }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::pose_from_tu;
    use approx::assert_relative_eq;

    fn er20() -> Chain {
        Chain::er20_1780(0.104).unwrap()
    }

    #[test]
    fn zero_pose_matches_the_corrected_table() {
        let p = er20().fk(&JointVec::zeros());
        assert_relative_eq!(
            p.translation.vector,
            Vec3::new(1.084, 0.0, 1.43),
            epsilon = 1e-12
        );
        // Straight wrist: the flange z points along base x.
        assert_relative_eq!(p.rotation * Vec3::z(), Vec3::x(), epsilon = 1e-12);
    }

    #[test]
    fn links_end_at_flange() {
        let q = JointVec::new(0.3, -0.4, 0.5, 1.0, -0.7, 2.0);
        let c = er20();
        let links = c.fk_links(&q);
        assert_relative_eq!(links[5], c.fk(&q), epsilon = 1e-15);
        // Frames 4 and 5 share the wrist centre (d5 = a5 = a4 = 0).
        assert_relative_eq!(
            links[3].translation.vector,
            links[4].translation.vector,
            epsilon = 1e-12
        );
    }

    /// Central differences of FK: linear part from positions, angular from R(q+h) R(q−h)ᵀ.
    fn numeric_jacobian(c: &Chain, q: &JointVec, frame: Frame) -> Jacobian {
        let h = 1e-6;
        let mut j = Jacobian::zeros();
        for i in 0..DOF {
            let mut qp = *q;
            let mut qm = *q;
            qp[i] += h;
            qm[i] -= h;
            let (tp, tm) = (c.fk_frame(&qp, frame), c.fk_frame(&qm, frame));
            let v = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
            let w = (tp.rotation * tm.rotation.inverse()).scaled_axis() / (2.0 * h);
            j.set_column(i, &Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z));
        }
        j
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let c = er20().with_tool(pose_from_tu(
            Vec3::new(0.0, 0.05, 0.2),
            Vec3::new(0.1, 0.2, 0.3),
        ));
        for k in 0..20 {
            let x = k as f64;
            let q = JointVec::new(
                (0.3 * x).sin(),
                0.5 * (0.7 * x).cos() - 0.3,
                0.4 * (1.3 * x).sin() + 0.3,
                2.0 * (0.9 * x).cos(),
                (1.7 * x).sin(),
                3.0 * (0.4 * x).sin(),
            );
            assert_relative_eq!(
                c.jacobian(&q),
                numeric_jacobian(&c, &q, Frame::Flange),
                epsilon = 1e-8
            );
            assert_relative_eq!(
                c.jacobian_base(&q, Frame::Tool),
                numeric_jacobian(&c, &q, Frame::Tool),
                epsilon = 1e-8
            );
            // Local Jacobians are the base ones rotated into the frame.
            for f in [Frame::Flange, Frame::Tool, Frame::Camera] {
                let r = c.fk_frame(&q, f).rotation.to_rotation_matrix();
                assert_relative_eq!(
                    twist_rotation(&r) * c.jacobian_local(&q, f),
                    c.jacobian_base(&q, f),
                    epsilon = 1e-12
                );
            }
        }
    }

    #[test]
    fn singular_at_straight_wrist() {
        let c = er20();
        let q = JointVec::new(0.1, 0.2, 0.3, 0.4, 0.0, 0.6);
        assert!(c.manipulability(&q) < 1e-12);
        assert!(c.condition_number(&q) > 1e12);
        let q = JointVec::new(0.1, 0.2, 0.3, 0.4, 0.5, 0.6);
        assert!(c.manipulability(&q) > 1e-3);
        assert!(c.condition_number(&q).is_finite());
    }
}
