//! The math vocabulary every vservo crate shares (after rapier's `math` module).
//!
//! Conventions, used throughout the workspace:
//! - SI units: metres, radians, seconds.
//! - A [`Pose`] is an element of SE(3), `a_m_b`: the pose of frame `b` expressed in frame `a`,
//!   so that chains cancel, `w_m_o = w_m_c * c_m_o`. Frames: `w` world, `b` robot base,
//!   `e` flange (end effector), `t` tool, `c` camera, `o` object, a `d` prefix for desired.
//! - A [`Twist`] is the 6-vector `(v, ω)`: linear velocity first, then angular velocity,
//!   both expressed in one frame (ViSP and roboticstoolbox order).
//! - A [`Jacobian`] maps joint velocities to a twist, rows `vx vy vz ωx ωy ωz`.
//! - Rotations written as a θu vector: axis `u` (unit) times angle `θ ∈ [0, π]`, as ViSP does.

use nalgebra::{
    Isometry3, Matrix3, Matrix6, Rotation3, Translation3, UnitQuaternion, Vector3, Vector6,
};

/// The scalar type: vservo computes in `f64` everywhere.
pub type Real = f64;
/// A rigid transform, an element of SE(3).
pub type Pose = Isometry3<Real>;
/// A spatial velocity `(v, ω)` (m/s, rad/s).
pub type Twist = Vector6<Real>;
/// Joint positions, velocities or accelerations of a 6-joint arm (rad, rad/s, rad/s²).
pub type JointVec = Vector6<Real>;
/// A 6×6 Jacobian: joint rates (rad/s) to a twist `(v, ω)`.
pub type Jacobian = Matrix6<Real>;
/// A 3-vector (m, or rad for θu).
pub type Vec3 = Vector3<Real>;

/// Builds a pose from a translation (m) and a θu rotation vector (rad).
#[must_use]
pub fn pose_from_tu(t: Vec3, tu: Vec3) -> Pose {
    Pose::from_parts(Translation3::from(t), UnitQuaternion::from_scaled_axis(tu))
}

/// The θu vector of a rotation (rad), with θ ∈ [0, π].
#[must_use]
pub fn tu_of(r: &UnitQuaternion<Real>) -> Vec3 {
    r.scaled_axis()
}

/// The 4×4 homogeneous matrix of a pose, as rows.
#[must_use]
pub fn pose_rows(p: &Pose) -> [[Real; 4]; 4] {
    let m = p.to_homogeneous();
    std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))
}

/// Skew-symmetric matrix `[t]×` with `[t]× x = t × x`.
#[must_use]
pub fn skew(t: &Vec3) -> Matrix3<Real> {
    Matrix3::new(0.0, -t.z, t.y, t.z, 0.0, -t.x, -t.y, t.x, 0.0)
}

/// The twist transform `a_V_b` of the pose `a_m_b`: a twist of frame `b` expressed in `b`
/// becomes the twist of frame `a` (same rigid body) expressed in `a`:
/// `a_V_b = [[R, [t]× R], [0, R]]`.
#[must_use]
pub fn twist_transform(a_m_b: &Pose) -> Matrix6<Real> {
    let r: Matrix3<Real> = *a_m_b.rotation.to_rotation_matrix().matrix();
    let t = a_m_b.translation.vector;
    let mut v = Matrix6::zeros();
    v.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    v.fixed_view_mut::<3, 3>(0, 3).copy_from(&(skew(&t) * r));
    v.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
    v
}

/// The block-diagonal rotation `[[R, 0], [0, R]]` that re-expresses a twist (same point)
/// from frame `b` into frame `a`, for the rotation `a_r_b`.
#[must_use]
pub fn twist_rotation(a_r_b: &Rotation3<Real>) -> Matrix6<Real> {
    let mut v = Matrix6::zeros();
    v.fixed_view_mut::<3, 3>(0, 0).copy_from(a_r_b.matrix());
    v.fixed_view_mut::<3, 3>(3, 3).copy_from(a_r_b.matrix());
    v
}

/// Wraps an angle into (−π, π].
#[must_use]
pub fn wrap_pi(a: Real) -> Real {
    let two_pi = std::f64::consts::TAU;
    let mut x = a.rem_euclid(two_pi);
    if x > std::f64::consts::PI {
        x -= two_pi;
    }
    x
}

/// The pose error `(Δp, θu)` between a current pose and a target, both in the base frame:
/// `Δp = p* − p` and `θu` of `R* Rᵀ`, so that a small twist `(Δp, θu)` applied in the base frame
/// moves the current pose onto the target.
#[must_use]
pub fn pose_error(current: &Pose, target: &Pose) -> Twist {
    let dp = target.translation.vector - current.translation.vector;
    let dr = (target.rotation * current.rotation.inverse()).scaled_axis();
    Twist::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

/// A number that must be finite is NaN or infinite: what it is, its 1-based index, its value.
/// Every crate's `Error` converts from it into its own `NonFinite` variant.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("{what} {index} is not finite ({value})")]
pub struct NonFinite {
    /// What the number is ("joint", "pose component", "knot").
    pub what: &'static str,
    /// Its index, 1-based.
    pub index: usize,
    /// The value found.
    pub value: Real,
}

/// Checks every value is finite; the error names the first that is not (1-based index). The
/// one finiteness check of the workspace: crates call it with `?` and their `Error` converts.
///
/// # Errors
/// [`NonFinite`] for the first NaN or infinite value.
pub fn check_finite(what: &'static str, values: &[Real]) -> Result<(), NonFinite> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(NonFinite {
            what,
            index: i + 1,
            value: values[i],
        }),
        None => Ok(()),
    }
}

/// Checks a pose is finite; a non-finite component is a [`crate::Error::NonFinite`].
///
/// # Errors
/// [`crate::Error::NonFinite`] naming the first non-finite component (x y z, then qx qy qz qw).
pub fn check_pose(p: &Pose) -> crate::Result<()> {
    let t = p.translation.vector;
    let q = p.rotation.coords;
    Ok(check_finite(
        "pose component",
        &[t.x, t.y, t.z, q.x, q.y, q.z, q.w],
    )?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn check_finite_names_the_first_bad_value() {
        assert_eq!(check_finite("joint", &[0.0, -1.0, 1e300]), Ok(()));
        let e = check_finite("knot", &[0.0, f64::INFINITY, f64::NAN]).unwrap_err();
        assert_eq!(
            e,
            NonFinite {
                what: "knot",
                index: 2,
                value: f64::INFINITY
            }
        );
        assert_eq!(e.to_string(), "knot 2 is not finite (inf)");
        let e = crate::Error::from(check_finite("joint", &[f64::NAN]).unwrap_err());
        assert!(matches!(e, crate::Error::NonFinite { index: 1, .. }));
    }

    #[test]
    fn tu_round_trip() {
        let tu = Vec3::new(0.3, -0.2, 1.1);
        let p = pose_from_tu(Vec3::new(1.0, 2.0, 3.0), tu);
        assert_relative_eq!(tu_of(&p.rotation), tu, epsilon = 1e-14);
    }

    #[test]
    fn wrap_pi_range() {
        for k in -20..20 {
            let a = 0.37 * k as f64;
            let w = wrap_pi(a);
            assert!(w > -std::f64::consts::PI - 1e-15 && w <= std::f64::consts::PI);
            assert_relative_eq!(w.sin(), a.sin(), epsilon = 1e-12);
            assert_relative_eq!(w.cos(), a.cos(), epsilon = 1e-12);
        }
    }

    #[test]
    fn twist_transform_moves_point_velocity() {
        // Rigidly attached frames: v_a = v_b + ω × (p_a − p_b); in a's coordinates
        // p_a − p_b = −a_t_b, so v_a = R v_b + a_t_b × (R ω).
        let a_m_b = pose_from_tu(Vec3::new(0.1, -0.2, 0.3), Vec3::new(0.2, 0.1, -0.4));
        let tw_b = Twist::new(0.01, 0.02, -0.03, 0.4, -0.5, 0.6);
        let tw_a = twist_transform(&a_m_b) * tw_b;
        let r = a_m_b.rotation;
        let w_a = r * Vec3::new(0.4, -0.5, 0.6);
        let v_b_in_a = r * Vec3::new(0.01, 0.02, -0.03);
        let t = a_m_b.translation.vector;
        let v_a = v_b_in_a + t.cross(&w_a);
        assert_relative_eq!(tw_a.fixed_rows::<3>(0).into_owned(), v_a, epsilon = 1e-15);
        assert_relative_eq!(tw_a.fixed_rows::<3>(3).into_owned(), w_a, epsilon = 1e-15);
    }
}
