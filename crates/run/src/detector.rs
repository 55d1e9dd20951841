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
#[must_use]
pub fn iou(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    let w = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let h = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = w * h;
    let area = |r: &[f64; 4]| (r[2] - r[0]).max(0.0) * (r[3] - r[1]).max(0.0);
    let union = area(a) + area(b) - inter;
    if union > 0.0 { inter / union } else { 0.0 }
}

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
        let dets = self
            .detr
            .detect(obs.rgb, obs.width, obs.height, self.threshold)
            .map_err(|e| crate::error::Error::Detector {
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
    fn iou_of_known_boxes() {
        assert!((iou(&[0.0, 0.0, 2.0, 2.0], &[1.0, 0.0, 3.0, 2.0]) - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(iou(&[0.0, 0.0, 1.0, 1.0], &[2.0, 2.0, 3.0, 3.0]), 0.0);
    }
}
