//! The world: the arm, the static furniture and the target objects at a time `t`, seen by the two
//! cameras. [`World::render`] reads as its stages: place everything at `t` → rasterise the chosen
//! camera → sensor effects → ground truth.
//!
//! Ids in the id buffer: 0 background, 1 floor, 2 table, 3 arm, `100 + i` object `i`.

use crate::error::{Error, Result};
use crate::objects::{self, Part};
use crate::scene::{CameraConfig, MotionConfig, ObjectClass, SceneConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr_free::gaussian;
use std::path::Path;
use std::sync::Arc;
use vservo_robot::math::{JointVec, Pose, Vec3};
use vservo_robot::{Chain, Frame as RobotFrame};
use vservo_vision::Intrinsics;
use vservo_vision::render::{Albedo, Clip, Frame, Instance, Mesh, Renderer, Texture};

/// First object id in the id buffer.
pub const OBJECT_ID0: u16 = 100;
/// Id of the arm's links.
pub const ARM_ID: u16 = 3;

/// Which camera.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CameraId {
    /// Eye-in-hand, on the flange.
    Hand,
    /// Fixed, at the side.
    Side,
}

/// Ground truth of one object in one frame.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ObjectTruth {
    /// Instance name.
    pub name: String,
    /// Class (its name is the VOC label).
    pub class: ObjectClass,
    /// Visible pixels.
    pub pixels: usize,
    /// Bounding box of the visible pixels, `[x_min, y_min, x_max, y_max]`, 0-based inclusive pixel
    /// indices; `None` when no pixel is visible.
    pub bbox: Option<[usize; 4]>,
    /// Visible fraction in [0, 1]: visible pixels over the pixels the object covers alone in the
    /// frame, times the part of its projected extent inside the image (1 = fully seen).
    pub visible_fraction: f64,
    /// Pose of the object frame in the camera frame, `c_m_o` (translation m, θu rad).
    pub c_t_o: [f64; 3],
    /// θu of `c_m_o` (rad).
    pub c_tu_o: [f64; 3],
    /// Clutter, never a label ([`ObjectConfig::distractor`](crate::scene::ObjectConfig::distractor)).
    pub distractor: bool,
}

struct SimObject {
    name: String,
    class: ObjectClass,
    distractor: bool,
    parts: Vec<Part>,
    start: Vec3,
    yaw: f64,
    motion: Motion,
}

enum Motion {
    Static,
    /// Polyline (start first) with cumulative arc lengths, speed, cyclic.
    Path {
        points: Vec<Vec3>,
        cum: Vec<f64>,
        speed: f64,
    },
    /// Sampled displacement at a fixed period (s).
    Samples {
        period: f64,
        displacement: Vec<Vec3>,
    },
}

impl Motion {
    fn offset(&self, start: &Vec3, t: f64) -> Vec3 {
        match self {
            Motion::Static => *start,
            Motion::Path { points, cum, speed } => {
                let total = *cum.last().unwrap_or(&0.0);
                if total <= 0.0 {
                    return *start;
                }
                let s = (t * speed).clamp(0.0, f64::MAX);
                let s = if points.first() == points.last() && points.len() > 2 {
                    s % total
                } else {
                    s.min(total)
                };
                let k = cum.partition_point(|&c| c <= s).clamp(1, points.len() - 1);
                let f = ((s - cum[k - 1]) / (cum[k] - cum[k - 1]).max(1e-12)).clamp(0.0, 1.0);
                points[k - 1] + (points[k] - points[k - 1]) * f
            }
            Motion::Samples {
                period,
                displacement,
            } => {
                if displacement.is_empty() {
                    return *start;
                }
                let x = (t / period).max(0.0);
                let k = (x.floor() as usize).min(displacement.len() - 1);
                let next = (k + 1).min(displacement.len() - 1);
                let f = (x - k as f64).clamp(0.0, 1.0);
                start + displacement[k] + (displacement[next] - displacement[k]) * f
            }
        }
    }
}

/// The simulated world.
pub struct World {
    config: SceneConfig,
    chain: Chain,
    q: JointVec,
    time: f64,
    objects: Vec<SimObject>,
    statics: Vec<(Part, u16)>,
    arm_links: Vec<(Arc<Mesh>, usize)>,
    arm_joint: Arc<Mesh>,
    arm_albedo: Albedo,
    renderer: Renderer,
    scratch: Frame,
}

/// What `render` and `truth` both need of a camera at the current state.
struct CameraSetup {
    intr: Intrinsics,
    clip: Clip,
    /// The camera's pose in the world.
    w_m_c: Pose,
    /// Frame rate (Hz), for motion blur.
    rate_hz: f64,
}

/// A displacement provider for `trajectory353` motion: `(seed) → (period, displacements)`,
/// injected by the caller so the simulator does not depend on the planner.
pub type TrajectorySource<'a> = &'a dyn Fn(u64) -> Result<(f64, Vec<Vec3>)>;

fn intrinsics(c: &CameraConfig) -> Result<Intrinsics> {
    Ok(Intrinsics::from_hfov(c.width, c.height, c.hfov)?)
}

/// The pose `w_m_c` of a camera at `eye` looking at `target`: optical axis z along the view,
/// image y pointing as close to world −z as possible (x right).
pub fn look_at(eye: [f64; 3], target: [f64; 3]) -> Result<Pose> {
    let (e, t) = (Vec3::from(eye), Vec3::from(target));
    let z = (t - e)
        .try_normalize(1e-9)
        .ok_or_else(|| Error::Invalid("camera eye and target coincide".into()))?;
    let down = -Vec3::z();
    let x = down
        .cross(&z)
        .try_normalize(1e-9)
        .ok_or_else(|| Error::Invalid("camera looks straight up or down; move the eye".into()))?;
    let y = z.cross(&x);
    let r = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[x, y, z]));
    Ok(Pose::from_parts(
        e.into(),
        nalgebra::UnitQuaternion::from_rotation_matrix(&r),
    ))
}

impl World {
    /// Builds the world of `config`; `scene_path` anchors relative mesh files; `trajectories`
    /// supplies `trajectory353` motions (an error if one is used without it).
    pub fn new(
        config: SceneConfig,
        scene_path: &Path,
        trajectories: Option<TrajectorySource<'_>>,
    ) -> Result<Self> {
        config.validate(scene_path, "")?;
        let chain = Chain::preset(&config.robot.preset, config.robot.d6)?;
        let q = JointVec::from_column_slice(&config.robot.q);
        chain.check_configuration(&q)?;
        let mut statics = Vec::new();
        if config.floor.draw {
            let f = &config.floor;
            let tex = Texture::checker(f.squares, f.colours[0], f.colours[1]);
            statics.push((
                Part {
                    mesh: Arc::new(Mesh::plane(f.size, f.size)),
                    o_m_p: Pose::identity(),
                    albedo: Albedo::Texture {
                        texture: Arc::new(tex),
                        scale: 1.0,
                    },
                },
                1,
            ));
        }
        if config.table.draw {
            let t = &config.table;
            let [cx, cy] = t.centre;
            let top = 0.04;
            let albedo = Albedo::Color(t.colour);
            statics.push((
                Part {
                    mesh: Arc::new(Mesh::cuboid(t.size[0], t.size[1], top)),
                    o_m_p: Pose::translation(cx, cy, t.height - top / 2.0),
                    albedo: albedo.clone(),
                },
                2,
            ));
            let leg_h = t.height - top;
            for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
                let (x, y) = (
                    cx + sx * (t.size[0] / 2.0 - 0.05),
                    cy + sy * (t.size[1] / 2.0 - 0.05),
                );
                statics.push((
                    Part {
                        mesh: Arc::new(Mesh::cuboid(0.05, 0.05, leg_h)),
                        o_m_p: Pose::translation(x, y, leg_h / 2.0),
                        albedo: albedo.clone(),
                    },
                    2,
                ));
            }
        }
        let mut objects = Vec::new();
        for c in &config.objects {
            let start = Vec3::from(c.position);
            let motion = match &c.motion {
                MotionConfig::Static => Motion::Static,
                MotionConfig::Waypoints {
                    points,
                    speed,
                    cyclic,
                } => {
                    let mut pts = vec![start];
                    pts.extend(points.iter().map(|p| Vec3::from(*p)));
                    if *cyclic {
                        pts.push(start);
                    }
                    let mut cum = vec![0.0];
                    for w in pts.windows(2) {
                        cum.push(cum.last().copied().unwrap_or(0.0) + (w[1] - w[0]).norm());
                    }
                    Motion::Path {
                        points: pts,
                        cum,
                        speed: *speed,
                    }
                }
                MotionConfig::Trajectory353 {
                    seed,
                    scale,
                    slowdown,
                } => {
                    let source = trajectories.ok_or_else(|| {
                        Error::Invalid(format!(
                            "object `{}`: trajectory353 motion needs the planner",
                            c.name
                        ))
                    })?;
                    let (period, disp) = source(*seed)?;
                    Motion::Samples {
                        period: period * slowdown,
                        displacement: disp.into_iter().map(|d| d * *scale).collect(),
                    }
                }
            };
            objects.push(SimObject {
                name: c.name.clone(),
                class: c.class,
                distractor: c.distractor,
                parts: objects::build(c, scene_path)?,
                start,
                yaw: c.yaw,
                motion,
            });
        }
        let r = config.robot.link_radius;
        let links = Self::link_lengths(&chain, &q);
        let arm_links = links
            .iter()
            .enumerate()
            .filter(|(_, l)| **l > 1e-6)
            .map(|(i, l)| (Arc::new(Mesh::cylinder(r, *l, 24)), i))
            .collect();
        let hand = intrinsics(&config.hand_camera)?;
        Ok(Self {
            arm_albedo: Albedo::Color(config.robot.colour),
            config,
            chain,
            q,
            time: 0.0,
            objects,
            statics,
            arm_links,
            arm_joint: Arc::new(Mesh::sphere(r * 1.15, 10, 16)),
            renderer: Renderer::new(),
            scratch: Frame::new(&hand),
        })
    }

    /// The default world (the built-in scene).
    pub fn default_world(trajectories: Option<TrajectorySource<'_>>) -> Result<Self> {
        Self::new(
            SceneConfig::default(),
            Path::new("default-scene.toml"),
            trajectories,
        )
    }

    /// The world of the scene file `scene`, or the built-in one when `None` (what every command
    /// with a `--scene FILE` option loads).
    ///
    /// # Errors
    /// The file's read, parse and validation errors, naming it (and the line when known).
    pub fn load(scene: Option<&Path>, trajectories: Option<TrajectorySource<'_>>) -> Result<Self> {
        match scene {
            Some(p) => Self::new(SceneConfig::from_file(p)?, p, trajectories),
            None => Self::default_world(trajectories),
        }
    }

    /// Segment lengths between consecutive joint origins, base first (constant for a rigid arm).
    fn link_lengths(chain: &Chain, q: &JointVec) -> Vec<f64> {
        let pts = Self::joint_points(chain, q);
        pts.windows(2).map(|w| (w[1] - w[0]).norm()).collect()
    }

    /// The base, the origins of frames 1…6 and, between frames with both a and d, the elbow of
    /// the DH offset (so a link is drawn as its d then its a).
    fn joint_points(chain: &Chain, q: &JointVec) -> Vec<Vec3> {
        let links = chain.fk_links(q);
        let mut pts = vec![chain.base().translation.vector, Vec3::zeros()];
        pts[1] = pts[0];
        let mut prev = *chain.base();
        for l in links.iter() {
            // The point after Tz(d), before Tx(a): on the previous z axis.
            let d =
                (l.translation.vector - prev.translation.vector).dot(&(prev.rotation * Vec3::z()));
            pts.push(prev.translation.vector + prev.rotation * Vec3::z() * d);
            pts.push(l.translation.vector);
            prev = *l;
        }
        pts
    }

    /// The scene this world was built from.
    #[must_use]
    pub fn config(&self) -> &SceneConfig {
        &self.config
    }
    /// The robot model.
    #[must_use]
    pub fn chain(&self) -> &Chain {
        &self.chain
    }
    /// Current joint angles (rad).
    #[must_use]
    pub fn joints(&self) -> JointVec {
        self.q
    }
    /// Current time (s).
    #[must_use]
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Moves the arm; fails outside the joint limits.
    pub fn set_joints(&mut self, q: &JointVec) -> Result<()> {
        self.chain.check_configuration(q)?;
        self.q = *q;
        Ok(())
    }

    /// Sets the time (s) the objects are placed at.
    pub fn set_time(&mut self, t: f64) -> Result<()> {
        if !t.is_finite() {
            return Err(Error::Invalid(format!("time {t} is not finite")));
        }
        self.time = t;
        Ok(())
    }

    /// Advances time by `dt` (s).
    pub fn step(&mut self, dt: f64) -> Result<()> {
        self.set_time(self.time + dt)
    }

    /// Pose of object `i` in the world at the current time.
    #[must_use]
    pub fn object_pose(&self, i: usize) -> Option<Pose> {
        let o = self.objects.get(i)?;
        let p = o.motion.offset(&o.start, self.time);
        Some(Pose::from_parts(
            p.into(),
            nalgebra::UnitQuaternion::from_axis_angle(&Vec3::z_axis(), o.yaw),
        ))
    }

    /// Number of target objects.
    #[must_use]
    pub fn object_count(&self) -> usize {
        self.objects.len()
    }

    /// The camera's intrinsics.
    pub fn intrinsics(&self, cam: CameraId) -> Result<Intrinsics> {
        intrinsics(self.camera_config(cam))
    }

    fn camera_config(&self, cam: CameraId) -> &CameraConfig {
        match cam {
            CameraId::Hand => &self.config.hand_camera,
            CameraId::Side => &self.config.side_camera,
        }
    }

    /// Pose of the camera in the world, `w_m_c`.
    pub fn camera_pose(&self, cam: CameraId) -> Result<Pose> {
        match cam {
            CameraId::Hand => Ok(self.chain.fk_frame(&self.q, RobotFrame::Camera)),
            CameraId::Side => {
                let c = &self.config.side_camera;
                look_at(
                    c.eye.unwrap_or([2.0, -2.0, 1.5]),
                    c.target.unwrap_or([1.0, 0.0, 0.8]),
                )
            }
        }
    }

    /// Intrinsics, clip range, pose and rate of `cam` now: one set-up for `render` and `truth`.
    fn camera_setup(&self, cam: CameraId) -> Result<CameraSetup> {
        let cc = self.camera_config(cam);
        Ok(CameraSetup {
            intr: intrinsics(cc)?,
            clip: Clip {
                near: cc.near,
                far: cc.far,
            },
            w_m_c: self.camera_pose(cam)?,
            rate_hz: cc.rate_hz,
        })
    }

    fn instances(&self, only: Option<usize>) -> Vec<Instance<'_>> {
        let mut out = Vec::new();
        if only.is_none() {
            for (p, id) in &self.statics {
                out.push(Instance {
                    mesh: &p.mesh,
                    w_m_o: p.o_m_p,
                    albedo: &p.albedo,
                    id: *id,
                });
            }
            if self.config.robot.draw {
                let pts = Self::joint_points(&self.chain, &self.q);
                for (mesh, k) in &self.arm_links {
                    let (a, b) = (pts[*k], pts[*k + 1]);
                    let dir = (b - a).normalize();
                    let rot = nalgebra::UnitQuaternion::rotation_between(&Vec3::z(), &dir)
                        .unwrap_or_else(|| {
                            nalgebra::UnitQuaternion::from_axis_angle(
                                &Vec3::x_axis(),
                                std::f64::consts::PI,
                            )
                        });
                    out.push(Instance {
                        mesh,
                        w_m_o: Pose::from_parts(((a + b) / 2.0).into(), rot),
                        albedo: &self.arm_albedo,
                        id: ARM_ID,
                    });
                }
                for p in pts.iter().skip(1).take(pts.len().saturating_sub(2)) {
                    out.push(Instance {
                        mesh: &self.arm_joint,
                        w_m_o: Pose::from_parts((*p).into(), nalgebra::UnitQuaternion::identity()),
                        albedo: &self.arm_albedo,
                        id: ARM_ID,
                    });
                }
            }
        }
        for (i, o) in self.objects.iter().enumerate() {
            if only.is_some_and(|k| k != i) {
                continue;
            }
            let Some(w_m_o) = self.object_pose(i) else {
                continue;
            };
            for p in &o.parts {
                out.push(Instance {
                    mesh: &p.mesh,
                    w_m_o: w_m_o * p.o_m_p,
                    albedo: &p.albedo,
                    id: OBJECT_ID0 + i as u16,
                });
            }
        }
        out
    }

    /// Renders camera `cam` at the current time into `frame`, with the scene's sensor effects.
    ///
    /// The sensor noise is drawn from the scene's noise seed, the camera and the current time,
    /// so a frame is the same whatever was rendered before it (or how often).
    pub fn render(&mut self, cam: CameraId, frame: &mut Frame) -> Result<()> {
        let CameraSetup {
            intr,
            clip,
            w_m_c,
            rate_hz,
        } = self.camera_setup(cam)?;
        let lighting = self.config.lighting.clone();
        let blur = self.config.sensor.blur_samples.max(1);
        if blur == 1 {
            let mut r = std::mem::take(&mut self.renderer);
            let inst = self.instances(None);
            r.render(&intr, &w_m_c, clip, &inst, &lighting, frame);
            drop(inst);
            self.renderer = r;
        } else {
            // Motion blur: average `blur` renders spread over one frame period ending now.
            let t0 = self.time;
            let mut acc = vec![0.0f32; intr.width_px as usize * intr.height_px as usize * 3];
            let mut r = std::mem::take(&mut self.renderer);
            for k in 0..blur {
                self.time = t0 - (blur - 1 - k) as f64 / (blur as f64 * rate_hz);
                let inst = self.instances(None);
                r.render(&intr, &w_m_c, clip, &inst, &lighting, frame);
                for (a, v) in acc.iter_mut().zip(&frame.rgb) {
                    *a += f32::from(*v);
                }
            }
            self.renderer = r;
            self.time = t0;
            for (o, a) in frame.rgb.iter_mut().zip(&acc) {
                *o = (a / blur as f32).round().clamp(0.0, 255.0) as u8;
            }
        }
        self.apply_noise(cam, frame);
        Ok(())
    }

    /// Adds the sensor noise of `cam` at the current time: ChaCha8 keyed by (noise seed,
    /// camera), stream = the bits of the time (s).
    fn apply_noise(&self, cam: CameraId, frame: &mut Frame) {
        let s = &self.config.sensor;
        if s.pixel_noise <= 0.0 && s.depth_noise <= 0.0 {
            return;
        }
        let mut key = [0u8; 32];
        key[..8].copy_from_slice(&s.seed.to_le_bytes());
        key[8] = match cam {
            CameraId::Hand => 1,
            CameraId::Side => 2,
        };
        let mut rng = ChaCha8Rng::from_seed(key);
        rng.set_stream(self.time.to_bits());
        if s.pixel_noise > 0.0 {
            for v in &mut frame.rgb {
                *v = (f64::from(*v) + s.pixel_noise * gaussian(&mut rng))
                    .round()
                    .clamp(0.0, 255.0) as u8;
            }
        }
        if s.depth_noise > 0.0 {
            for z in &mut frame.depth {
                if z.is_finite() {
                    *z = (f64::from(*z) + s.depth_noise * gaussian(&mut rng)).max(0.0) as f32;
                }
            }
        }
    }

    /// Ground truth of every object for a frame rendered by [`World::render`] from `cam`.
    pub fn truth(&mut self, cam: CameraId, frame: &Frame) -> Result<Vec<ObjectTruth>> {
        let CameraSetup {
            intr, clip, w_m_c, ..
        } = self.camera_setup(cam)?;
        let c_m_w = w_m_c.inverse();
        let n = self.objects.len();
        let mut count = vec![0usize; n];
        let mut bbox = vec![[usize::MAX, usize::MAX, 0, 0]; n];
        for (i, &id) in frame.ids.iter().enumerate() {
            if id >= OBJECT_ID0 && ((id - OBJECT_ID0) as usize) < n {
                let k = (id - OBJECT_ID0) as usize;
                let (x, y) = (i % frame.width, i / frame.width);
                count[k] += 1;
                let b = &mut bbox[k];
                b[0] = b[0].min(x);
                b[1] = b[1].min(y);
                b[2] = b[2].max(x);
                b[3] = b[3].max(y);
            }
        }
        let lighting = self.config.lighting.clone();
        let mut out = Vec::with_capacity(n);
        let mut scratch = std::mem::replace(&mut self.scratch, Frame::new(&intr));
        let mut r = std::mem::take(&mut self.renderer);
        for k in 0..n {
            let w_m_o = self.object_pose(k).unwrap_or_else(Pose::identity);
            let c_m_o = c_m_w * w_m_o;
            let mut fraction = 0.0;
            if count[k] > 0 {
                let inst = self.instances(Some(k));
                r.render(&intr, &w_m_c, clip, &inst, &lighting, &mut scratch);
                let alone = scratch
                    .ids
                    .iter()
                    .filter(|&&i| i == OBJECT_ID0 + k as u16)
                    .count();
                // Truncation: share of the projected extent (vertices in front) inside the image.
                let (mut u0, mut v0, mut u1, mut v1) = (
                    f64::INFINITY,
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                    f64::NEG_INFINITY,
                );
                for p in &self.objects[k].parts {
                    for v in &p.mesh.positions {
                        let c = (c_m_o * p.o_m_p)
                            .transform_point(&nalgebra::Point3::from(Vec3::from(*v)));
                        if c.z > clip.near {
                            let (u, vv) = (
                                intr.cx_px + intr.fx_px * c.x / c.z,
                                intr.cy_px + intr.fy_px * c.y / c.z,
                            );
                            u0 = u0.min(u);
                            v0 = v0.min(vv);
                            u1 = u1.max(u);
                            v1 = v1.max(vv);
                        }
                    }
                }
                let area = (u1 - u0).max(0.0) * (v1 - v0).max(0.0);
                let (w, h) = (f64::from(intr.width_px), f64::from(intr.height_px));
                let inside =
                    (u1.min(w) - u0.max(0.0)).max(0.0) * (v1.min(h) - v0.max(0.0)).max(0.0);
                let in_image = if area > 0.0 {
                    (inside / area).min(1.0)
                } else {
                    1.0
                };
                fraction = (count[k] as f64 / alone.max(1) as f64).min(1.0) * in_image;
            }
            let tu = c_m_o.rotation.scaled_axis();
            let t = c_m_o.translation.vector;
            out.push(ObjectTruth {
                name: self.objects[k].name.clone(),
                class: self.objects[k].class,
                pixels: count[k],
                bbox: (count[k] > 0).then_some(bbox[k]),
                visible_fraction: fraction,
                c_t_o: [t.x, t.y, t.z],
                c_tu_o: [tu.x, tu.y, tu.z],
                distractor: self.objects[k].distractor,
            });
        }
        self.renderer = r;
        self.scratch = scratch;
        Ok(out)
    }
}

/// A standard normal sampler (Box–Muller), so the crate needs no `rand_distr`.
mod rand_distr_free {
    use rand::Rng;

    /// One draw from N(0, 1).
    pub fn gaussian<R: Rng + ?Sized>(rng: &mut R) -> f64 {
        let u1: f64 = rng.random_range(f64::MIN_POSITIVE..1.0);
        let u2: f64 = rng.random();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}
