//! The detection stage: an RGB-D frame in, boxes with class and score out.
//!
//! [`Detector`] is the one interface of the loop to any detector (the oracle here, a DETR of
//! `crates/detect` through the same trait). Boxes are `[u0, v0, u1, v1]` in continuous pixel
//! coordinates of the image, pixel `(i, j)` spanning `[i, i + 1) × [j, j + 1)` (the convention
//! of `vservo_vision::pinhole`), so a box covering pixel columns `a…b` inclusive is `[a, b + 1)`.
//!
//! [`OracleDetector`] reads the renderer's instance ids (ground truth) and adds configurable
//! corruption, so that detection error and control error can be told apart:
//! - `edge_noise_px`: independent Gaussian noise σ on each of the four edges (px);
//! - `jitter_px`: one Gaussian shift σ of the whole box per frame, per axis (px);
//! - `dropout`: probability that a frame's detection of an object is missed;
//! - `min_pixels`: objects with fewer visible pixels are not detected.
//!
//! Its noise is drawn from ChaCha8 seeded by `(seed, frame index)`, so a run is reproducible.
//!
//! [`Focused`] wraps a learned detector with *detection where the target is*: the loop names a
//! [`Region`] per frame, and the wrapper runs its detector on
//! - [`Region::Around`]: a window around the box where the target is expected, `context` times its
//!   size, at least the detector's input size `(iw, ih)` and of its aspect, inside the frame
//!   ([`roi_window`]); the detector resizes the window to its input, so a small target is seen at
//!   up to native resolution instead of at the full frame's scale `iw / W`;
//! - [`Region::Tiles`]: windows of exactly the input size at native resolution overlapping by
//!   half ([`tiles`]), plus the whole frame for objects larger than half a tile; a detection
//!   touching a tile's inner edge (cut by it) is dropped, and the rest are merged per class by
//!   greedy non-maximum suppression at IoU ½, the higher score kept;
//! - [`Region::Full`]: the whole frame.
//!
//! A window's boxes map back to the frame exactly: `u = u_window + x₀`, `v = v_window + y₀`
//! (pixel coordinates of the window are those of the frame shifted by its integer origin).
//!
//! [`Refined`] wraps a detector with the *refinement stage* (`[detection.refine]`): each box is
//! replaced by the box of the object it points at in the depth image, found by
//! [`vservo_vision::segment::segment_box`] (the support plane removed, the rest split at depth
//! edges, the component that overlaps the box most). A box with no such object is tried once
//! more from the last refined box of its class, when that is at most `track_frames` frames old
//! and overlaps it (the detector's box can slip off an object the image's edge cuts, while the
//! object itself has moved a few pixels); failing that, the box is kept as the detector gave it.
//! The detector alone decides whether, *what* and *where* there is (nothing is reported that it
//! did not see); the depth image decides the edges, so the box no longer carries the detector's
//! view-dependent bias of a few pixels.

use crate::error::Result;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// One camera frame as the detector sees it.
#[derive(Debug, Clone, Copy)]
pub struct Observation<'a> {
    /// Width (px).
    pub width: usize,
    /// Height (px).
    pub height: usize,
    /// RGB8, row-major, 3 bytes per pixel.
    pub rgb: &'a [u8],
    /// Metric depth (m) per pixel; non-finite where nothing is seen.
    pub depth: &'a [f32],
    /// The renderer's instance id per pixel. Ground truth: only the oracle may read it.
    pub truth_ids: Option<&'a [u16]>,
    /// Index of the frame in the run (0-based), for seeded noise.
    pub frame_index: u64,
    /// Where to look (a [`Focused`] detector reads it; others see the whole frame).
    pub region: Region,
    /// The size `[width, height]` a learned detector resizes this image to; `None`: its own
    /// pre-processing's (a [`Focused`] detector sets it for the window around the target).
    pub resize: Option<[usize; 2]>,
}

impl<'a> Observation<'a> {
    /// A rendered frame with its ground-truth ids (the oracle reads them), looked at in
    /// `region`.
    #[must_use]
    pub fn of_frame(
        frame: &'a vservo_vision::render::Frame,
        frame_index: u64,
        region: Region,
    ) -> Self {
        Self {
            width: frame.width,
            height: frame.height,
            rgb: &frame.rgb,
            depth: &frame.depth,
            truth_ids: Some(&frame.ids),
            frame_index,
            region,
            resize: None,
        }
    }
}

/// Where in a frame a [`Focused`] detector looks (module doc).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Region {
    /// The whole frame.
    #[default]
    Full,
    /// A window around this box `[u0, v0, u1, v1]` (px), where the target is expected.
    Around([f64; 4]),
    /// Overlapping native-resolution tiles and the whole frame: a search.
    Tiles,
}

/// How a [`Focused`] detector looks (`[detection.roi]` of a scenario).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RoiConfig {
    /// Look where the target is (windows and tiles); false: always the whole frame. Default
    /// true.
    pub enabled: bool,
    /// The detector's input `[width, height]` (px): the smallest window and the tile size.
    /// Default `[320, 240]`, the servo detector's training crop.
    pub input: [usize; 2],
    /// Window size over the expected box's size. Default 3.
    pub context: f64,
    /// Frames without a detection after which the whole frame is searched again. Default 3.
    pub max_misses: u32,
    /// Search with tiles (the side camera's acquisition) rather than the whole frame. Default
    /// true.
    pub tiles: bool,
    /// The size `[width, height]` a DETR resizes the window around the target to (px; its
    /// cost scales with the pixels). Default `[320, 240]`, `input`.
    pub window_input: [usize; 2],
}

impl Default for RoiConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            input: [320, 240],
            context: 3.0,
            max_misses: 3,
            tiles: true,
            window_input: [320, 240],
        }
    }
}

impl RoiConfig {
    /// Checks every range.
    pub fn validate(&self) -> Result<()> {
        if self.input.contains(&0)
            || self.window_input.contains(&0)
            || !(self.context.is_finite() && self.context >= 1.0)
        {
            return Err(crate::error::invalid(
                "detection.roi",
                format!(
                    "input {:?} and window_input {:?} must be positive and context {} finite and ≥ 1",
                    self.input, self.window_input, self.context
                ),
            ));
        }
        Ok(())
    }

    /// The region of a hand-camera frame: around `last` while it is at most `max_misses`
    /// frames old, else the whole frame.
    #[must_use]
    pub fn region(&self, last: Option<[f64; 4]>, misses: u32) -> Region {
        match last {
            Some(b) if self.enabled && misses <= self.max_misses => Region::Around(b),
            _ => Region::Full,
        }
    }

    /// The region of a search: tiles when enabled, else the whole frame.
    #[must_use]
    pub fn search(&self) -> Region {
        if self.enabled && self.tiles {
            Region::Tiles
        } else {
            Region::Full
        }
    }
}

/// A window of the frame in integer pixels.
pub use vservo_detect::crop::Window;
use vservo_detect::crop::crop_plane;

/// The window around `b` (module doc): centred on it, `context ×` its size, at least `input`
/// and of its aspect, at most the largest such window inside the `frame`, shifted inside it.
#[must_use]
pub fn roi_window(b: &[f64; 4], frame: (usize, usize), input: [usize; 2], context: f64) -> Window {
    let (fw, fh) = frame;
    let aspect = input[0] as f64 / input[1] as f64;
    let need_w = (context * (b[2] - b[0]))
        .max(context * (b[3] - b[1]) * aspect)
        .max(input[0] as f64);
    let w = need_w.min(fw as f64).min(fh as f64 * aspect);
    let width = (w.round() as usize).clamp(1, fw);
    let height = ((w / aspect).round() as usize).clamp(1, fh);
    let origin = |centre: f64, len: usize, extent: usize| {
        let x = (centre - len as f64 / 2.0).round().max(0.0) as usize;
        x.min(extent - len)
    };
    Window {
        x0: origin((b[0] + b[2]) / 2.0, width, fw),
        y0: origin((b[1] + b[3]) / 2.0, height, fh),
        width,
        height,
    }
}

/// Tiles of exactly `input` (at most the frame) covering the frame, overlapping by half; the
/// last row and column end at the frame's edge.
#[must_use]
pub fn tiles(frame: (usize, usize), input: [usize; 2]) -> Vec<Window> {
    let axis = |extent: usize, len: usize| -> Vec<usize> {
        let len = len.min(extent);
        let step = (len / 2).max(1);
        let mut v: Vec<usize> = (0..)
            .map(|k| k * step)
            .take_while(|&x| x + len < extent)
            .collect();
        v.push(extent - len);
        v
    };
    let (tw, th) = (input[0].min(frame.0), input[1].min(frame.1));
    let mut out = Vec::new();
    for &y0 in &axis(frame.1, th) {
        for &x0 in &axis(frame.0, tw) {
            out.push(Window {
                x0,
                y0,
                width: tw,
                height: th,
            });
        }
    }
    out
}

/// Greedy per-class non-maximum suppression: highest score first, a detection overlapping a
/// kept one of its class by IoU > `max_iou` is dropped.
#[must_use]
pub fn suppress(mut dets: Vec<Detection>, max_iou: f64) -> Vec<Detection> {
    dets.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut kept: Vec<Detection> = Vec::with_capacity(dets.len());
    for d in dets {
        if kept
            .iter()
            .all(|k| k.class != d.class || iou(&k.box_px, &d.box_px) <= max_iou)
        {
            kept.push(d);
        }
    }
    kept
}

/// A detector that looks where the target is (module doc).
pub struct Focused<D> {
    inner: D,
    roi: RoiConfig,
}

impl<D: Detector> Focused<D> {
    /// `inner` focused by `roi`.
    pub fn new(inner: D, roi: RoiConfig) -> Result<Self> {
        roi.validate()?;
        Ok(Self { inner, roi })
    }

    /// The detections of `win` of `obs`, in frame pixels, resized to `resize` (or the inner
    /// detector's own size).
    fn detect_in(
        &mut self,
        obs: &Observation<'_>,
        win: &Window,
        resize: Option<[usize; 2]>,
    ) -> Result<Vec<Detection>> {
        let (rgb, depth) = (
            crop_plane(obs.rgb, obs.width, 3, win),
            crop_plane(obs.depth, obs.width, 1, win),
        );
        let ids = obs.truth_ids.map(|ids| crop_plane(ids, obs.width, 1, win));
        let sub = Observation {
            width: win.width,
            height: win.height,
            rgb: &rgb,
            depth: &depth,
            truth_ids: ids.as_deref(),
            frame_index: obs.frame_index,
            region: Region::Full,
            resize,
        };
        let (dx, dy) = (win.x0 as f64, win.y0 as f64);
        Ok(self
            .inner
            .detect(&sub)?
            .into_iter()
            .map(|mut d| {
                let [u0, v0, u1, v1] = d.box_px;
                d.box_px = [u0 + dx, v0 + dy, u1 + dx, v1 + dy];
                d
            })
            .collect())
    }

    /// The search of module doc: every tile, cut detections dropped, and the whole frame.
    fn search(&mut self, obs: &Observation<'_>) -> Result<Vec<Detection>> {
        let (fw, fh) = (obs.width as f64, obs.height as f64);
        let mut all = self.inner.detect(&Observation {
            region: Region::Full,
            resize: None,
            ..*obs
        })?;
        for win in tiles((obs.width, obs.height), self.roi.input) {
            let (x0, y0) = (win.x0 as f64, win.y0 as f64);
            let (x1, y1) = (x0 + win.width as f64, y0 + win.height as f64);
            // 1 px of slack: a box ending on a tile's inner edge is cut by it
            let cut = |d: &Detection| {
                let [u0, v0, u1, v1] = d.box_px;
                (x0 > 0.0 && u0 <= x0 + 1.0)
                    || (y0 > 0.0 && v0 <= y0 + 1.0)
                    || (x1 < fw && u1 >= x1 - 1.0)
                    || (y1 < fh && v1 >= y1 - 1.0)
            };
            all.extend(
                self.detect_in(obs, &win, None)?
                    .into_iter()
                    .filter(|d| !cut(d)),
            );
        }
        Ok(suppress(all, 0.5))
    }
}

impl<D: Detector> Detector for Focused<D> {
    fn name(&self) -> String {
        self.inner.name()
    }

    fn detect(&mut self, obs: &Observation<'_>) -> Result<Vec<Detection>> {
        match obs.region {
            _ if !self.roi.enabled => self.inner.detect(obs),
            Region::Full => self.inner.detect(obs),
            Region::Around(b) if b.iter().all(|v| v.is_finite()) => {
                let win = roi_window(
                    &b,
                    (obs.width, obs.height),
                    self.roi.input,
                    self.roi.context,
                );
                self.detect_in(obs, &win, Some(self.roi.window_input))
            }
            Region::Around(_) => self.inner.detect(obs),
            Region::Tiles => self.search(obs),
        }
    }
}

/// The refinement stage of a learned detector (`[detection.refine]` of a scenario, module doc).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RefineConfig {
    /// Refine a learned detector's boxes on the depth image. Default true.
    pub enabled: bool,
    /// The last refined box of a class helps a box that cannot be refined for this many frames
    /// (0: never). Default 5.
    pub track_frames: u64,
    /// The segmentation's tolerances.
    pub depth: vservo_vision::segment::SegmentConfig,
}

impl Default for RefineConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            track_frames: 5,
            depth: vservo_vision::segment::SegmentConfig::default(),
        }
    }
}

impl RefineConfig {
    /// Checks every tolerance.
    pub fn validate(&self) -> Result<()> {
        match self.depth.problem() {
            Some(p) => Err(crate::error::invalid("detection.refine.depth", p)),
            None => Ok(()),
        }
    }
}

/// A detector whose boxes are refined on the depth image (module doc).
pub struct Refined<D> {
    inner: D,
    cfg: RefineConfig,
    seen: u64,
    refined: u64,
    /// Per class: the last refined box and its frame index.
    last: std::collections::HashMap<String, ([f64; 4], u64)>,
}

impl<D: Detector> Refined<D> {
    /// `inner` refined by `cfg`.
    pub fn new(inner: D, cfg: RefineConfig) -> Result<Self> {
        cfg.validate()?;
        Ok(Self {
            inner,
            cfg,
            seen: 0,
            refined: 0,
            last: std::collections::HashMap::new(),
        })
    }

    /// Boxes seen and boxes refined so far.
    #[must_use]
    pub fn counts(&self) -> (u64, u64) {
        (self.seen, self.refined)
    }
}

impl<D: Detector> Detector for Refined<D> {
    fn name(&self) -> String {
        self.inner.name()
    }

    fn detect(&mut self, obs: &Observation<'_>) -> Result<Vec<Detection>> {
        let mut dets = self.inner.detect(obs)?;
        if !self.cfg.enabled {
            return Ok(dets);
        }
        let segment = |b: &[f64; 4]| {
            vservo_vision::segment::segment_box(
                obs.depth,
                obs.width,
                obs.height,
                b,
                &self.cfg.depth,
            )
        };
        let (k, track) = (obs.frame_index, self.cfg.track_frames);
        for d in &mut dets {
            self.seen += 1;
            let seg = segment(&d.box_px).or_else(|| {
                let &(b, at) = self.last.get(&d.class)?;
                let recent = k > at && k - at <= track;
                (recent && iou(&b, &d.box_px) > 0.0)
                    .then(|| segment(&b))
                    .flatten()
                    .filter(|s| iou(&s.box_px, &d.box_px) > 0.0)
            });
            if let Some(s) = seg {
                d.box_px = s.box_px;
                self.refined += 1;
                self.last.insert(d.class.clone(), (s.box_px, k));
            }
        }
        Ok(dets)
    }
}

/// One detected object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// Class name (PASCAL VOC label).
    pub class: String,
    /// Confidence in [0, 1].
    pub score: f64,
    /// `[u0, v0, u1, v1]` (px, module doc).
    pub box_px: [f64; 4],
}

impl Detection {
    /// Whether every number is finite and the box has a positive area.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        let [u0, v0, u1, v1] = self.box_px;
        self.score.is_finite() && self.box_px.iter().all(|v| v.is_finite()) && u1 > u0 && v1 > v0
    }

    /// Centre `(u, v)` (px).
    #[must_use]
    pub fn centre(&self) -> [f64; 2] {
        let [u0, v0, u1, v1] = self.box_px;
        [(u0 + u1) / 2.0, (v0 + v1) / 2.0]
    }
}

/// Intersection over union of two `[u0, v0, u1, v1]` boxes (continuous coordinates).
pub use vservo_vision::segment::box_iou as iou;

/// A detector of the loop.
pub trait Detector: Send {
    /// Its name, for reports.
    fn name(&self) -> String;
    /// The detections of one frame, in any order.
    fn detect(&mut self, obs: &Observation<'_>) -> Result<Vec<Detection>>;
}

/// Corruption of the oracle's boxes (module doc). All off by default.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OracleConfig {
    /// σ of independent Gaussian noise on each edge (px), `≥ 0`. Default 0.
    pub edge_noise_px: f64,
    /// σ of a Gaussian shift of the whole box per frame and axis (px), `≥ 0`. Default 0.
    pub jitter_px: f64,
    /// Probability in [0, 1) that a detection is dropped. Default 0.
    pub dropout: f64,
    /// Fewest visible pixels for a detection. Default 20.
    pub min_pixels: usize,
    /// Seed of the corruption. Default 0.
    pub seed: u64,
}

impl Default for OracleConfig {
    fn default() -> Self {
        Self {
            edge_noise_px: 0.0,
            jitter_px: 0.0,
            dropout: 0.0,
            min_pixels: 20,
            seed: 0,
        }
    }
}

impl OracleConfig {
    /// Checks every parameter's range.
    pub fn validate(&self) -> Result<()> {
        let bad = |name: &str, v: f64, why: &str| {
            Err(crate::error::invalid(
                format!("detector.oracle.{name}"),
                format!("{v} {why}"),
            ))
        };
        if !(self.edge_noise_px >= 0.0 && self.edge_noise_px.is_finite()) {
            return bad(
                "edge_noise_px",
                self.edge_noise_px,
                "must be finite and ≥ 0",
            );
        }
        if !(self.jitter_px >= 0.0 && self.jitter_px.is_finite()) {
            return bad("jitter_px", self.jitter_px, "must be finite and ≥ 0");
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return bad("dropout", self.dropout, "must lie in [0, 1)");
        }
        Ok(())
    }
}

/// The ground-truth detector (module doc).
#[derive(Debug, Clone)]
pub struct OracleDetector {
    /// `(instance id, class)` of every object the oracle may report.
    classes: Vec<(u16, String)>,
    config: OracleConfig,
}

impl OracleDetector {
    /// An oracle reporting the objects `(id, class)` of the id buffer.
    pub fn new(classes: Vec<(u16, String)>, config: OracleConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self { classes, config })
    }
}

/// `[u0, v0, u1, v1]` of every id in `ids` (continuous px) with its pixel count, for the ids
/// in `wanted`.
#[must_use]
pub fn boxes_of_ids(ids: &[u16], width: usize, wanted: &[u16]) -> Vec<Option<([f64; 4], usize)>> {
    let mut b = vec![(usize::MAX, usize::MAX, 0usize, 0usize, 0usize); wanted.len()];
    let min_id = wanted.iter().copied().min().unwrap_or(0);
    let max_id = wanted.iter().copied().max().unwrap_or(0);
    for (i, &id) in ids.iter().enumerate() {
        if id < min_id || id > max_id {
            continue;
        }
        if let Some(k) = wanted.iter().position(|&w| w == id) {
            let (x, y) = (i % width, i / width);
            let e = &mut b[k];
            e.0 = e.0.min(x);
            e.1 = e.1.min(y);
            e.2 = e.2.max(x);
            e.3 = e.3.max(y);
            e.4 += 1;
        }
    }
    b.into_iter()
        .map(|(x0, y0, x1, y1, n)| {
            (n > 0).then(|| ([x0 as f64, y0 as f64, (x1 + 1) as f64, (y1 + 1) as f64], n))
        })
        .collect()
}

fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random_range(f64::MIN_POSITIVE..1.0);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

impl Detector for OracleDetector {
    fn name(&self) -> String {
        "oracle".into()
    }

    fn detect(&mut self, obs: &Observation<'_>) -> Result<Vec<Detection>> {
        let Some(ids) = obs.truth_ids else {
            return Err(crate::error::Error::Detector {
                name: "oracle".into(),
                message: "the frame carries no ground-truth ids".into(),
            });
        };
        let wanted: Vec<u16> = self.classes.iter().map(|(id, _)| *id).collect();
        let boxes = boxes_of_ids(ids, obs.width, &wanted);
        let c = &self.config;
        let mut rng = ChaCha8Rng::seed_from_u64(c.seed);
        rng.set_stream(obs.frame_index);
        let mut out = Vec::new();
        for ((_, class), b) in self.classes.iter().zip(boxes) {
            let Some((mut bx, n)) = b else { continue };
            if n < c.min_pixels {
                continue;
            }
            if c.dropout > 0.0 && rng.random::<f64>() < c.dropout {
                continue;
            }
            if c.jitter_px > 0.0 {
                let (du, dv) = (
                    c.jitter_px * gaussian(&mut rng),
                    c.jitter_px * gaussian(&mut rng),
                );
                bx = [bx[0] + du, bx[1] + dv, bx[2] + du, bx[3] + dv];
            }
            if c.edge_noise_px > 0.0 {
                for v in &mut bx {
                    *v += c.edge_noise_px * gaussian(&mut rng);
                }
            }
            out.push(Detection {
                class: class.clone(),
                score: 1.0,
                box_px: bx,
            });
        }
        Ok(out)
    }
}

/// The image processor's size rule for the input `[width, height]`: a shortest-edge rule gets
/// the input's shorter side as its shortest edge and its longest edge scaled by the same factor
/// (the committed `small-detr` resizes to 240 and at most 427, which `[320, 240]` keeps); an
/// exact rule becomes the input.
#[must_use]
pub fn scaled_size(
    own: vservo_detect::preprocess::SizeRule,
    input: [usize; 2],
) -> vservo_detect::preprocess::SizeRule {
    use vservo_detect::preprocess::SizeRule;
    let short = input[0].min(input[1]);
    match own {
        SizeRule::ShortestLongest {
            shortest_edge,
            longest_edge,
        } => SizeRule::ShortestLongest {
            shortest_edge: short,
            longest_edge: (longest_edge * short).div_ceil(shortest_edge.max(1)),
        },
        SizeRule::Exact { .. } => SizeRule::Exact {
            height: input[1],
            width: input[0],
        },
    }
}

/// A DETR of `crates/detect` (a Hugging Face `DetrForObjectDetection` folder) as a loop
/// detector: it sees the RGB image only (never depth or ids). Its boxes `[x0, y0, x1, y1]`
/// are already continuous pixel coordinates of the image (DETR's `cx·W ± w·W/2`), the
/// convention of this module.
pub struct DetrDetector {
    detr: vservo_detect::Detr,
    name: String,
    threshold: f32,
}

impl DetrDetector {
    /// Loads the folder `dir`; `threshold` is DETR's score threshold (the loop applies its own
    /// on top).
    pub fn load(dir: &std::path::Path, threshold: f64) -> Result<Self> {
        let name = crate::folder_label(dir);
        let detr = vservo_detect::Detr::load(dir).map_err(|e| crate::error::Error::Detector {
            name: dir.display().to_string(),
            message: e.to_string(),
        })?;
        Ok(Self {
            detr,
            name,
            threshold: threshold as f32,
        })
    }

    /// [`Self::load`], refusing a model that does not know `class` (the target's): an error
    /// naming the folder and the classes it knows.
    pub fn load_for_class(dir: &std::path::Path, threshold: f64, class: &str) -> Result<Self> {
        let d = Self::load(dir, threshold)?;
        let classes = d.classes();
        if !classes.iter().any(|c| c == class) {
            return Err(crate::error::Error::Detector {
                name: d.name.clone(),
                message: format!(
                    "the model does not know the target's class {class:?} (it knows {classes:?})"
                ),
            });
        }
        Ok(d)
    }

    /// The class names the model knows (`id2label` in id order).
    #[must_use]
    pub fn classes(&self) -> Vec<String> {
        self.detr.config.id2label.clone()
    }
}

impl Detector for DetrDetector {
    fn name(&self) -> String {
        self.name.clone()
    }

    fn detect(&mut self, obs: &Observation<'_>) -> Result<Vec<Detection>> {
        let own = self.detr.processor.size;
        if let Some(input) = obs.resize {
            self.detr.processor.size = scaled_size(own, input);
        }
        let dets = self
            .detr
            .detect(obs.rgb, obs.width, obs.height, self.threshold);
        self.detr.processor.size = own;
        let dets = dets.map_err(|e| crate::error::Error::Detector {
            name: self.name.clone(),
            message: e.to_string(),
        })?;
        Ok(dets
            .into_iter()
            .map(|d| Detection {
                class: d.class_name,
                score: f64::from(d.score),
                box_px: d.box_xyxy.map(f64::from),
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// A detector that always reports the same boxes.
    struct Fixed(Vec<[f64; 4]>);

    impl Detector for Fixed {
        fn name(&self) -> String {
            "fixed".into()
        }

        fn detect(&mut self, _: &Observation<'_>) -> Result<Vec<Detection>> {
            Ok(self
                .0
                .iter()
                .map(|b| Detection {
                    class: "bottle".into(),
                    score: 0.9,
                    box_px: *b,
                })
                .collect())
        }
    }

    #[test]
    fn a_window_input_scales_the_processors_size_rule() {
        use vservo_detect::preprocess::SizeRule;
        let own = SizeRule::ShortestLongest {
            shortest_edge: 240,
            longest_edge: 427,
        };
        assert_eq!(scaled_size(own, [320, 240]), own);
        assert_eq!(
            scaled_size(own, [256, 192]),
            SizeRule::ShortestLongest {
                shortest_edge: 192,
                longest_edge: 342,
            }
        );
        let exact = SizeRule::Exact {
            height: 480,
            width: 640,
        };
        assert_eq!(
            scaled_size(exact, [256, 192]),
            SizeRule::Exact {
                height: 192,
                width: 256,
            }
        );
    }

    #[test]
    fn refinement_puts_a_loose_box_on_the_object_and_keeps_a_box_on_nothing() {
        // a floor 1 m away, a 20 × 30 px object 0.2 m in front of it at columns 30..50, rows
        // 20..50
        let (w, h) = (100, 80);
        let mut depth = vec![1.0f32; w * h];
        for y in 20..50 {
            for x in 30..50 {
                depth[y * w + x] = 0.8;
            }
        }
        let loose = [27.6, 23.2, 47.9, 52.4];
        let nothing = [70.0, 5.0, 90.0, 20.0];
        let obs = Observation {
            width: w,
            height: h,
            rgb: &[],
            depth: &depth,
            truth_ids: None,
            frame_index: 0,
            region: Region::Full,
            resize: None,
        };
        let mut r = Refined::new(Fixed(vec![loose, nothing]), RefineConfig::default()).unwrap();
        let d = r.detect(&obs).unwrap();
        assert_eq!(d[0].box_px, [30.0, 20.0, 50.0, 50.0]);
        assert_eq!(d[1].box_px, nothing);
        assert_eq!(r.counts(), (2, 1));
        // a box slipped half off the object on the next frame: refined from the last box
        let slipped = [40.0, 30.0, 62.0, 60.0];
        let next = Observation {
            frame_index: 1,
            ..obs
        };
        let mut r2 = Refined::new(Fixed(vec![loose]), RefineConfig::default()).unwrap();
        r2.detect(&obs).unwrap();
        r2.inner = Fixed(vec![slipped]);
        assert_eq!(
            r2.detect(&next).unwrap()[0].box_px,
            [30.0, 20.0, 50.0, 50.0]
        );
        // … but not from a box older than `track_frames`
        let late = Observation {
            frame_index: 7,
            ..obs
        };
        assert_eq!(r2.detect(&late).unwrap()[0].box_px, slipped);
        let off = RefineConfig {
            enabled: false,
            ..RefineConfig::default()
        };
        let mut r = Refined::new(Fixed(vec![loose]), off).unwrap();
        assert_eq!(r.detect(&obs).unwrap()[0].box_px, loose);
        let bad = RefineConfig {
            depth: vservo_vision::segment::SegmentConfig {
                height_tol: -1.0,
                ..Default::default()
            },
            ..RefineConfig::default()
        };
        assert!(Refined::new(Fixed(vec![]), bad).is_err());
    }

    #[test]
    fn boxes_of_ids_are_half_open_pixel_extents() {
        // 4×3 image, id 7 covers columns 1..=2 of rows 0..=1.
        let ids = [0, 7, 7, 0, 0, 7, 7, 0, 0, 0, 0, 0];
        let b = boxes_of_ids(&ids, 4, &[7, 9]);
        assert_eq!(b[0], Some(([1.0, 0.0, 3.0, 2.0], 4)));
        assert_eq!(b[1], None);
    }

    #[test]
    fn oracle_is_exact_without_corruption_and_reproducible_with_it() {
        let ids = vec![5u16; 100];
        let obs = Observation {
            width: 10,
            height: 10,
            rgb: &[],
            depth: &[],
            truth_ids: Some(&ids),
            frame_index: 3,
            region: Region::Full,
            resize: None,
        };
        let mut o =
            OracleDetector::new(vec![(5, "bottle".into())], OracleConfig::default()).unwrap();
        assert_eq!(o.detect(&obs).unwrap()[0].box_px, [0.0, 0.0, 10.0, 10.0]);
        let cfg = OracleConfig {
            edge_noise_px: 1.0,
            jitter_px: 2.0,
            ..OracleConfig::default()
        };
        let mut a = OracleDetector::new(vec![(5, "bottle".into())], cfg).unwrap();
        let (x, y) = (a.detect(&obs).unwrap(), a.detect(&obs).unwrap());
        assert_eq!(x, y);
        assert_ne!(x[0].box_px, [0.0, 0.0, 10.0, 10.0]);
        let bad = OracleConfig {
            dropout: 1.0,
            ..OracleConfig::default()
        };
        assert!(OracleDetector::new(vec![], bad).is_err());
    }

    #[test]
    fn roi_windows_have_the_input_aspect_and_stay_in_the_frame() {
        let input = [320, 240];
        // a small box in the middle: the input size, centred
        let w = roi_window(&[300.0, 200.0, 320.0, 260.0], (640, 480), input, 3.0);
        assert_eq!(
            w,
            Window {
                x0: 150,
                y0: 110,
                width: 320,
                height: 240
            }
        );
        // a tall box: 3 × 100 px high → 300 × 4/3 = 400 px wide, centred at (100, 240), shifted
        // inside on the left
        let w = roi_window(&[90.0, 190.0, 110.0, 290.0], (640, 480), input, 3.0);
        assert_eq!(
            w,
            Window {
                x0: 0,
                y0: 90,
                width: 400,
                height: 300
            }
        );
        // a large box: the whole frame at most
        let w = roi_window(&[100.0, 100.0, 500.0, 400.0], (640, 480), input, 3.0);
        assert_eq!(
            w,
            Window {
                x0: 0,
                y0: 0,
                width: 640,
                height: 480
            }
        );
        // at the bottom-right corner
        let w = roi_window(&[630.0, 470.0, 640.0, 480.0], (640, 480), input, 3.0);
        assert_eq!((w.x0, w.y0, w.width, w.height), (320, 240, 320, 240));
    }

    #[test]
    fn tiles_cover_the_frame_overlapping_by_half() {
        let t = tiles((640, 480), [320, 240]);
        let origins: Vec<(usize, usize)> = t.iter().map(|w| (w.x0, w.y0)).collect();
        let xs = [0, 160, 320];
        let ys = [0, 120, 240];
        let want: Vec<(usize, usize)> = ys
            .iter()
            .flat_map(|&y| xs.iter().map(move |&x| (x, y)))
            .collect();
        assert_eq!(origins, want);
        // an odd size: the last tile ends on the edge
        let t = tiles((700, 240), [320, 240]);
        let xs: Vec<usize> = t.iter().map(|w| w.x0).collect();
        assert_eq!(xs, [0, 160, 320, 380]);
        // every object up to half a tile lies wholly inside one tile
        for (u, v) in [(0usize, 0usize), (479, 359), (250, 100), (630, 470)] {
            let (u1, v1) = ((u + 160).min(640), (v + 120).min(480));
            assert!(
                tiles((640, 480), [320, 240]).iter().any(|w| w.x0 <= u
                    && u1 <= w.x0 + w.width
                    && w.y0 <= v
                    && v1 <= w.y0 + w.height),
                "({u}, {v})"
            );
        }
    }

    /// A 640 × 480 id buffer with object `id` on `[u0, u1) × [v0, v1)`.
    fn scene(objects: &[(u16, [usize; 4])]) -> Vec<u16> {
        let mut ids = vec![0u16; 640 * 480];
        for &(id, [u0, v0, u1, v1]) in objects {
            for v in v0..v1 {
                for u in u0..u1 {
                    ids[v * 640 + u] = id;
                }
            }
        }
        ids
    }

    #[test]
    fn windows_and_tiles_map_boxes_back_to_the_frame_exactly() {
        let ids = scene(&[(5, [401, 303, 419, 373]), (6, [10, 20, 250, 200])]);
        let rgb = vec![0u8; 640 * 480 * 3];
        let obs = |region| Observation {
            width: 640,
            height: 480,
            rgb: &rgb,
            depth: &[],
            truth_ids: Some(&ids),
            frame_index: 0,
            region,
            resize: None,
        };
        let classes = vec![(5, "bottle".to_string()), (6, "chair".to_string())];
        let oracle = OracleDetector::new(classes, OracleConfig::default()).unwrap();
        let mut f = Focused::new(oracle, RoiConfig::default()).unwrap();
        let full = f.detect(&obs(Region::Full)).unwrap();
        let bottle = full.iter().find(|d| d.class == "bottle").unwrap().clone();
        assert_eq!(bottle.box_px, [401.0, 303.0, 419.0, 373.0]);
        // around the bottle: only what the window holds, in frame pixels
        let around = f
            .detect(&obs(Region::Around([400.0, 300.0, 420.0, 370.0])))
            .unwrap();
        assert_eq!(around, vec![bottle.clone()]);
        // the search: each object once, at its frame box (the chair, larger than half a tile,
        // from the whole frame; its cut pieces in the tiles dropped)
        let mut found = f.detect(&obs(Region::Tiles)).unwrap();
        found.sort_by(|a, b| a.class.cmp(&b.class));
        let boxes: Vec<(&str, [f64; 4])> =
            found.iter().map(|d| (d.class.as_str(), d.box_px)).collect();
        assert_eq!(
            boxes,
            [
                ("bottle", [401.0, 303.0, 419.0, 373.0]),
                ("chair", [10.0, 20.0, 250.0, 200.0])
            ]
        );
        assert!(
            Focused::new(
                OracleDetector::new(vec![], OracleConfig::default()).unwrap(),
                RoiConfig {
                    context: 0.5,
                    ..RoiConfig::default()
                }
            )
            .is_err()
        );
    }

    #[test]
    fn the_region_follows_the_misses() {
        let r = RoiConfig::default();
        let b = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(r.region(Some(b), 0), Region::Around(b));
        assert_eq!(r.region(Some(b), 3), Region::Around(b));
        assert_eq!(r.region(Some(b), 4), Region::Full);
        assert_eq!(r.region(None, 0), Region::Full);
        let off = RoiConfig {
            enabled: false,
            ..r
        };
        assert_eq!(off.region(Some(b), 0), Region::Full);
        assert_eq!(off.search(), Region::Full);
        assert_eq!(r.search(), Region::Tiles);
    }

    #[test]
    fn suppression_keeps_the_best_of_each_overlapping_group() {
        let d = |class: &str, score, box_px| Detection {
            class: class.into(),
            score,
            box_px,
        };
        let kept = suppress(
            vec![
                d("a", 0.6, [0.0, 0.0, 10.0, 10.0]),
                d("a", 0.9, [1.0, 0.0, 11.0, 10.0]),
                d("b", 0.5, [0.0, 0.0, 10.0, 10.0]),
                d("a", 0.7, [50.0, 0.0, 60.0, 10.0]),
            ],
            0.5,
        );
        let s: Vec<(String, f64)> = kept.iter().map(|d| (d.class.clone(), d.score)).collect();
        assert_eq!(s, [("a".into(), 0.9), ("a".into(), 0.7), ("b".into(), 0.5)]);
    }

    #[test]
    fn iou_of_known_boxes() {
        assert!((iou(&[0.0, 0.0, 2.0, 2.0], &[1.0, 0.0, 3.0, 2.0]) - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(iou(&[0.0, 0.0, 1.0, 1.0], &[2.0, 2.0, 3.0, 3.0]), 0.0);
    }
}
