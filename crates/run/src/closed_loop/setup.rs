//! Before the first tick: the world with the target placed (its seeded start offset and
//! motion), the detector over the scene's classes, the taught desired view, the seeded start
//! joints and, with `clocks.latency_auto`, the latency measured from the detector.
//!
//! The desired view is taught as IBVS is used in practice: the arm is placed (by IK) at the view
//! of the target `desired_distance` away at `view_elevation` below the horizontal, looking at a
//! point 0.1 m above the target's frame; the hand camera renders it, the box centre is
//! back-projected at its depth and the view aimed there again (three passes); the target's box
//! and depth in the last pass are `s*`.

use super::{DetectorChoice, RunSpec, median_depth};
use crate::box_servo::{DesiredView, back_project};
use crate::detector::{Detector, Observation, boxes_of_ids};
use crate::error::{Error, Result};
use crate::scenario::{Scenario, Teach};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;
use std::time::Instant;
use vservo_robot::math::{JointVec, Vec3};
use vservo_robot::{AnalyticIk, Chain};
use vservo_sim::scene::MotionConfig;
use vservo_sim::world::{OBJECT_ID0, look_at};
use vservo_sim::{CameraId, World};
use vservo_vision::render::Frame as RenderFrame;

/// The world of a run and what the loop needs to know of its target.
pub(crate) struct Setup {
    pub world: World,
    /// Index of the target among the scene's objects.
    pub target: usize,
    /// Its class name (what the detector must report).
    pub class: String,
    /// Its id in the renderer's id buffer.
    pub id: u16,
    /// The seeded start joints.
    pub q_start: JointVec,
}

/// The scene with the target's seeded start offset and motion, the world, the start joints
/// (drawn from the same seeded stream, after the offset).
pub(crate) fn world(spec: &RunSpec) -> Result<Setup> {
    let sc = &spec.scenario;
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
    let mut scene = sc.scene()?;
    let target = scene
        .objects
        .iter()
        .position(|o| o.name == sc.target.name)
        .ok_or_else(|| Error::NoTarget(sc.target.name.clone()))?;
    let o = &mut scene.objects[target];
    let j = sc.target.start_jitter;
    o.position[0] += rng.random_range(-1.0..=1.0) * j;
    o.position[1] += rng.random_range(-1.0..=1.0) * j;
    o.motion = match &sc.target.motion {
        MotionConfig::Trajectory353 {
            seed,
            scale,
            slowdown,
        } => MotionConfig::Trajectory353 {
            seed: seed.wrapping_add(spec.seed),
            scale: *scale,
            slowdown: *slowdown,
        },
        m => m.clone(),
    };
    let class = o.class.name().to_owned();
    let source = crate::target::displacement_source;
    let scene_path = sc
        .scene_file
        .clone()
        .unwrap_or_else(|| Path::new("built-in scene").to_path_buf());
    let mut world = World::new(scene, &scene_path, Some(&source))?;
    world.set_time(0.0)?;
    let q_start = draw_start(world.chain(), sc, &mut rng)?;
    world.set_joints(&q_start)?;
    Ok(Setup {
        world,
        target,
        class,
        id: OBJECT_ID0 + target as u16,
        q_start,
    })
}

/// The run's detector: the oracle over every object the side camera sees, or a DETR folder
/// looking for `class`, focused on the target's region (`detection.roi`).
pub(crate) fn detector(
    spec: &RunSpec,
    world: &mut World,
    class: &str,
) -> Result<Box<dyn Detector>> {
    let sc = &spec.scenario;
    Ok(match &spec.detector {
        DetectorChoice::Oracle => {
            let side = world.intrinsics(CameraId::Side)?;
            let mut f = RenderFrame::new(&side);
            world.render(CameraId::Side, &mut f)?;
            let classes: Vec<(u16, String)> = world
                .truth(CameraId::Side, &f)?
                .into_iter()
                .enumerate()
                .map(|(i, t)| (OBJECT_ID0 + i as u16, t.class.to_string()))
                .collect();
            let mut cfg = sc.detection.oracle;
            cfg.seed = cfg.seed.wrapping_add(spec.seed);
            Box::new(crate::detector::OracleDetector::new(classes, cfg)?)
        }
        DetectorChoice::Detr(dir) => {
            let d =
                crate::detector::DetrDetector::load_for_class(dir, sc.detection.threshold, class)?;
            let focused = crate::detector::Focused::new(d, sc.detection.roi)?;
            Box::new(crate::detector::Refined::new(focused, sc.detection.refine)?)
        }
    })
}

/// The horizontal unit direction from `p` towards the robot base, turned by `azimuth` about z.
pub(crate) fn view_direction(
    chain: &Chain,
    p: &Vec3,
    azimuth: f64,
    elevation: f64,
) -> Result<Vec3> {
    let b = chain.base().translation.vector;
    let h = Vec3::new(b.x - p.x, b.y - p.y, 0.0)
        .try_normalize(1e-6)
        .ok_or_else(|| Error::Unreachable {
            what: "view pose",
            message: "the target stands over the robot base".into(),
        })?;
    let (s, c) = azimuth.sin_cos();
    let h = Vec3::new(c * h.x - s * h.y, s * h.x + c * h.y, 0.0);
    Ok(h * elevation.cos() + Vec3::z() * elevation.sin())
}

/// Joints placing the camera `distance` from `aim` along `dir`, looking at `aim` (IK nearest
/// `near`, within the limits).
pub(crate) fn look_at_q(
    chain: &Chain,
    ik: &AnalyticIk,
    aim: &Vec3,
    dir: &Vec3,
    distance: f64,
    near: &JointVec,
) -> Result<JointVec> {
    let eye = aim + dir * distance;
    let w_m_c = look_at([eye.x, eye.y, eye.z], [aim.x, aim.y, aim.z])?;
    let b_m_e = w_m_c * chain.e_m_c().inverse();
    let sol = ik
        .solve_nearest(&b_m_e, near)
        .map_err(|e| Error::Unreachable {
            what: "look-at pose",
            message: e.to_string(),
        })?;
    if !sol.within_limits {
        return Err(Error::Unreachable {
            what: "look-at pose",
            message: format!(
                "the IK solution nearest the current joints lies outside the joint limits (camera at {:.3}, {:.3}, {:.3} m)",
                eye.x, eye.y, eye.z
            ),
        });
    }
    Ok(sol.q)
}

pub(crate) fn target_box(frame: &RenderFrame, id: u16) -> Option<[f64; 4]> {
    boxes_of_ids(&frame.ids, frame.width, &[id])[0].map(|(b, _)| b)
}

/// Teaches the desired view (module doc).
pub(crate) fn teach(
    world: &mut World,
    target: usize,
    sc: &Scenario,
    ik: &AnalyticIk,
    frame: &mut RenderFrame,
) -> Result<DesiredView> {
    let chain = world.chain().clone();
    let q0 = world.joints();
    let p = world
        .object_pose(target)
        .ok_or_else(|| Error::NoTarget(sc.target.name.clone()))?
        .translation
        .vector;
    let ph = &sc.phases;
    let dir = view_direction(&chain, &p, ph.desired_azimuth, ph.view_elevation)?;
    let intr = world.intrinsics(CameraId::Hand)?;
    let id = OBJECT_ID0 + target as u16;
    let mut aim = p + Vec3::new(0.0, 0.0, 0.1);
    let mut near = JointVec::from(ph.view_q);
    let mut out = None;
    for pass in 0..3 {
        let q = look_at_q(&chain, ik, &aim, &dir, ph.desired_distance, &near).map_err(|e| {
            Error::Unreachable {
                what: "desired view",
                message: e.to_string(),
            }
        })?;
        world.set_joints(&q)?;
        world.render(CameraId::Hand, frame)?;
        let b = target_box(frame, id).ok_or_else(|| Error::Unreachable {
            what: "desired view",
            message: "the target is not visible from the desired view".into(),
        })?;
        let z =
            median_depth(frame, &b, sc.detection.depth_core).ok_or_else(|| Error::Unreachable {
                what: "desired view",
                message: "no depth on the target in the desired view".into(),
            })?;
        out = Some(DesiredView {
            box_px: b,
            z,
            q: q.into(),
        });
        if pass < 2 {
            let w_m_c = world.camera_pose(CameraId::Hand)?;
            let c = [(b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0];
            aim = back_project(&intr, &w_m_c, c[0], c[1], z);
            near = q;
        }
    }
    world.set_joints(&q0)?;
    out.ok_or_else(|| Error::Unreachable {
        what: "desired view",
        message: "not taught".into(),
    })
}

/// The desired view as the run's detector sees it ([`crate::scenario::Teach`]): its pick of the
/// target in `frame` (the taught view, rendered by [`teach`]), nearest the true box, with the
/// depth inside that box; the joints of `truth`.
pub(crate) fn teach_with_detector(
    detector: &mut dyn Detector,
    frame: &RenderFrame,
    sc: &Scenario,
    class: &str,
    truth: &DesiredView,
) -> Result<DesiredView> {
    let obs = Observation::of_frame(frame, u64::MAX - 1, crate::detector::Region::Full);
    let dets = detector.detect(&obs)?;
    let d = &sc.detection;
    let (picked, _) = super::pick(&dets, class, d.threshold, Some(&truth.box_px));
    let not_seen = || Error::Unreachable {
        what: "desired view",
        message: format!(
            "the detector does not see the {class} in the desired view (detection.teach = \"truth\" teaches the ground truth instead)"
        ),
    };
    let b = picked.ok_or_else(not_seen)?.box_px;
    Ok(DesiredView {
        box_px: b,
        z: median_depth(frame, &b, d.depth_core).unwrap_or(truth.z),
        q: truth.q,
    })
}

/// The law's `s*` ([`crate::scenario::Teach`]): `truth` (taught by [`teach`], rendered in
/// `frame`) or the detector's box there; with `auto`, a detector that does not see the target
/// leaves the truth and the reason (for the run's `teach` event).
pub(crate) fn law_desired(
    spec: &RunSpec,
    detector: &mut dyn Detector,
    frame: &RenderFrame,
    class: &str,
    truth: DesiredView,
) -> Result<(DesiredView, Option<String>)> {
    let teach = spec.scenario.detection.teach;
    let by_detector = match teach {
        Teach::Detector => true,
        Teach::Auto => matches!(spec.detector, DetectorChoice::Detr(_)),
        Teach::Truth => false,
    };
    if !by_detector {
        return Ok((truth, None));
    }
    match teach_with_detector(detector, frame, &spec.scenario, class, &truth) {
        Ok(d) => Ok((d, None)),
        Err(e) if teach == Teach::Auto => {
            Ok((truth, Some(format!("{e}; the ground truth's box is s*"))))
        }
        Err(e) => Err(e),
    }
}

/// Random start: `view_q` plus a seeded offset per joint, within the limits.
fn draw_start(chain: &Chain, sc: &Scenario, rng: &mut ChaCha8Rng) -> Result<JointVec> {
    let v = JointVec::from(sc.phases.view_q);
    chain
        .check_configuration(&v)
        .map_err(|e| Error::Unreachable {
            what: "phases.view_q",
            message: e.to_string(),
        })?;
    let s = sc.phases.start_spread;
    for _ in 0..1000 {
        let q = v + JointVec::from_fn(|_, _| rng.random_range(-1.0..=1.0) * s);
        if chain.check_configuration(&q).is_ok() {
            return Ok(q);
        }
    }
    Ok(v)
}

/// [`crate::scenario::Clocks::latency_auto`]: `⌈t · camera_hz⌉` frames (at most 60) for the
/// median time `t` of 5 detections of `frame` after one warm-up.
pub(crate) fn detector_latency(
    detector: &mut dyn Detector,
    frame: &RenderFrame,
    camera_hz: u32,
) -> Result<u32> {
    let obs = Observation::of_frame(frame, u64::MAX, crate::detector::Region::Full);
    detector.detect(&obs)?;
    let mut t: Vec<f64> = (0..5)
        .map(|_| {
            let t0 = Instant::now();
            detector.detect(&obs).map(|_| t0.elapsed().as_secs_f64())
        })
        .collect::<Result<_>>()?;
    t.sort_by(f64::total_cmp);
    Ok(latency_frames_for(t[2], camera_hz))
}

/// `⌈seconds · camera_hz⌉`, at most 60 frames.
#[must_use]
pub fn latency_frames_for(seconds: f64, camera_hz: u32) -> u32 {
    ((seconds * f64::from(camera_hz)).ceil().max(0.0) as u32).min(60)
}
