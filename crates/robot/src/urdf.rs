//! URDF import and export, so ROS users can bring their own arm and take ours to ROS.
//!
//! Import reads a chain of six revolute (or continuous) joints with `urdf-rs`: URDF gives
//! `b_m_e(q) = Π_k [ O_k · Rot(axis_k, q_k) ] · F`, with `O_k` a joint origin (`xyz`, then
//! fixed-axis `rpy`, i.e. `R = Rz(y) Ry(p) Rx(r)`) and `F` the fixed joints after the last
//! revolute one, which maps onto [`Chain`]'s form with `base = O_1`, `after_k = F_k · O_{k+1}`
//! (fixed joints in between folded in) and zero offsets. Without a named tip the chain is followed
//! from the root through the only child that leads on, then after joint 6 through single fixed
//! children up to a link named `flange` (or the last one); a fixed child `tool0` of the flange
//! becomes the tool, a fixed child whose name contains `camera` the eye-in-hand camera. Position,
//! velocity and (URDF 1.2) acceleration limits are read; an absent acceleration limit is ∞.
//!
//! Export writes `base_link`, `link_1…link_6`, `flange`, `tool0` and `camera_link`, folding each
//! joint offset into its origin, so the file loaded back gives the same FK to rounding.

use crate::chain::{Chain, DOF, Joint, JointLimits};
use crate::error::{Error, Result};
use crate::math::{Pose, Real, Vec3};
use nalgebra::{Translation3, Unit, UnitQuaternion};
use std::collections::HashMap;
use std::path::Path;

fn origin_pose(o: &urdf_rs::Pose) -> Pose {
    Pose::from_parts(
        Translation3::new(o.xyz[0], o.xyz[1], o.xyz[2]),
        UnitQuaternion::from_euler_angles(o.rpy[0], o.rpy[1], o.rpy[2]),
    )
}

fn urdf_pose(p: &Pose) -> urdf_rs::Pose {
    let (r, pi, y) = p.rotation.euler_angles();
    let t = p.translation.vector;
    urdf_rs::Pose {
        xyz: urdf_rs::Vec3([t.x, t.y, t.z]),
        rpy: urdf_rs::Vec3([r, pi, y]),
    }
}

impl Chain {
    /// Loads a chain from a URDF file; `tip` names the flange link (see the module doc).
    pub fn from_urdf_file(path: &Path, tip: Option<&str>) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_urdf_str(&text, path, tip)
    }

    /// Parses a chain from URDF text; `path` only names the source in errors.
    pub fn from_urdf_str(text: &str, path: &Path, tip: Option<&str>) -> Result<Self> {
        let fail = |message: String| Error::Urdf {
            path: path.to_path_buf(),
            message,
        };
        let robot = urdf_rs::read_from_string(text).map_err(|e| fail(e.to_string()))?;
        let by_child: HashMap<&str, usize> = robot
            .joints
            .iter()
            .enumerate()
            .map(|(i, j)| (j.child.link.as_str(), i))
            .collect();
        let mut children: HashMap<&str, Vec<usize>> = HashMap::new();
        for (i, j) in robot.joints.iter().enumerate() {
            children.entry(j.parent.link.as_str()).or_default().push(i);
        }
        let movable = |i: usize| !matches!(robot.joints[i].joint_type, urdf_rs::JointType::Fixed);

        // The joints from the root to the flange, in order.
        let path_joints: Vec<usize> = if let Some(tip) = tip {
            if !robot.links.iter().any(|l| l.name == tip) {
                return Err(fail(format!("no link named `{tip}`")));
            }
            let mut out = Vec::new();
            let mut link = tip;
            while let Some(&j) = by_child.get(link) {
                out.push(j);
                link = robot.joints[j].parent.link.as_str();
                if out.len() > robot.joints.len() {
                    return Err(fail("the joint graph has a cycle".into()));
                }
            }
            out.reverse();
            out
        } else {
            let roots: Vec<&str> = robot
                .links
                .iter()
                .map(|l| l.name.as_str())
                .filter(|n| !by_child.contains_key(n))
                .collect();
            let [root] = roots[..] else {
                return Err(fail(format!(
                    "expected one root link, found {}: {roots:?}",
                    roots.len()
                )));
            };
            // Does the subtree below joint i hold a movable joint?
            fn leads_on(
                i: usize,
                robot: &urdf_rs::Robot,
                children: &HashMap<&str, Vec<usize>>,
                depth: usize,
            ) -> bool {
                let j = &robot.joints[i];
                depth < 1000
                    && (!matches!(j.joint_type, urdf_rs::JointType::Fixed)
                        || children.get(j.child.link.as_str()).is_some_and(|c| {
                            c.iter().any(|&k| leads_on(k, robot, children, depth + 1))
                        }))
            }
            let mut out = Vec::new();
            let mut link = root;
            let mut revolute = 0;
            while revolute < DOF {
                let next: Vec<usize> = children
                    .get(link)
                    .map(|c| {
                        c.iter()
                            .copied()
                            .filter(|&k| leads_on(k, &robot, &children, 0))
                            .collect()
                    })
                    .unwrap_or_default();
                match next[..] {
                    [k] => {
                        out.push(k);
                        revolute += usize::from(movable(k));
                        link = robot.joints[k].child.link.as_str();
                    }
                    [] => break,
                    _ => {
                        return Err(fail(format!(
                            "the chain branches at link `{link}`; name the flange link as the tip"
                        )));
                    }
                }
            }
            while link != "flange" {
                match children.get(link).map(Vec::as_slice) {
                    Some([k]) if !movable(*k) => {
                        out.push(*k);
                        link = robot.joints[*k].child.link.as_str();
                    }
                    _ => break,
                }
            }
            out
        };

        let mut fixed = Pose::identity();
        let mut base = None;
        let mut joints: Vec<Joint> = Vec::with_capacity(DOF);
        for &k in &path_joints {
            let j = &robot.joints[k];
            let o = origin_pose(&j.origin);
            match j.joint_type {
                urdf_rs::JointType::Fixed => fixed *= o,
                urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => {
                    let before = fixed * o;
                    match joints.last_mut() {
                        Some(prev) => prev.after = before,
                        None => base = Some(before),
                    }
                    fixed = Pose::identity();
                    let axis =
                        Unit::try_new(Vec3::new(j.axis.xyz[0], j.axis.xyz[1], j.axis.xyz[2]), 1e-9)
                            .ok_or_else(|| fail(format!("joint `{}` has a zero axis", j.name)))?;
                    let continuous = matches!(j.joint_type, urdf_rs::JointType::Continuous);
                    let limits = JointLimits {
                        min: if continuous {
                            Real::NEG_INFINITY
                        } else {
                            j.limit.lower
                        },
                        max: if continuous {
                            Real::INFINITY
                        } else {
                            j.limit.upper
                        },
                        max_velocity: j.limit.velocity,
                        max_acceleration: j.limit.acceleration,
                    };
                    joints.push(Joint {
                        name: j.name.clone(),
                        axis,
                        offset: 0.0,
                        after: Pose::identity(),
                        limits,
                    });
                }
                ref other => {
                    return Err(fail(format!(
                        "joint `{}` is {other:?}; only revolute chains are supported",
                        j.name
                    )));
                }
            }
        }
        if let Some(last) = joints.last_mut() {
            last.after = fixed;
        }
        let count = joints.len();
        let joints: [Joint; DOF] = joints.try_into().map_err(|_| {
            fail(format!(
                "expected {DOF} revolute joints along the chain, found {count}"
            ))
        })?;
        let flange = path_joints
            .last()
            .map(|&k| robot.joints[k].child.link.as_str())
            .unwrap_or_default();
        let mut chain =
            Chain::from_joints(&robot.name, base.unwrap_or_else(Pose::identity), joints)
                .map_err(|e| fail(e.to_string()))?;
        for &k in children.get(flange).map(Vec::as_slice).unwrap_or_default() {
            let j = &robot.joints[k];
            if movable(k) {
                continue;
            }
            if j.child.link == "tool0" {
                chain = chain.with_tool(origin_pose(&j.origin));
            } else if j.child.link.contains("camera") {
                chain = chain.with_camera(origin_pose(&j.origin));
            }
        }
        Ok(chain)
    }

    /// The chain as URDF text (module doc).
    pub fn to_urdf(&self) -> Result<String> {
        let link = |name: &str| urdf_rs::Link {
            name: name.to_owned(),
            inertial: Default::default(),
            visual: Vec::new(),
            collision: Vec::new(),
        };
        let fixed = |name: &str, parent: &str, child: &str, origin: &Pose| urdf_rs::Joint {
            name: name.to_owned(),
            joint_type: urdf_rs::JointType::Fixed,
            origin: urdf_pose(origin),
            parent: urdf_rs::LinkName {
                link: parent.to_owned(),
            },
            child: urdf_rs::LinkName {
                link: child.to_owned(),
            },
            axis: Default::default(),
            limit: urdf_rs::JointLimit {
                lower: 0.0,
                upper: 0.0,
                effort: 0.0,
                velocity: 0.0,
                acceleration: Real::INFINITY,
                deceleration: Real::INFINITY,
                jerk: Real::INFINITY,
            },
            calibration: None,
            dynamics: None,
            mimic: None,
            safety_controller: None,
        };
        let mut links = vec![link("base_link")];
        let mut joints = Vec::new();
        let mut before = *self.base();
        for (i, j) in self.joints().iter().enumerate() {
            let parent = if i == 0 {
                "base_link".to_owned()
            } else {
                format!("link_{i}")
            };
            let child = format!("link_{}", i + 1);
            let origin = before * UnitQuaternion::from_axis_angle(&j.axis, j.offset);
            let mut uj = fixed(&j.name, &parent, &child, &origin);
            let continuous = !j.limits.min.is_finite() && !j.limits.max.is_finite();
            uj.joint_type = if continuous {
                urdf_rs::JointType::Continuous
            } else {
                urdf_rs::JointType::Revolute
            };
            uj.axis = urdf_rs::Axis {
                xyz: urdf_rs::Vec3([j.axis.x, j.axis.y, j.axis.z]),
            };
            uj.limit.lower = if j.limits.min.is_finite() {
                j.limits.min
            } else {
                0.0
            };
            uj.limit.upper = if j.limits.max.is_finite() {
                j.limits.max
            } else {
                0.0
            };
            uj.limit.velocity = j.limits.max_velocity;
            uj.limit.acceleration = j.limits.max_acceleration;
            uj.limit.deceleration = j.limits.max_acceleration;
            links.push(link(&child));
            joints.push(uj);
            before = j.after;
        }
        links.extend([link("flange"), link("tool0"), link("camera_link")]);
        joints.push(fixed("flange_joint", "link_6", "flange", &before));
        joints.push(fixed("tool0_joint", "flange", "tool0", self.e_m_t()));
        joints.push(fixed("camera_joint", "flange", "camera_link", self.e_m_c()));
        let robot = urdf_rs::Robot {
            name: self.name().to_owned(),
            links,
            joints,
            materials: Vec::new(),
            version: Some("1.2".into()),
        };
        urdf_rs::write_to_string(&robot).map_err(|e| Error::Urdf {
            path: "<export>".into(),
            message: e.to_string(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::Frame;
    use crate::math::{JointVec, pose_from_tu};
    use approx::assert_relative_eq;

    #[test]
    fn exported_er20_loads_back_with_the_same_fk() {
        let c = Chain::er20_1780(0.104).unwrap().with_tool(pose_from_tu(
            Vec3::new(0.0, 0.0, 0.15),
            Vec3::new(0.0, 0.0, 0.3),
        ));
        let text = c.to_urdf().unwrap();
        let back = Chain::from_urdf_str(&text, Path::new("er20.urdf"), None).unwrap();
        assert_eq!(back.name(), "er20-1780");
        for k in 0..50 {
            let x = k as f64 * 0.61;
            let q = JointVec::new(
                x.sin() * 3.0,
                x.cos() - 0.5,
                0.3 * x.sin() + 0.5,
                2.0 * x.cos(),
                x.sin(),
                5.0 * x.cos(),
            );
            for f in [Frame::Flange, Frame::Tool, Frame::Camera] {
                assert_relative_eq!(back.fk_frame(&q, f), c.fk_frame(&q, f), epsilon = 1e-12);
            }
            assert_relative_eq!(back.jacobian(&q), c.jacobian(&q), epsilon = 1e-12);
        }
        for (a, b) in back.limits().iter().zip(c.limits().iter()) {
            assert_relative_eq!(a.min, b.min, epsilon = 1e-15);
            assert_relative_eq!(a.max_acceleration, b.max_acceleration, epsilon = 1e-12);
        }
        // With the tip named explicitly the same chain comes back.
        let tipped = Chain::from_urdf_str(&text, Path::new("er20.urdf"), Some("flange")).unwrap();
        assert_relative_eq!(
            tipped.fk(&JointVec::repeat(0.3)),
            c.fk(&JointVec::repeat(0.3)),
            epsilon = 1e-12
        );
    }

    #[test]
    fn malformed_urdf_names_the_file() {
        let e = Chain::from_urdf_str("<robot name='x'><link name=", Path::new("bad.urdf"), None)
            .unwrap_err();
        assert!(e.to_string().starts_with("URDF bad.urdf"), "{e}");
        let three = r#"<robot name="r"><link name="a"/><link name="b"/>
            <joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
            <limit lower="-1" upper="1" velocity="1" effort="1"/></joint></robot>"#;
        let e = Chain::from_urdf_str(three, Path::new("one.urdf"), None).unwrap_err();
        assert!(e.to_string().contains("found 1"), "{e}");
        let e = Chain::from_urdf_file(Path::new("/nonexistent/robot.urdf"), None).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/robot.urdf"), "{e}");
    }
}
