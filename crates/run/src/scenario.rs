//! A closed-loop scenario: the world, the target and its motion, the clocks, the phases, the law,
//! the detector and the predictor, as one TOML file with working defaults.
//!
//! Presets ([`Scenario::preset`]): `static` (the bottle on the table, still), `moving` (the same
//! bottle moving, once the arm has converged onto it, along a random 3-5-3 trajectory of the
//! planner scaled by 0.15 and slowed 2×), `moving-fast` (the same trajectory at 0.15 scale and
//! full speed). `vservo run --scenario FILE.toml` reads a file; every key is optional, and
//! `vservo run --print-scenario` writes the default to start from.
//!
//! Clocks (integers of one physics tick `1/physics_hz`): camera frames every
//! `physics_hz / camera_hz` ticks (30 Hz, Table 5), control every `control_period · physics_hz`
//! ticks (0.05 s, the paper's period), joint integration under the velocity and acceleration
//! limits every tick (600 Hz).

use crate::detector::{OracleConfig, RefineConfig, RoiConfig};
use crate::error::{Error, Result, invalid};
use crate::predictor::PredictorUnits;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use vservo_servo::arm::ArmConfig;
use vservo_servo::{Gain, InteractionKind, LawConfig};
use vservo_sim::SceneConfig;
use vservo_sim::scene::MotionConfig;

/// Which box features the law servoes on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BoxFeatures {
    /// The four corners as image points (8 rows).
    #[default]
    Corners,
    /// Centre, log-area and aspect (4 rows; the arm keeps a 2-D null space).
    Compact,
}

/// The target and how it moves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TargetConfig {
    /// Name of the scene object to servo on. Default `bottle`.
    pub name: String,
    /// Motion of the target, started when the tracking phase begins (its clock is 0 until then).
    /// A `trajectory353` motion's seed is offset by the run's seed. Default static.
    pub motion: MotionConfig,
    /// The target's start is shifted on the table by a seeded uniform offset in ±this (m) along x
    /// and y. Default 0.04.
    pub start_jitter: f64,
}

impl Default for TargetConfig {
    fn default() -> Self {
        Self {
            name: "bottle".into(),
            motion: MotionConfig::Static,
            start_jitter: 0.04,
        }
    }
}

/// The clocks and delays (module doc).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Clocks {
    /// Physics (joint integration) rate (Hz). Default 600.
    pub physics_hz: u32,
    /// Camera frame rate (Hz), a divisor of `physics_hz`. Default 30 (Table 5).
    pub camera_hz: u32,
    /// Control period (s), a multiple of the physics tick. Default 0.05 (the paper).
    pub control_period: f64,
    /// Frames between a frame's capture and its detection reaching the law. Default 0.
    pub latency_frames: u32,
    /// Set `latency_frames` from the detector's measured time per frame instead (`⌈t_detect ·
    /// camera_hz⌉`, the median of 5 detections of the taught view after one warm-up), so a slow
    /// detector shows its cost in the loop. Default false.
    pub latency_auto: bool,
    /// Time constant of a first-order lag between the commanded and the applied joint velocity
    /// (s); 0 for none. Default 0.
    pub actuator_lag: f64,
}

impl Default for Clocks {
    fn default() -> Self {
        Self {
            physics_hz: 600,
            camera_hz: 30,
            control_period: 0.05,
            latency_frames: 0,
            latency_auto: false,
            actuator_lag: 0.0,
        }
    }
}

impl Clocks {
    /// Physics ticks per camera frame and per control period.
    pub fn ticks(&self) -> Result<(u64, u64)> {
        if self.physics_hz == 0
            || self.camera_hz == 0
            || !self.physics_hz.is_multiple_of(self.camera_hz)
        {
            return Err(invalid(
                "clocks",
                format!(
                    "camera_hz {} must divide physics_hz {} (both > 0)",
                    self.camera_hz, self.physics_hz
                ),
            ));
        }
        let c = self.control_period * f64::from(self.physics_hz);
        if !(c >= 1.0 && (c - c.round()).abs() < 1e-6) {
            return Err(invalid(
                "clocks.control_period",
                format!(
                    "{} s must be a positive multiple of the physics tick 1/{} s",
                    self.control_period, self.physics_hz
                ),
            ));
        }
        if !(self.actuator_lag >= 0.0 && self.actuator_lag.is_finite()) || self.latency_frames > 60
        {
            return Err(invalid(
                "clocks",
                format!(
                    "actuator_lag {} must be ≥ 0 and latency_frames {} ≤ 60",
                    self.actuator_lag, self.latency_frames
                ),
            ));
        }
        Ok((
            u64::from(self.physics_hz / self.camera_hz),
            c.round() as u64,
        ))
    }
}

/// The phases of a run (Figs. 18-20 of the paper).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PhaseConfig {
    /// The viewing pose the arm retracts to first (rad). Default (0, −0.6, 0.5, 0, −1.2, 0).
    pub view_q: [f64; 6],
    /// Each joint of the start configuration is `view_q` plus a seeded uniform offset in ±this
    /// (rad). Default 0.35.
    pub start_spread: f64,
    /// Joint-space moves (retract, look-at) run at this fraction of each joint's velocity limit.
    /// Default 0.35.
    pub move_speed: f64,
    /// Distance from the target of the look-at pose the arm turns to after the side camera found
    /// the target (m). Default 0.75.
    pub approach_distance: f64,
    /// Distance from the target of the desired view (m). Default 0.5.
    pub desired_distance: f64,
    /// Angle below the horizontal of the viewing direction of both poses (rad). Default 0.45.
    pub view_elevation: f64,
    /// Azimuth of the desired view about the vertical through the target, relative to the
    /// direction from the target to the robot base (rad). Default 0.25.
    pub desired_azimuth: f64,
    /// RMS corner error (px) below which the servo phase has converged. Default 1.
    pub converged_px: f64,
    /// Consecutive frames below `converged_px` needed to converge. Default 5.
    pub converged_frames: u32,
    /// Longest servo phase before the run gives up converging (s). Default 15.
    pub servo_timeout: f64,
    /// Frames without a detection after which the arm holds still. Default 3.
    pub lost_hold_frames: u32,
    /// Frames without a detection after which the side camera searches for the target again.
    /// Default 30.
    pub lost_search_frames: u32,
    /// During the approach, a hand-camera fix of the target (the whole box in the image) that
    /// lies farther than this from the point the approach aims at, on `reaim_frames` frames in a
    /// row that agree within half of it, turns the approach to look at that fix (m; 0: never).
    /// The side camera sees the target small and its fix can be decimetres off. Default 0.1.
    pub reaim_distance: f64,
    /// Frames in a row of a re-aim (≥ 1). Default 3.
    pub reaim_frames: u32,
    /// A re-aim's fix must lie within this of the side camera's (m): a fix farther off is taken
    /// for a detection of something else. Default 0.5.
    pub reaim_within: f64,
}

impl Default for PhaseConfig {
    fn default() -> Self {
        Self {
            view_q: [0.0, -0.6, 0.5, 0.0, -1.2, 0.0],
            start_spread: 0.35,
            move_speed: 0.35,
            approach_distance: 0.75,
            desired_distance: 0.5,
            view_elevation: 0.45,
            desired_azimuth: 0.25,
            converged_px: 1.0,
            converged_frames: 5,
            servo_timeout: 15.0,
            lost_hold_frames: 3,
            lost_search_frames: 30,
            reaim_distance: 0.1,
            reaim_frames: 3,
            reaim_within: 0.5,
        }
    }
}

/// The law and the arm's safety stages.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControlConfig {
    /// Box features. Default corners.
    pub features: BoxFeatures,
    /// The law (its period is `clocks.control_period`). Default: mean interaction, ViSP's adaptive
    /// gain (λ(0) = 4, λ(∞) = 1.5, slope 30).
    pub law: LawConfig,
    /// The interaction matrix of the track phase (the law is otherwise `law`). Default
    /// [`InteractionKind::Desired`]: once converged the camera stays near the desired view, where
    /// `L(s*)` is the model, and it is constant: with `L(s)` or the mean, the measured box's
    /// errors (a 3-D object's box is not four rigid points) enter the weakly observed pairs
    /// `(v_x, ω_y)`, `(v_y, ω_x)` through `L̂⁺` and the camera swings off a moving target
    /// (moving preset, latency 2, 10 seeds: see the README's closed-loop section).
    pub track_interaction: InteractionKind,
    /// The controller's singularity and joint-limit stages (`dt` is overridden by the control
    /// period).
    pub arm: ArmConfig,
    /// Use the predicted target velocity as the feed-forward term `−J⁺ ∂e/∂t`. Default true.
    pub feed_forward: bool,
    /// A target whose measured positions over the predictor's window stay within this distance
    /// (m) of the latest one is treated as still: no predicted motion is applied (as `hold`), so
    /// measurement noise is not extrapolated into camera motion. 0 turns the gate off.
    /// Default 0.001 (a still target's measured position jitters by ~0.3 mm; a planner
    /// trajectory leaves 1 mm within a few frames of starting).
    pub still_within: f64,
}

impl Default for ControlConfig {
    fn default() -> Self {
        Self {
            features: BoxFeatures::Corners,
            law: LawConfig {
                interaction: InteractionKind::Mean,
                gain: Gain::adaptive(4.0, 1.5, 30.0),
                ..LawConfig::default()
            },
            track_interaction: InteractionKind::Desired,
            arm: ArmConfig::default(),
            feed_forward: true,
            still_within: 0.001,
        }
    }
}

/// Detection settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetectionConfig {
    /// Detections scoring below this are ignored. Default 0.5.
    pub threshold: f64,
    /// Corruption of the oracle detector.
    pub oracle: OracleConfig,
    /// Fraction of the box (centred) whose depth pixels give the target's depth by their median.
    /// Default 0.5.
    pub depth_core: f64,
    /// Where a learned detector looks: around the target while servoing, tiles when searching
    /// (`crate::detector::Focused`; the oracle always sees the whole frame).
    pub roi: RoiConfig,
    /// A learned detector's boxes refined on the depth image (`crate::detector::Refined`; the
    /// oracle's boxes are the ground truth already).
    pub refine: RefineConfig,
    /// Whose box the desired view `s*` is: `auto` (default) the detector's own for a learned
    /// detector, the renderer's ground truth for the oracle; `truth`; `detector`.
    pub teach: Teach,
}

impl Default for DetectionConfig {
    fn default() -> Self {
        Self {
            threshold: 0.5,
            oracle: OracleConfig::default(),
            depth_core: 0.5,
            roi: RoiConfig::default(),
            refine: RefineConfig::default(),
            teach: Teach::Auto,
        }
    }
}

/// Who teaches the desired box (IBVS in practice teaches `s*` with the sensor that servos, so
/// that a detector's steady bias, e.g. a box a few pixels short of the object's extent, cancels
/// between `s` and `s*`; the report's pixel errors stay on the ground truth either way).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Teach {
    /// The detector's box for a learned detector (the ground truth, with a `teach` event, where
    /// it does not see the target), the ground truth for the oracle.
    #[default]
    Auto,
    /// The renderer's ground-truth box.
    Truth,
    /// The run's detector on the desired view.
    Detector,
}

/// What a run writes besides the report.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OutputConfig {
    /// Keep every n-th frame for the animation (0: no animation). Default 3 (10 fps).
    pub animation_every: u32,
}

impl Default for OutputConfig {
    fn default() -> Self {
        Self { animation_every: 3 }
    }
}

/// A whole scenario (module doc).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Scenario {
    /// Name for reports. Default `static`.
    pub name: String,
    /// Simulated duration (s). Default 12.
    pub seconds: f64,
    /// A scene file of `vservo sim scene` (relative to the scenario file); the built-in scene
    /// when absent.
    pub scene_file: Option<PathBuf>,
    /// The target.
    pub target: TargetConfig,
    /// The clocks.
    pub clocks: Clocks,
    /// The phases.
    pub phases: PhaseConfig,
    /// The law.
    pub control: ControlConfig,
    /// Detection.
    pub detection: DetectionConfig,
    /// Units of the predictor; derived from a `trajectory353` motion when absent.
    pub predictor_units: Option<PredictorUnits>,
    /// Output.
    pub output: OutputConfig,
    /// The ROS 2 bridge's `[ros]` section (topics, QoS, domain id, rates), read by `vservo-ros`
    /// (`vservo ros servo --scenario FILE`); kept here unparsed so one file can hold both.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ros: Option<toml::Table>,
}

impl Default for Scenario {
    fn default() -> Self {
        Self {
            name: "static".into(),
            seconds: 12.0,
            scene_file: None,
            target: TargetConfig::default(),
            clocks: Clocks::default(),
            phases: PhaseConfig::default(),
            control: ControlConfig::default(),
            detection: DetectionConfig::default(),
            predictor_units: None,
            output: OutputConfig::default(),
            ros: None,
        }
    }
}

/// Names of the presets.
pub const PRESETS: [&str; 3] = ["static", "moving", "moving-fast"];

impl Scenario {
    /// A preset by name (module doc).
    pub fn preset(name: &str) -> Result<Self> {
        let moving = |slowdown: f64| Self {
            name: name.into(),
            seconds: 22.0,
            target: TargetConfig {
                motion: MotionConfig::Trajectory353 {
                    seed: 0,
                    scale: 0.15,
                    slowdown,
                },
                ..TargetConfig::default()
            },
            ..Self::default()
        };
        match name {
            "static" => Ok(Self::default()),
            "moving" => Ok(moving(2.0)),
            "moving-fast" => Ok(moving(1.0)),
            other => Err(invalid(
                "scenario",
                format!(
                    "{other:?} is neither a preset ({}) nor a .toml file",
                    PRESETS.join(", ")
                ),
            )),
        }
    }

    /// A preset name or a TOML file.
    pub fn load(name_or_path: &str) -> Result<Self> {
        let p = Path::new(name_or_path);
        if p.extension().is_some_and(|e| e == "toml") || p.is_file() {
            Self::from_file(p)
        } else {
            Self::preset(name_or_path)
        }
    }

    /// Reads a scenario file; errors name the file and, where known, the line.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::Scenario {
            path: path.to_path_buf(),
            line: None,
            message: e.to_string(),
        })?;
        Self::from_toml(&text, path)
    }

    /// Parses a scenario; `path` names the file in errors and anchors `scene_file`.
    pub fn from_toml(text: &str, path: &Path) -> Result<Self> {
        let mut s: Self = toml::from_str(text).map_err(|e| Error::Scenario {
            path: path.to_path_buf(),
            line: e
                .span()
                .map(|sp| vservo_sim::scene::line_of(text, sp.start)),
            message: e.message().trim().to_owned(),
        })?;
        if let Some(f) = &s.scene_file
            && f.is_relative()
        {
            s.scene_file = Some(path.parent().unwrap_or(Path::new(".")).join(f));
        }
        s.validate().map_err(|e| Error::Scenario {
            path: path.to_path_buf(),
            line: None,
            message: e.to_string(),
        })?;
        Ok(s)
    }

    /// The scenario as TOML.
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string_pretty(self).map_err(|e| invalid("scenario", e.to_string()))
    }

    /// Checks every value.
    pub fn validate(&self) -> Result<()> {
        if !(self.seconds > 0.0 && self.seconds <= 3600.0) {
            return Err(invalid(
                "seconds",
                format!("{} must lie in (0, 3600]", self.seconds),
            ));
        }
        self.clocks.ticks()?;
        self.control.law.validate()?;
        self.control.arm.validate()?;
        self.detection.oracle.validate()?;
        let p = &self.phases;
        let checks = [
            ("phases.start_spread", p.start_spread, p.start_spread >= 0.0),
            (
                "phases.move_speed",
                p.move_speed,
                p.move_speed > 0.0 && p.move_speed <= 1.0,
            ),
            (
                "phases.approach_distance",
                p.approach_distance,
                p.approach_distance > 0.1,
            ),
            (
                "phases.desired_distance",
                p.desired_distance,
                p.desired_distance > 0.1,
            ),
            ("phases.converged_px", p.converged_px, p.converged_px > 0.0),
            (
                "phases.reaim_distance",
                p.reaim_distance,
                p.reaim_distance >= 0.0,
            ),
            ("phases.reaim_within", p.reaim_within, p.reaim_within >= 0.0),
            (
                "phases.reaim_frames",
                f64::from(p.reaim_frames),
                p.reaim_frames >= 1,
            ),
            (
                "control.still_within",
                self.control.still_within,
                self.control.still_within >= 0.0 && self.control.still_within.is_finite(),
            ),
            (
                "phases.servo_timeout",
                p.servo_timeout,
                p.servo_timeout > 0.0,
            ),
            (
                "detection.threshold",
                self.detection.threshold,
                (0.0..=1.0).contains(&self.detection.threshold),
            ),
            (
                "detection.depth_core",
                self.detection.depth_core,
                self.detection.depth_core > 0.0 && self.detection.depth_core <= 1.0,
            ),
            (
                "target.start_jitter",
                self.target.start_jitter,
                self.target.start_jitter >= 0.0 && self.target.start_jitter < 0.5,
            ),
        ];
        for (name, v, ok) in checks {
            if !ok || !v.is_finite() {
                return Err(invalid(name, format!("{v} is out of range")));
            }
        }
        if p.view_q.iter().any(|v| !v.is_finite()) {
            return Err(invalid("phases.view_q", "must be finite"));
        }
        self.detection.roi.validate()?;
        self.detection.refine.validate()?;
        if let Some(u) = self.predictor_units
            && !(u.motion_scale > 0.0 && u.time_scale > 0.0)
        {
            return Err(invalid(
                "predictor_units",
                "motion_scale and time_scale must be > 0",
            ));
        }
        Ok(())
    }

    /// The predictor units: given, or those of a `trajectory353` motion, or 1.
    #[must_use]
    pub fn units(&self) -> PredictorUnits {
        self.predictor_units.unwrap_or(match self.target.motion {
            MotionConfig::Trajectory353 {
                scale, slowdown, ..
            } => PredictorUnits {
                motion_scale: scale,
                time_scale: slowdown,
            },
            _ => PredictorUnits::default(),
        })
    }

    /// The scene: the file's or the built-in one.
    pub fn scene(&self) -> Result<SceneConfig> {
        match &self.scene_file {
            Some(f) => Ok(SceneConfig::from_file(f)?),
            None => Ok(SceneConfig::default()),
        }
    }

    /// The PASCAL VOC class of the target object of the scene.
    pub fn target_class(&self) -> Result<String> {
        let scene = self.scene()?;
        scene
            .objects
            .iter()
            .find(|o| o.name == self.target.name)
            .map(|o| o.class.name().to_owned())
            .ok_or_else(|| crate::error::Error::NoTarget(self.target.name.clone()))
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn default_round_trips_and_presets_validate() {
        for p in PRESETS {
            let s = Scenario::preset(p).unwrap();
            s.validate().unwrap();
            let back = Scenario::from_toml(&s.to_toml().unwrap(), Path::new("x.toml")).unwrap();
            assert_eq!(back, s);
        }
        assert!(Scenario::preset("nope").is_err());
    }

    #[test]
    fn errors_name_the_file_and_line() {
        let e = Scenario::from_toml(
            "seconds = 5\n[clocks]\ncamera_hz = \"fast\"\n",
            Path::new("s.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.starts_with("s.toml:3:"), "{e}");
        let e = Scenario::from_toml("seconds = -1\n", Path::new("s.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("s.toml: invalid seconds"), "{e}");
        let e = Scenario::from_toml("[clocks]\ncamera_hz = 7\n", Path::new("s.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("must divide"), "{e}");
    }
}
