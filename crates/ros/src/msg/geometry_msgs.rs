//! `geometry_msgs`: vectors, points, quaternions, poses, transforms and twists.
//!
//! Conventions are ROS's (REP 103): SI units, right-handed frames, a quaternion stored
//! `x, y, z, w` (nalgebra's `coords` order), a [`Transform`] of child frame `c` in parent frame
//! `p` being the pose `p_m_c` (it maps child coordinates to parent ones), a [`Twist`] with the
//! linear velocity first.

use super::std_msgs::Header;
use super::{array36, message};
use nalgebra::{Isometry3, Quaternion as NaQuaternion, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};

/// `geometry_msgs/msg/Vector3`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}
message!(
    Vector3,
    "geometry_msgs",
    "Vector3",
    "float64 x\nfloat64 y\nfloat64 z\n",
    []
);

/// `geometry_msgs/msg/Point`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Point {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// z (m).
    pub z: f64,
}
message!(
    Point,
    "geometry_msgs",
    "Point",
    "float64 x\nfloat64 y\nfloat64 z\n",
    []
);

/// `geometry_msgs/msg/Quaternion`, `x i + y j + z k + w`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// i component.
    pub x: f64,
    /// j component.
    pub y: f64,
    /// k component.
    pub z: f64,
    /// Real part; 1 for the identity (the `.msg` default).
    pub w: f64,
}
message!(
    Quaternion,
    "geometry_msgs",
    "Quaternion",
    "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n",
    []
);

impl Default for Quaternion {
    fn default() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

/// `geometry_msgs/msg/Pose`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    /// Position (m).
    pub position: Point,
    /// Orientation.
    pub orientation: Quaternion,
}
message!(
    Pose,
    "geometry_msgs",
    "Pose",
    "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
    [Point, Quaternion]
);

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PoseStamped {
    /// Stamp and the frame the pose is expressed in.
    pub header: Header,
    /// The pose.
    pub pose: Pose,
}
message!(
    PoseStamped,
    "geometry_msgs",
    "PoseStamped",
    "std_msgs/Header header\ngeometry_msgs/Pose pose\n",
    [Header, Pose]
);

/// `geometry_msgs/msg/PoseWithCovariance`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    /// The pose.
    pub pose: Pose,
    /// Row-major 6×6 covariance of (x, y, z, rotation about x, y, z).
    #[serde(with = "array36")]
    pub covariance: [f64; 36],
}
message!(
    PoseWithCovariance,
    "geometry_msgs",
    "PoseWithCovariance",
    "geometry_msgs/Pose pose\nfloat64[36] covariance\n",
    [Pose]
);

impl Default for PoseWithCovariance {
    fn default() -> Self {
        Self {
            pose: Pose::default(),
            covariance: [0.0; 36],
        }
    }
}

/// `geometry_msgs/msg/Transform`: the pose of a child frame in its parent frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Transform {
    /// Translation (m).
    pub translation: Vector3,
    /// Rotation.
    pub rotation: Quaternion,
}
message!(
    Transform,
    "geometry_msgs",
    "Transform",
    "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n",
    [Vector3, Quaternion]
);

/// `geometry_msgs/msg/TransformStamped`: `header.frame_id` is the parent, `child_frame_id` the
/// child.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TransformStamped {
    /// Stamp and parent frame.
    pub header: Header,
    /// Child frame.
    pub child_frame_id: String,
    /// Pose of the child in the parent.
    pub transform: Transform,
}
message!(
    TransformStamped,
    "geometry_msgs",
    "TransformStamped",
    "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n",
    [Header, Transform]
);

/// `geometry_msgs/msg/Twist`: linear (m/s) then angular (rad/s) velocity.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Twist {
    /// Linear velocity (m/s).
    pub linear: Vector3,
    /// Angular velocity (rad/s).
    pub angular: Vector3,
}
message!(
    Twist,
    "geometry_msgs",
    "Twist",
    "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n",
    [Vector3]
);

/// `geometry_msgs/msg/TwistStamped`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TwistStamped {
    /// Stamp and the frame the twist is expressed in.
    pub header: Header,
    /// The twist.
    pub twist: Twist,
}
message!(
    TwistStamped,
    "geometry_msgs",
    "TwistStamped",
    "std_msgs/Header header\ngeometry_msgs/Twist twist\n",
    [Header, Twist]
);

impl From<nalgebra::Vector3<f64>> for Vector3 {
    fn from(v: nalgebra::Vector3<f64>) -> Self {
        Self {
            x: v.x,
            y: v.y,
            z: v.z,
        }
    }
}

impl From<Vector3> for nalgebra::Vector3<f64> {
    fn from(v: Vector3) -> Self {
        Self::new(v.x, v.y, v.z)
    }
}

impl From<UnitQuaternion<f64>> for Quaternion {
    fn from(q: UnitQuaternion<f64>) -> Self {
        let c = q.coords;
        Self {
            x: c.x,
            y: c.y,
            z: c.z,
            w: c.w,
        }
    }
}

impl Quaternion {
    /// The unit quaternion this one normalises to; `None` if its norm is zero or not finite.
    #[must_use]
    pub fn try_unit(&self) -> Option<UnitQuaternion<f64>> {
        let q = NaQuaternion::new(self.w, self.x, self.y, self.z);
        let n = q.norm();
        (n.is_finite() && n > 1e-12).then(|| UnitQuaternion::new_normalize(q))
    }
}

impl From<Isometry3<f64>> for Transform {
    fn from(m: Isometry3<f64>) -> Self {
        Self {
            translation: m.translation.vector.into(),
            rotation: m.rotation.into(),
        }
    }
}

impl From<Isometry3<f64>> for Pose {
    fn from(m: Isometry3<f64>) -> Self {
        let t = m.translation.vector;
        Self {
            position: Point {
                x: t.x,
                y: t.y,
                z: t.z,
            },
            orientation: m.rotation.into(),
        }
    }
}

impl Transform {
    /// The transform as an isometry; `None` if the quaternion is zero or not finite.
    #[must_use]
    pub fn try_isometry(&self) -> Option<Isometry3<f64>> {
        let t = self.translation;
        Some(Isometry3::from_parts(
            Translation3::new(t.x, t.y, t.z),
            self.rotation.try_unit()?,
        ))
    }
}

impl Twist {
    /// A twist from the 6-vector `(v, ω)` (m/s, rad/s).
    #[must_use]
    pub fn from_vector(v: &nalgebra::Vector6<f64>) -> Self {
        Self {
            linear: Vector3 {
                x: v[0],
                y: v[1],
                z: v[2],
            },
            angular: Vector3 {
                x: v[3],
                y: v[4],
                z: v[5],
            },
        }
    }

    /// The 6-vector `(v, ω)`.
    #[must_use]
    pub fn to_vector(&self) -> nalgebra::Vector6<f64> {
        let (l, a) = (self.linear, self.angular);
        nalgebra::Vector6::new(l.x, l.y, l.z, a.x, a.y, a.z)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn isometry_round_trip() {
        let m = Isometry3::new(
            nalgebra::Vector3::new(0.1, -0.2, 0.3),
            nalgebra::Vector3::new(0.4, 0.5, -0.6),
        );
        let t = Transform::from(m);
        assert_relative_eq!(t.try_isometry().unwrap(), m, epsilon = 1e-15);
        let zero = Quaternion {
            w: 0.0,
            ..Default::default()
        };
        assert!(zero.try_unit().is_none());
    }
}
