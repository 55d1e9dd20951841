//! Settings of the ROS 2 bridge: topic names, QoS, DDS domain and rates (the `[ros]` section of
//! a scenario TOML). Every field has a working default.
//!
//! Topic names are ROS names (`/joint_states`); on DDS they become `rt/joint_states` (ROS 2
//! design, "Topic and Service name mapping to DDS"). Defaults follow the usual ROS 2 drivers:
//! `image_raw`, `camera_info` and `depth/image_raw` under a camera namespace, ros2_control's
//! forward velocity controller and joint trajectory controller, MoveIt Servo's twist input.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// The topics of one camera.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraTopics {
    /// Colour image (`sensor_msgs/Image`, rgb8).
    pub image: String,
    /// Colour calibration (`sensor_msgs/CameraInfo`).
    pub camera_info: String,
    /// Depth image (`sensor_msgs/Image`, 32FC1, m).
    pub depth: String,
    /// Depth calibration (the same camera).
    pub depth_camera_info: String,
}

impl Default for CameraTopics {
    fn default() -> Self {
        Self::under("/camera")
    }
}

impl CameraTopics {
    /// The topics under namespace `ns` (e.g. `/camera/hand`).
    #[must_use]
    pub fn under(ns: &str) -> Self {
        Self {
            image: format!("{ns}/image_raw"),
            camera_info: format!("{ns}/camera_info"),
            depth: format!("{ns}/depth/image_raw"),
            depth_camera_info: format!("{ns}/depth/camera_info"),
        }
    }

    fn all(&self) -> [(&'static str, &str); 4] {
        [
            ("image", &self.image),
            ("camera_info", &self.camera_info),
            ("depth", &self.depth),
            ("depth_camera_info", &self.depth_camera_info),
        ]
    }
}

/// Topic names.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Topics {
    /// `sensor_msgs/JointState`. Default `/joint_states`.
    pub joint_states: String,
    /// `tf2_msgs/TFMessage`. Default `/tf`.
    pub tf: String,
    /// The eye-in-hand camera. Default under `/camera/hand`.
    pub hand_camera: CameraTopics,
    /// The side camera. Default under `/camera/side`.
    pub side_camera: CameraTopics,
    /// `vision_msgs/Detection2DArray`. Default `/vservo/detections`.
    pub detections: String,
    /// The image feature error `s − s*` (`std_msgs/Float64MultiArray`). Default
    /// `/vservo/feature_error`.
    pub feature_error: String,
    /// The commanded camera twist (`geometry_msgs/TwistStamped`, camera frame). Default
    /// `/vservo/camera_twist`.
    pub camera_twist: String,
    /// Joint velocities for a forward velocity controller (`std_msgs/Float64MultiArray`).
    /// Default `/forward_velocity_controller/commands`.
    pub velocity_command: String,
    /// `trajectory_msgs/JointTrajectory` for a joint trajectory controller. Default
    /// `/joint_trajectory_controller/joint_trajectory`.
    pub trajectory_command: String,
    /// `geometry_msgs/TwistStamped` for MoveIt Servo. Default `/servo_node/delta_twist_cmds`.
    pub twist_command: String,
}

impl Default for Topics {
    fn default() -> Self {
        Self {
            joint_states: "/joint_states".into(),
            tf: "/tf".into(),
            hand_camera: CameraTopics::under("/camera/hand"),
            side_camera: CameraTopics::under("/camera/side"),
            detections: "/vservo/detections".into(),
            feature_error: "/vservo/feature_error".into(),
            camera_twist: "/vservo/camera_twist".into(),
            velocity_command: "/forward_velocity_controller/commands".into(),
            trajectory_command: "/joint_trajectory_controller/joint_trajectory".into(),
            twist_command: "/servo_node/delta_twist_cmds".into(),
        }
    }
}

/// Topic names given one by one (the servo node's `--image-topic`, … options), laid over a
/// [`Topics`] by [`TopicOverrides::apply`].
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TopicOverrides {
    /// The hand camera's colour image. One ending in `/image_raw` also moves the camera's other
    /// topics under the same namespace (`/arm/cam/image_raw` → `/arm/cam/camera_info`,
    /// `/arm/cam/depth/image_raw`, …), as a camera driver publishes them.
    pub image: Option<String>,
    /// The hand camera's depth image.
    pub depth: Option<String>,
    /// The hand camera's calibration.
    pub camera_info: Option<String>,
    /// The joint states.
    pub joint_states: Option<String>,
    /// The detections.
    pub detections: Option<String>,
}

impl TopicOverrides {
    /// Lays the given names over `t`: the image (and its namespace) first, then the others.
    pub fn apply(self, t: &mut Topics) {
        if let Some(img) = self.image {
            if let Some(ns) = img.strip_suffix("/image_raw") {
                t.hand_camera = CameraTopics::under(ns);
            }
            t.hand_camera.image = img;
        }
        if let Some(d) = self.depth {
            t.hand_camera.depth = d;
        }
        if let Some(c) = self.camera_info {
            t.hand_camera.camera_info = c;
        }
        if let Some(j) = self.joint_states {
            t.joint_states = j;
        }
        if let Some(d) = self.detections {
            t.detections = d;
        }
    }
}

/// DDS reliability of a class of topics.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Reliability {
    /// Retransmit until acknowledged (commands, joint states, tf).
    Reliable,
    /// Send once (images: a late frame is worth less than the next one).
    BestEffort,
}

/// QoS per class of topics.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Qos {
    /// Images and depth. Default best effort.
    pub images: Reliability,
    /// Joint states, tf, camera info, detections and the servo's outputs. Default reliable.
    pub state: Reliability,
    /// Commands to the robot. Default reliable.
    pub commands: Reliability,
    /// History depth (keep last) of every writer and reader, ≥ 1. Default 10.
    pub depth: u32,
}

impl Default for Qos {
    fn default() -> Self {
        Self {
            images: Reliability::BestEffort,
            state: Reliability::Reliable,
            commands: Reliability::Reliable,
            depth: 10,
        }
    }
}

/// Publication rates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Rates {
    /// Simulation step and joint-state rate (Hz), in (0, 1000]. Default 30 (the cameras'
    /// rate, Table 5).
    pub step_hz: f64,
    /// Publish images every this many steps, ≥ 1. Default 1.
    pub image_every: u32,
    /// Real-time factor of `vservo ros sim` (1 = wall clock; 0 = as fast as possible). Default 1.
    pub real_time_factor: f64,
}

impl Default for Rates {
    fn default() -> Self {
        Self {
            step_hz: 30.0,
            image_every: 1,
            real_time_factor: 1.0,
        }
    }
}

/// The whole `[ros]` section.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RosConfig {
    /// DDS domain id in [0, 232]. Default 0 (ROS's default; `ROS_DOMAIN_ID`).
    pub domain_id: u16,
    /// Topic names.
    pub topics: Topics,
    /// QoS.
    pub qos: Qos,
    /// Rates.
    pub rates: Rates,
}

impl RosConfig {
    /// The configuration a servo node runs with: `config` when given, else the scenario
    /// file's own `[ros]` table when it has one (`has_ros`), else the defaults.
    ///
    /// # Errors
    /// As [`RosConfig::from_file`].
    pub fn for_scenario(
        config: Option<&std::path::Path>,
        scenario_file: &std::path::Path,
        has_ros: bool,
    ) -> Result<Self> {
        match (config, has_ros) {
            (Some(p), _) => Self::from_file(p),
            (None, true) => Self::from_file(scenario_file),
            (None, false) => Ok(Self::default()),
        }
    }

    /// The `[ros]` section of a TOML file (other sections are left to their readers; a file
    /// without one gives the defaults), validated.
    pub fn from_file(path: &std::path::Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml(&text).map_err(|e| match e {
            Error::Config { field, reason } => Error::Config {
                field: format!("{}: {field}", path.display()),
                reason,
            },
            other => other,
        })
    }

    /// The `[ros]` section of TOML text, validated.
    pub fn from_toml(text: &str) -> Result<Self> {
        let mut table: toml::Table = toml::from_str(text).map_err(|e| Error::Config {
            field: "[ros]".into(),
            reason: e.to_string(),
        })?;
        let config = match table.remove("ros") {
            Some(v) => v.try_into::<RosConfig>().map_err(|e| Error::Config {
                field: "[ros]".into(),
                reason: e.to_string(),
            })?,
            None => Self::default(),
        };
        config.validate()?;
        Ok(config)
    }

    /// The settings as a TOML `[ros]` section.
    pub fn to_toml(&self) -> Result<String> {
        let mut t = toml::Table::new();
        t.insert(
            "ros".into(),
            toml::Value::try_from(self).map_err(|e| Error::Config {
                field: "[ros]".into(),
                reason: e.to_string(),
            })?,
        );
        toml::to_string(&t).map_err(|e| Error::Config {
            field: "[ros]".into(),
            reason: e.to_string(),
        })
    }

    /// Checks ranges and that every topic is a valid absolute ROS name.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &str, reason: String| Error::Config {
            field: field.into(),
            reason,
        };
        if self.domain_id > 232 {
            return Err(bad("domain_id", format!("{} is above 232", self.domain_id)));
        }
        if self.qos.depth == 0 {
            return Err(bad("qos.depth", "must be at least 1".into()));
        }
        let r = &self.rates;
        if !(r.step_hz > 0.0 && r.step_hz <= 1000.0) {
            return Err(bad(
                "rates.step_hz",
                format!("{} is outside (0, 1000]", r.step_hz),
            ));
        }
        if r.image_every == 0 {
            return Err(bad("rates.image_every", "must be at least 1".into()));
        }
        if !(r.real_time_factor >= 0.0 && r.real_time_factor.is_finite()) {
            return Err(bad(
                "rates.real_time_factor",
                format!("{} must be finite and ≥ 0", r.real_time_factor),
            ));
        }
        let t = &self.topics;
        let mut names: Vec<(String, &str)> = vec![
            ("topics.joint_states".into(), &t.joint_states),
            ("topics.tf".into(), &t.tf),
            ("topics.detections".into(), &t.detections),
            ("topics.feature_error".into(), &t.feature_error),
            ("topics.camera_twist".into(), &t.camera_twist),
            ("topics.velocity_command".into(), &t.velocity_command),
            ("topics.trajectory_command".into(), &t.trajectory_command),
            ("topics.twist_command".into(), &t.twist_command),
        ];
        for (cam, c) in [
            ("hand_camera", &t.hand_camera),
            ("side_camera", &t.side_camera),
        ] {
            for (k, v) in c.all() {
                names.push((format!("topics.{cam}.{k}"), v));
            }
        }
        for (field, name) in names {
            check_topic(name).map_err(|reason| bad(&field, reason))?;
        }
        Ok(())
    }
}

/// Checks `name` is an absolute ROS topic name: `/` then tokens of `[A-Za-z0-9_]` separated by
/// single `/`, no token starting with a digit, no trailing `/`.
pub fn check_topic(name: &str) -> std::result::Result<(), String> {
    let Some(rest) = name.strip_prefix('/') else {
        return Err(format!("topic `{name}` must be absolute (start with /)"));
    };
    if rest.is_empty() {
        return Err("topic `/` has no name".into());
    }
    for token in rest.split('/') {
        let ok = !token.is_empty()
            && token.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
            && !token.starts_with(|c: char| c.is_ascii_digit());
        if !ok {
            return Err(format!(
                "topic `{name}`: `{token}` is not a valid name token ([A-Za-z_][A-Za-z0-9_]*)"
            ));
        }
    }
    Ok(())
}

/// The DDS topic of a ROS topic: `/a/b` → `rt/a/b`.
#[must_use]
pub fn dds_topic(ros_topic: &str) -> String {
    format!("rt{ros_topic}")
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_round_trip_through_toml_shape() {
        let c = RosConfig::default();
        c.validate().unwrap();
        assert_eq!(c.topics.hand_camera.depth, "/camera/hand/depth/image_raw");
        assert_eq!(dds_topic("/joint_states"), "rt/joint_states");
        let json = serde_json::to_string(&c).unwrap();
        assert_eq!(serde_json::from_str::<RosConfig>(&json).unwrap(), c);
    }

    #[test]
    fn topic_overrides_move_the_camera_namespace_with_an_image_raw_topic() {
        let mut t = Topics::default();
        TopicOverrides {
            image: Some("/arm/cam/image_raw".into()),
            camera_info: Some("/calib".into()),
            joint_states: Some("/js".into()),
            ..TopicOverrides::default()
        }
        .apply(&mut t);
        assert_eq!(t.hand_camera.image, "/arm/cam/image_raw");
        assert_eq!(t.hand_camera.depth, "/arm/cam/depth/image_raw");
        assert_eq!(
            t.hand_camera.depth_camera_info,
            "/arm/cam/depth/camera_info"
        );
        assert_eq!(t.hand_camera.camera_info, "/calib");
        assert_eq!(t.joint_states, "/js");
        assert_eq!(t.detections, Topics::default().detections);
        // Any other image name changes only the image topic.
        let mut t = Topics::default();
        TopicOverrides {
            image: Some("/rgb".into()),
            ..TopicOverrides::default()
        }
        .apply(&mut t);
        assert_eq!(t.hand_camera.image, "/rgb");
        assert_eq!(t.hand_camera.depth, Topics::default().hand_camera.depth);
    }

    #[test]
    fn toml_section_round_trip_and_errors() {
        let mut c = RosConfig {
            domain_id: 7,
            ..Default::default()
        };
        c.topics.tf = "/my/tf".into();
        let text = c.to_toml().unwrap();
        assert_eq!(RosConfig::from_toml(&text).unwrap(), c);
        let partial = "[other]\nx = 1\n[ros]\ndomain_id = 3\n[ros.qos]\nimages = \"reliable\"\n";
        let p = RosConfig::from_toml(partial).unwrap();
        assert_eq!((p.domain_id, p.qos.images), (3, Reliability::Reliable));
        assert_eq!(p.topics, Topics::default());
        let e = RosConfig::from_toml("[ros]\ndomian_id = 3\n").unwrap_err();
        assert!(e.to_string().contains("domian_id"), "{e}");
    }

    #[test]
    fn bad_settings_name_the_field() {
        let mut c = RosConfig::default();
        c.topics.side_camera.image = "camera/side".into();
        let e = c.validate().unwrap_err().to_string();
        assert!(
            e.contains("topics.side_camera.image") && e.contains("absolute"),
            "{e}"
        );
        let mut c = RosConfig::default();
        c.topics.tf = "/tf//x".into();
        assert!(c.validate().is_err());
        let c = RosConfig {
            domain_id: 300,
            ..Default::default()
        };
        assert!(c.validate().unwrap_err().to_string().contains("domain_id"));
        assert!(check_topic("/a/1b").is_err());
        assert!(check_topic("/a_b/c2").is_ok());
    }
}
