//! `sim play`: a scene played for a while at the cameras' rate, written as image sequences and
//! one animation; and `sim render`'s single view ([`snapshot`]).
//!
//! Frame `k` is rendered at time `t_k = k / rate` (the hand camera's rate, Table 5: 30 Hz), from
//! both cameras, into `DIR/hand/NNNNN.png` and `DIR/side/NNNNN.png`; `DIR/play.png` is an
//! animated PNG of both views side by side at half size, looping, at the same rate. Every file is
//! written atomically.

use crate::error::{Error, Result};
use crate::output;
use crate::world::{CameraId, World};
use std::path::{Path, PathBuf};
use vservo_vision::render::Frame;

/// What [`play`] wrote.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PlaySummary {
    /// Frames per camera.
    pub frames: usize,
    /// Frame rate (Hz).
    pub rate_hz: f64,
    /// The animation, `DIR/play.png`.
    pub animation: PathBuf,
}

/// What [`snapshot`] wrote and saw.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Snapshot {
    /// The camera.
    pub camera: CameraId,
    /// The world time of the view (s).
    pub time: f64,
    /// The colour PNG written.
    pub image: PathBuf,
    /// Image width (px).
    pub width: usize,
    /// Image height (px).
    pub height: usize,
    /// The ground truth of every object in the view ([`World::truth`]).
    pub objects: Vec<crate::world::ObjectTruth>,
}

/// One view of `world` as it stands (joints and time already set): camera `cam` rendered into
/// the RGB PNG `image` and, when given, the 16-bit depth PNG `depth` (mm), with the objects'
/// ground truth in that frame.
///
/// # Errors
/// Render and write errors naming the file.
pub fn snapshot(
    world: &mut World,
    cam: CameraId,
    image: &Path,
    depth: Option<&Path>,
) -> Result<Snapshot> {
    let mut frame = Frame::new(&world.intrinsics(cam)?);
    world.render(cam, &mut frame)?;
    output::write_rgb_png(image, &frame)?;
    if let Some(d) = depth {
        output::write_depth_png(d, &frame)?;
    }
    Ok(Snapshot {
        camera: cam,
        time: world.time(),
        image: image.to_path_buf(),
        width: frame.width,
        height: frame.height,
        objects: world.truth(cam, &frame)?,
    })
}

/// Plays `world` for `seconds` (s, > 0) from t = 0 and writes the frames under `dir`;
/// `progress(done, total)` is called after each frame.
///
/// # Errors
/// [`Error::Invalid`] for a non-positive or non-finite duration; render and write errors naming
/// the file.
pub fn play(
    world: &mut World,
    seconds: f64,
    dir: &Path,
    progress: &dyn Fn(usize, usize),
) -> Result<PlaySummary> {
    if !(seconds > 0.0 && seconds.is_finite()) {
        return Err(Error::Invalid(format!(
            "the play duration must be positive, got {seconds} s"
        )));
    }
    let rate = world.config().hand_camera.rate_hz;
    let n = (seconds * rate).round().max(1.0) as usize;
    let mut hand = Frame::new(&world.intrinsics(CameraId::Hand)?);
    let mut side = Frame::new(&world.intrinsics(CameraId::Side)?);
    let mut anim = Vec::with_capacity(n);
    let mut size = (0, 0);
    for k in 0..n {
        world.set_time(k as f64 / rate)?;
        world.render(CameraId::Hand, &mut hand)?;
        world.render(CameraId::Side, &mut side)?;
        output::write_rgb_png(&dir.join("hand").join(format!("{k:05}.png")), &hand)?;
        output::write_rgb_png(&dir.join("side").join(format!("{k:05}.png")), &side)?;
        let (w, h, both) = output::side_by_side(&hand, &side);
        let (hw, hh, small) = output::half(w, h, &both);
        size = (hw, hh);
        anim.push(small);
        progress(k + 1, n);
    }
    let animation = dir.join("play.png");
    output::write_apng(&animation, size.0, size.1, &anim, rate.round() as u16)?;
    Ok(PlaySummary {
        frames: n,
        rate_hz: rate,
        animation,
    })
}
