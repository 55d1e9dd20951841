//! ROS 2 message types as plain serde structs, each with its ROS type name, its DDS type name and
//! its `.msg` definition.
//!
//! The structs mirror the `.msg` files of ROS 2 Jazzy (identical in Humble for every type here)
//! field for field and in order, because CDR has no field names: the bytes are the fields in
//! declaration order with each primitive aligned to its size (8 for `float64`), `string` as a
//! `uint32` byte count including a NUL terminator, `T[]` as a `uint32` element count then the
//! elements, `T[N]` as `N` elements without a count, `bool` as one byte. [`crate::cdr`] adds the
//! 4-byte encapsulation header.
//!
//! Names (ROS 2 design, "Topic and Service name mapping to DDS"): the ROS type
//! `sensor_msgs/msg/Image` is the DDS type `sensor_msgs::msg::dds_::Image_`. The MCAP `ros2msg`
//! schema of a type ([`MsgDef::definition`]) is its `.msg` text followed, for every type it
//! depends on (depth first, each once), by a line of 80 `=`, a line `MSG: pkg/Name` and that
//! type's text: the format `rosbag2` writes and Foxglove, Rerun and `mcap-ros2-support` parse.
//! Texts carry no comments and no default values, as PyPI `rosbags` normalises them; the
//! fixtures in `tests/fixtures` check them against `rosbags`.
//!
//! The types: [`builtin_interfaces`], [`std_msgs`], [`geometry_msgs`], [`sensor_msgs`],
//! [`tf2_msgs`], [`vision_msgs`] (4.1, the Humble/Jazzy release) and [`trajectory_msgs`].

pub mod builtin_interfaces;
pub mod geometry_msgs;
pub mod sensor_msgs;
pub mod std_msgs;
pub mod tf2_msgs;
pub mod trajectory_msgs;
pub mod vision_msgs;

use serde::Serialize;
use serde::de::DeserializeOwned;

/// The definition of one ROS 2 message type: package, name, `.msg` text and the message types
/// its fields use.
#[derive(Debug)]
pub struct MsgDef {
    /// Package, e.g. `sensor_msgs`.
    pub package: &'static str,
    /// Type name within the package, e.g. `Image`.
    pub name: &'static str,
    /// The `.msg` text of this type alone (one field per line, types fully qualified).
    pub text: &'static str,
    /// The message types its fields refer to, in field order.
    pub deps: &'static [&'static MsgDef],
}

impl MsgDef {
    /// The ROS 2 type name, `pkg/msg/Name` (what `ros2 topic info` and MCAP schemas show).
    #[must_use]
    pub fn type_name(&self) -> String {
        format!("{}/msg/{}", self.package, self.name)
    }

    /// The DDS type name, `pkg::msg::dds_::Name_`.
    #[must_use]
    pub fn dds_type_name(&self) -> String {
        format!("{}::msg::dds_::{}_", self.package, self.name)
    }

    /// The full `ros2msg` definition: this type's text, then each dependency (depth first, each
    /// once) after a separator line and `MSG: pkg/Name`.
    #[must_use]
    pub fn definition(&self) -> String {
        let mut out = String::from(self.text);
        let mut seen: Vec<(&str, &str)> = vec![(self.package, self.name)];
        let mut stack: Vec<&MsgDef> = self.deps.iter().rev().copied().collect();
        while let Some(d) = stack.pop() {
            if seen.contains(&(d.package, d.name)) {
                continue;
            }
            seen.push((d.package, d.name));
            out.push_str(SEPARATOR);
            out.push_str("\nMSG: ");
            out.push_str(d.package);
            out.push('/');
            out.push_str(d.name);
            out.push('\n');
            out.push_str(d.text);
            stack.extend(d.deps.iter().rev().copied());
        }
        out
    }
}

/// The line between definitions in a `ros2msg` schema: 80 `=`.
pub const SEPARATOR: &str =
    "================================================================================";

/// A ROS 2 message type: serialisable to CDR and described by its [`MsgDef`].
pub trait Message: Serialize + DeserializeOwned {
    /// The type's definition.
    const DEF: &'static MsgDef;
}

/// Implements [`Message`] for a struct: `message!(Type, "pkg", "Name", TEXT, [DepType, ...])`.
macro_rules! message {
    ($ty:ty, $pkg:literal, $name:literal, $text:expr, [$($dep:ty),* $(,)?]) => {
        impl $crate::msg::Message for $ty {
            const DEF: &'static $crate::msg::MsgDef = &$crate::msg::MsgDef {
                package: $pkg,
                name: $name,
                text: $text,
                deps: &[$(<$dep as $crate::msg::Message>::DEF),*],
            };
        }
    };
}
pub(crate) use message;

/// Serde for `float64[36]` (serde derives arrays only up to 32): 36 values, no count.
pub(crate) mod array36 {
    use serde::de::{Error, SeqAccess, Visitor};
    use serde::ser::SerializeTuple;
    use serde::{Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &[f64; 36], s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(36)?;
        for x in v {
            t.serialize_element(x)?;
        }
        t.end()
    }

    struct V;
    impl<'de> Visitor<'de> for V {
        type Value = [f64; 36];
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("36 float64 values")
        }
        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
            let mut out = [0.0; 36];
            for (i, o) in out.iter_mut().enumerate() {
                *o = seq
                    .next_element()?
                    .ok_or_else(|| A::Error::invalid_length(i, &self))?;
            }
            Ok(out)
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<[f64; 36], D::Error> {
        d.deserialize_tuple(36, V)
    }
}

/// Every message type of this crate as `(ROS type name, definition)`, for tests and schemas.
#[must_use]
pub fn all() -> Vec<&'static MsgDef> {
    use builtin_interfaces as bi;
    use geometry_msgs as gm;
    use sensor_msgs as sm;
    use std_msgs as st;
    use trajectory_msgs as tm;
    use vision_msgs as vm;
    vec![
        bi::Time::DEF,
        bi::Duration::DEF,
        st::Header::DEF,
        st::MultiArrayDimension::DEF,
        st::MultiArrayLayout::DEF,
        st::Float64MultiArray::DEF,
        gm::Vector3::DEF,
        gm::Point::DEF,
        gm::Quaternion::DEF,
        gm::Pose::DEF,
        gm::PoseStamped::DEF,
        gm::PoseWithCovariance::DEF,
        gm::Transform::DEF,
        gm::TransformStamped::DEF,
        gm::Twist::DEF,
        gm::TwistStamped::DEF,
        sm::RegionOfInterest::DEF,
        sm::JointState::DEF,
        sm::Image::DEF,
        sm::CameraInfo::DEF,
        tf2_msgs::TFMessage::DEF,
        vm::Point2D::DEF,
        vm::Pose2D::DEF,
        vm::BoundingBox2D::DEF,
        vm::ObjectHypothesis::DEF,
        vm::ObjectHypothesisWithPose::DEF,
        vm::Detection2D::DEF,
        vm::Detection2DArray::DEF,
        tm::JointTrajectoryPoint::DEF,
        tm::JointTrajectory::DEF,
    ]
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn names_follow_the_dds_mapping() {
        let d = sensor_msgs::Image::DEF;
        assert_eq!(d.type_name(), "sensor_msgs/msg/Image");
        assert_eq!(d.dds_type_name(), "sensor_msgs::msg::dds_::Image_");
    }

    #[test]
    fn definitions_list_each_dependency_once_depth_first() {
        let def = tf2_msgs::TFMessage::DEF.definition();
        let heads: Vec<&str> = def.lines().filter(|l| l.starts_with("MSG: ")).collect();
        assert_eq!(
            heads,
            [
                "MSG: geometry_msgs/TransformStamped",
                "MSG: std_msgs/Header",
                "MSG: builtin_interfaces/Time",
                "MSG: geometry_msgs/Transform",
                "MSG: geometry_msgs/Vector3",
                "MSG: geometry_msgs/Quaternion",
            ]
        );
    }
}
