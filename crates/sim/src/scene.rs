//! The scene file: a TOML description of the world, with a working default built in
//! ([`SceneConfig::default`], also written by `vservo sim scene`).
//!
//! Frames and units: the world frame `w` is the robot's base frame (z up, m, rad). Objects are
//! placed by the centre of their bottom face and a yaw about the world z axis. The hand camera sits
//! at the robot's flange-to-camera mount; the side camera is fixed, placed by an eye point and a
//! target point (it looks along `target − eye`, image x to the right, y down). Both default to the
//! paper's Table 5: 640×480, horizontal FOV 1.04 rad, clip 0.01–5 m, 30 Hz.
//!
//! Errors name the file and the line of the offending entry.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use vservo_vision::render::Lighting;

/// The whole scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SceneConfig {
    /// The arm.
    pub robot: RobotConfig,
    /// The eye-in-hand camera (mounted at the robot's `e_m_c`).
    pub hand_camera: CameraConfig,
    /// The fixed side camera (needs `eye` and `target`).
    pub side_camera: CameraConfig,
    /// Lights and background.
    pub lighting: Lighting,
    /// The floor.
    pub floor: FloorConfig,
    /// The table.
    pub table: TableConfig,
    /// Target objects.
    pub objects: Vec<ObjectConfig>,
    /// Sensor effects.
    pub sensor: SensorConfig,
}

/// The arm in the scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotConfig {
    /// Robot preset. Default `er20-1780`.
    pub preset: String,
    /// Flange offset d6 (m). Default 0.104.
    pub d6: f64,
    /// Joint angles (rad). Default: the hand camera 0.6 m above the table, looking down.
    pub q: [f64; 6],
    /// Draw the arm's links. Default true.
    pub draw: bool,
    /// Link radius when drawn (m). Default 0.07.
    pub link_radius: f64,
    /// Link colour (linear RGB). Default ESTUN-like orange-white.
    pub colour: [f32; 3],
}

impl Default for RobotConfig {
    fn default() -> Self {
        Self {
            preset: "er20-1780".into(),
            d6: 0.104,
            q: [0.0, -0.229012, 0.286554, 0.0, -1.628338, 0.0],
            draw: true,
            link_radius: 0.07,
            colour: [0.92, 0.9, 0.85],
        }
    }
}

/// A depth camera (paper's Table 5 by default).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraConfig {
    /// Image width (px). Default 640.
    pub width: u32,
    /// Image height (px). Default 480.
    pub height: u32,
    /// Horizontal field of view (rad). Default 1.04.
    pub hfov: f64,
    /// Near clip (m). Default 0.01.
    pub near: f64,
    /// Far clip (m). Default 5.
    pub far: f64,
    /// Frame rate (Hz). Default 30.
    pub rate_hz: f64,
    /// Side camera only: eye point in the world (m).
    pub eye: Option<[f64; 3]>,
    /// Side camera only: point looked at (m).
    pub target: Option<[f64; 3]>,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            width: 640,
            height: 480,
            hfov: 1.04,
            near: 0.01,
            far: 5.0,
            rate_hz: 30.0,
            eye: None,
            target: None,
        }
    }
}

/// A checkered floor in the plane z = 0.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FloorConfig {
    /// Draw it. Default true.
    pub draw: bool,
    /// Side length (m). Default 8.
    pub size: f64,
    /// Checker squares per side. Default 16.
    pub squares: usize,
    /// The two colours. Default light and mid grey.
    pub colours: [[f32; 3]; 2],
}

impl Default for FloorConfig {
    fn default() -> Self {
        Self {
            draw: true,
            size: 8.0,
            squares: 16,
            colours: [[0.75, 0.75, 0.72], [0.55, 0.55, 0.53]],
        }
    }
}

/// A table: a top slab on four legs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TableConfig {
    /// Draw it. Default true.
    pub draw: bool,
    /// Centre of the top surface in x, y (m). Default (1.2, 0).
    pub centre: [f64; 2],
    /// Height of the top surface (m). Default 0.75.
    pub height: f64,
    /// Top size in x, y (m). Default 0.8 × 1.2.
    pub size: [f64; 2],
    /// Colour (linear RGB). Default wood brown.
    pub colour: [f32; 3],
}

impl Default for TableConfig {
    fn default() -> Self {
        Self {
            draw: true,
            centre: [1.2, 0.0],
            height: 0.75,
            size: [0.8, 1.2],
            colour: [0.55, 0.38, 0.22],
        }
    }
}

/// An object class the simulator can build: the PASCAL VOC classes of a workbench, plain
/// shapes, and OBJ meshes. Its [`name`](Self::name) is the scene file's `class` and the VOC label;
/// every use of a class goes through this type (scene validation, object building, the random
/// VOC scenes), so a name is matched in one place.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ObjectClass {
    /// A bottle (VOC `bottle`).
    Bottle,
    /// A monitor on a stand (VOC `tvmonitor`).
    TvMonitor,
    /// A chair on the floor (VOC `chair`).
    Chair,
    /// A plant in a pot (VOC `pottedplant`).
    PottedPlant,
    /// A box, `size` or 0.1 m.
    Box,
    /// An upright cylinder.
    Cylinder,
    /// A sphere.
    Sphere,
    /// An OBJ mesh (`mesh = "file.obj"`).
    Mesh,
}

impl ObjectClass {
    /// Every class, in the order of [`CLASSES`].
    pub const ALL: [Self; 8] = [
        Self::Bottle,
        Self::TvMonitor,
        Self::Chair,
        Self::PottedPlant,
        Self::Box,
        Self::Cylinder,
        Self::Sphere,
        Self::Mesh,
    ];

    /// The class name of scene files and VOC annotations (`"tvmonitor"`).
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            Self::Bottle => "bottle",
            Self::TvMonitor => "tvmonitor",
            Self::Chair => "chair",
            Self::PottedPlant => "pottedplant",
            Self::Box => "box",
            Self::Cylinder => "cylinder",
            Self::Sphere => "sphere",
            Self::Mesh => "mesh",
        }
    }

    /// The class of a name, if it is one of [`CLASSES`].
    #[must_use]
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.name() == name)
    }
}

impl Serialize for ObjectClass {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for ObjectClass {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let name = String::deserialize(d)?;
        Self::from_name(&name).ok_or_else(|| {
            serde::de::Error::custom(format!(
                "unknown class `{name}` (known: {})",
                CLASSES.join(", ")
            ))
        })
    }
}

impl std::fmt::Display for ObjectClass {
    /// The name, padded as the format asks (`{:<12}`).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.name())
    }
}

/// The names of every [`ObjectClass`], in the order of [`ObjectClass::ALL`] (from
/// [`ObjectClass::name`], so a name is spelled in one place).
pub const CLASSES: [&str; ObjectClass::ALL.len()] = {
    let mut names = [""; ObjectClass::ALL.len()];
    let mut i = 0;
    while i < names.len() {
        names[i] = ObjectClass::ALL[i].name();
        i += 1;
    }
    names
};

/// One target object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ObjectConfig {
    /// Instance name.
    pub name: String,
    /// Class (its [`name`](ObjectClass::name), one of [`CLASSES`], in scene files); also the
    /// VOC label.
    pub class: ObjectClass,
    /// Centre of the bottom face in the world (m).
    pub position: [f64; 3],
    /// Rotation about the world z axis (rad).
    pub yaw: f64,
    /// Uniform scale. Default 1.
    pub scale: f64,
    /// Main colour (linear RGB); a class default when absent.
    pub colour: Option<[f32; 3]>,
    /// Texture of the main part: `"checker"`, or a PNG/JPEG file relative to the scene file
    /// (mapped over the part's uvs).
    pub texture: Option<String>,
    /// Box: full sizes; cylinder: (radius, radius, height); sphere: (radius, _, _) (m).
    pub size: Option<[f64; 3]>,
    /// Mesh class: an OBJ file, relative to the scene file.
    pub mesh: Option<String>,
    /// How it moves.
    pub motion: MotionConfig,
    /// Clutter: drawn (it occludes and shades like any object) but never a label: the VOC
    /// writer and the detector's training stream leave it out of the annotations, and its
    /// truth says so. Default false.
    pub distractor: bool,
}

impl Default for ObjectConfig {
    fn default() -> Self {
        Self {
            name: String::new(),
            class: ObjectClass::Box,
            position: [1.2, 0.0, 0.75],
            yaw: 0.0,
            scale: 1.0,
            colour: None,
            texture: None,
            size: None,
            mesh: None,
            motion: MotionConfig::Static,
            distractor: false,
        }
    }
}

/// Target motion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum MotionConfig {
    /// Does not move.
    #[default]
    Static,
    /// Straight lines through `points` (world, m) at `speed` (m/s), from the object's position;
    /// back to the start and round again when `cyclic`.
    Waypoints {
        /// Points visited after the start position.
        points: Vec<[f64; 3]>,
        /// Speed along the path (m/s), `> 0`.
        speed: f64,
        /// Loop back to the start.
        #[serde(default)]
        cyclic: bool,
    },
    /// Scripted positions: the displacement of a 3-5-3 flange trajectory of the plan crate,
    /// scaled by `scale` and slowed by `slowdown`, added to the object's position.
    Trajectory353 {
        /// Seed of the random trajectory.
        seed: u64,
        /// Spatial scale of the displacement. Default 0.2.
        #[serde(default = "default_traj_scale")]
        scale: f64,
        /// Time scale (> 1 is slower). Default 1.
        #[serde(default = "one")]
        slowdown: f64,
    },
}

fn default_traj_scale() -> f64 {
    0.2
}
fn one() -> f64 {
    1.0
}

/// Optional sensor effects (all off by default).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorConfig {
    /// Gaussian pixel noise σ (8-bit levels). Default 0.
    pub pixel_noise: f64,
    /// Gaussian depth noise σ (m). Default 0.
    pub depth_noise: f64,
    /// Motion blur: renders averaged over one frame period (1 = off). Default 1.
    pub blur_samples: usize,
    /// Seed of the noise; a frame's noise depends on this seed, the camera and the scene time
    /// only. Default 0.
    pub seed: u64,
}

impl Default for SensorConfig {
    fn default() -> Self {
        Self {
            pixel_noise: 0.0,
            depth_noise: 0.0,
            blur_samples: 1,
            seed: 0,
        }
    }
}

fn object(
    name: &str,
    class: ObjectClass,
    position: [f64; 3],
    yaw: f64,
    colour: Option<[f32; 3]>,
) -> ObjectConfig {
    ObjectConfig {
        name: name.into(),
        class,
        position,
        yaw,
        colour,
        ..ObjectConfig::default()
    }
}

impl Default for SceneConfig {
    fn default() -> Self {
        Self {
            robot: RobotConfig::default(),
            hand_camera: CameraConfig::default(),
            side_camera: CameraConfig {
                eye: Some([1.9, -1.9, 1.6]),
                target: Some([1.0, 0.0, 0.9]),
                ..CameraConfig::default()
            },
            lighting: Lighting::default(),
            floor: FloorConfig::default(),
            table: TableConfig::default(),
            objects: vec![
                object("bottle", ObjectClass::Bottle, [1.2, 0.05, 0.75], 0.0, None),
                object(
                    "monitor",
                    ObjectClass::TvMonitor,
                    [1.05, 0.4, 0.75],
                    0.37,
                    None,
                ),
                object(
                    "plant",
                    ObjectClass::PottedPlant,
                    [1.45, 0.4, 0.75],
                    0.0,
                    None,
                ),
                object(
                    "crate",
                    ObjectClass::Box,
                    [1.45, -0.3, 0.75],
                    0.4,
                    Some([0.2, 0.35, 0.8]),
                ),
                object("chair", ObjectClass::Chair, [1.3, 0.95, 0.0], -1.2, None),
            ],
            sensor: SensorConfig::default(),
        }
    }
}

/// 1-based line of byte offset `at` in `text`.
#[must_use]
pub fn line_of(text: &str, at: usize) -> usize {
    text.as_bytes()[..at.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

/// 1-based lines of the `[[objects]]` entries of `text`, in order (empty for a text that does not
/// parse, or has none). The public [`SceneConfig`] carries no spans, so that scenes built in code
/// need no fake ones; errors find their line here.
fn object_lines(text: &str) -> Vec<usize> {
    #[derive(Deserialize)]
    struct Lines {
        #[serde(default)]
        objects: Vec<toml::Spanned<toml::Table>>,
    }
    toml::from_str::<Lines>(text)
        .map(|l| {
            l.objects
                .iter()
                .map(|o| line_of(text, o.span().start))
                .collect()
        })
        .unwrap_or_default()
}

/// 1-based line of the `[name]` table header in `text`, if the file has one.
fn table_line(text: &str, name: &str) -> Option<usize> {
    let header = format!("[{name}]");
    text.lines()
        .position(|l| l.trim_start().starts_with(&header))
        .map(|i| i + 1)
}

impl SceneConfig {
    /// Parses a scene; `path` names the file in errors (and anchors relative mesh paths).
    pub fn from_toml(text: &str, path: &Path) -> Result<Self> {
        let scene: SceneConfig = toml::from_str(text).map_err(|e| Error::Scene {
            path: path.to_path_buf(),
            line: e.span().map(|s| line_of(text, s.start)),
            message: e.message().trim().to_owned(),
        })?;
        scene.validate(path, text)?;
        Ok(scene)
    }

    /// Reads and parses a scene file.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::Scene {
            path: path.to_path_buf(),
            line: None,
            message: e.to_string(),
        })?;
        Self::from_toml(&text, path)
    }

    /// The scene as TOML.
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string_pretty(self)
            .map_err(|e| Error::Invalid(format!("cannot write the scene: {e}")))
    }

    /// Checks every value; errors name the line of the object they concern.
    pub fn validate(&self, path: &Path, text: &str) -> Result<()> {
        let err = |line: Option<usize>, message: String| Error::Scene {
            path: path.to_path_buf(),
            line,
            message,
        };
        for (name, c) in [
            ("hand_camera", &self.hand_camera),
            ("side_camera", &self.side_camera),
        ] {
            if c.width == 0 || c.height == 0 || !(c.hfov > 0.0 && c.hfov < 3.1) {
                return Err(err(
                    table_line(text, name),
                    format!(
                        "[{name}]: size {}×{} and hfov {} rad must be positive (hfov < π)",
                        c.width, c.height, c.hfov
                    ),
                ));
            }
            if !(c.near > 0.0
                && c.far > c.near
                && c.far.is_finite()
                && c.rate_hz > 0.0
                && c.rate_hz.is_finite())
            {
                return Err(err(
                    table_line(text, name),
                    format!(
                        "[{name}]: need 0 < near < far and a positive rate (near {}, far {}, rate {})",
                        c.near, c.far, c.rate_hz
                    ),
                ));
            }
        }
        if self.side_camera.eye.is_none() || self.side_camera.target.is_none() {
            return Err(err(
                table_line(text, "side_camera"),
                "[side_camera] needs `eye` and `target`".into(),
            ));
        }
        if !self.robot.q.iter().all(|v| v.is_finite())
            || self.robot.link_radius.is_nan()
            || self.robot.link_radius <= 0.0
        {
            return Err(err(
                table_line(text, "robot"),
                "[robot]: q must be finite and link_radius positive".into(),
            ));
        }
        if self.sensor.blur_samples == 0
            || self.sensor.pixel_noise < 0.0
            || self.sensor.depth_noise < 0.0
        {
            return Err(err(
                table_line(text, "sensor"),
                "[sensor]: blur_samples ≥ 1 and non-negative noise".into(),
            ));
        }
        // Objects built in code have no place in a file (no line).
        let lines = object_lines(text);
        for (i, c) in self.objects.iter().enumerate() {
            let line = lines.get(i).copied();
            let class = c.class;
            if !(c.scale > 0.0
                && c.scale.is_finite()
                && c.position.iter().chain([&c.yaw]).all(|v| v.is_finite()))
            {
                return Err(err(
                    line,
                    format!(
                        "object `{}`: position, yaw and a positive scale must be finite",
                        c.name
                    ),
                ));
            }
            if let Some(s) = c.size
                && !s.iter().all(|v| *v > 0.0 && v.is_finite())
            {
                {
                    return Err(err(
                        line,
                        format!("object `{}`: size {s:?} must be positive", c.name),
                    ));
                }
            }
            if class == ObjectClass::Mesh {
                let Some(m) = &c.mesh else {
                    return Err(err(
                        line,
                        format!(
                            "object `{}`: class mesh needs `mesh = \"file.obj\"`",
                            c.name
                        ),
                    ));
                };
                let file = self.resolve(path, m);
                if !file.is_file() {
                    return Err(err(
                        line,
                        format!(
                            "object `{}`: mesh file {} not found",
                            c.name,
                            file.display()
                        ),
                    ));
                }
            }
            if let Some(t) = &c.texture
                && t != "checker"
            {
                let file = self.resolve(path, t);
                if !file.is_file() {
                    return Err(err(
                        line,
                        format!(
                            "object `{}`: texture `{t}` is neither `checker` nor an image file ({} not found)",
                            c.name,
                            file.display()
                        ),
                    ));
                }
            }
            match &c.motion {
                MotionConfig::Static => {}
                MotionConfig::Waypoints { points, speed, .. } => {
                    if !(*speed > 0.0 && speed.is_finite())
                        || points.is_empty()
                        || !points.iter().flatten().all(|v| v.is_finite())
                    {
                        return Err(err(
                            line,
                            format!(
                                "object `{}`: waypoints need points and a positive speed",
                                c.name
                            ),
                        ));
                    }
                }
                MotionConfig::Trajectory353 {
                    scale, slowdown, ..
                } => {
                    if !(*scale > 0.0
                        && *slowdown > 0.0
                        && scale.is_finite()
                        && slowdown.is_finite())
                    {
                        return Err(err(
                            line,
                            format!(
                                "object `{}`: trajectory scale and slowdown must be positive",
                                c.name
                            ),
                        ));
                    }
                }
            }
        }
        Ok(())
    }

    /// A mesh path relative to the scene file's folder.
    #[must_use]
    pub fn resolve(&self, scene_path: &Path, mesh: &str) -> PathBuf {
        let p = Path::new(mesh);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            scene_path.parent().unwrap_or(Path::new(".")).join(p)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_round_trips_through_toml() {
        let s = SceneConfig::default();
        let text = s.to_toml().unwrap();
        let back = SceneConfig::from_toml(&text, Path::new("default.toml")).unwrap();
        assert_eq!(back.objects.len(), s.objects.len());
        assert_eq!(back.objects[0], s.objects[0]);
        assert_eq!(back.robot, s.robot);
    }

    #[test]
    fn errors_name_file_and_line() {
        let e = SceneConfig::from_toml("[robot]\nd6 = \"x\"\n", Path::new("s.toml")).unwrap_err();
        assert!(e.to_string().starts_with("s.toml:2:"), "{e}");
        // An unknown class is refused while parsing, at the line of its `class` key.
        let text = "[robot]\nd6 = 0.1\n\n[[objects]]\nname = \"a\"\nclass = \"teapot\"\n";
        let e = SceneConfig::from_toml(text, Path::new("s.toml")).unwrap_err();
        assert!(
            e.to_string().starts_with("s.toml:6:") && e.to_string().contains("teapot"),
            "{e}"
        );
        let text = "[[objects]]\nname = \"m\"\nclass = \"mesh\"\nmesh = \"missing.obj\"\n";
        let e = SceneConfig::from_toml(text, Path::new("/tmp/s.toml")).unwrap_err();
        assert!(
            e.to_string().contains("s.toml:1:") && e.to_string().contains("missing.obj"),
            "{e}"
        );
        let e = SceneConfig::from_toml("bogus = 1\n", Path::new("s.toml")).unwrap_err();
        assert!(e.to_string().contains("s.toml:1:"), "{e}");
        // A bad value found by validation names the line of its own `[[objects]]` entry.
        let text = "[[objects]]\nname = \"a\"\n\n[[objects]]\nname = \"b\"\nscale = -1.0\n";
        let e = SceneConfig::from_toml(text, Path::new("s.toml")).unwrap_err();
        assert!(
            e.to_string().starts_with("s.toml:4:") && e.to_string().contains("`b`"),
            "{e}"
        );
    }

    #[test]
    fn class_names_round_trip() {
        let names: Vec<&str> = ObjectClass::ALL.iter().map(|c| c.name()).collect();
        assert_eq!(names, CLASSES);
        for c in ObjectClass::ALL {
            assert_eq!(ObjectClass::from_name(c.name()), Some(c));
        }
        assert_eq!(ObjectClass::from_name("teapot"), None);
    }

    #[test]
    fn errors_without_a_line_print_none() {
        // Regression: errors with no known line printed `s.toml:0:`.
        let text = "[robot]\nd6 = 0.1\n\n[sensor]\nblur_samples = 0\n";
        let e = SceneConfig::from_toml(text, Path::new("s.toml")).unwrap_err();
        assert!(e.to_string().starts_with("s.toml:4: [sensor]"), "{e}");
        let mut s = SceneConfig::default();
        s.sensor.blur_samples = 0;
        let e = s.validate(Path::new("s.toml"), "").unwrap_err().to_string();
        assert!(
            e.starts_with("s.toml: [sensor]") && !e.contains(":0:"),
            "{e}"
        );
        let e = SceneConfig::from_file(Path::new("/nonexistent/s.toml")).unwrap_err();
        assert!(matches!(e, Error::Scene { line: None, .. }), "{e:?}");
        assert!(!e.to_string().contains(":0:"), "{e}");
    }
}
