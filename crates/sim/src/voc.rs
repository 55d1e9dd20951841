//! Synthetic detection data in the PASCAL VOC layout, for the detector:
//! `JPEGImages/<id>.jpg` (baseline JPEG, quality [`JPEG_QUALITY`]; `<id>.png`, lossless, with
//! [`ImageFormat::Png`]), `Annotations/<id>.xml` (`<filename>` naming that image, its size, and
//! per object its name, `bndbox` in 1-based inclusive pixels, `truncated`, `difficult`),
//! `ImageSets/Main/{train,val,test}.txt`, and `summary.json` (the [`DatasetSummary`]: object
//! counts per class, difficult count, split sizes). Ids are six digits, `000000`, `000001`, … So the
//! folder opens as it is in torchvision's `VOCDetection` and detectron2's VOC loader, which
//! read `JPEGImages/<id>.jpg` by name.
//!
//! Each image draws, from ChaCha8 stream `i` of the seed: 2–5 objects of the workbench classes
//! placed on the table (random position, yaw, colour, scale ±15%), a chair on the floor half of
//! the time, a light of random direction and intensity, and a camera on a spherical sector
//! around the table looking at a point near its centre, or, for a fraction `close_views` of the
//! images (0 by default), a close-up of one table object 0.4–1.1 m away, as the hand camera sees
//! its target while servoing (drawn from a stream of its own: the rest of the scene is the same
//! whatever the fraction). So the data set is identical for a given
//! seed whatever the thread count. With [`Variation::domain_randomization`] each image also
//! draws, from a third stream of its own, what a sim-to-real detector should not rely on
//! ([`randomize_domain`]): floor and table colours and checker sizes, the background, ambient
//! and one or two lights, object sizes within their class (±30 %) and textures, 0–3 distractors
//! (flat sheets, rods and discs that are no class: drawn, never annotated) and pixel noise.
//! An object is annotated when at least [`MIN_PIXELS`] of it
//! are visible; `difficult = 1` when its visible fraction is below one half (mostly occluded or
//! truncated), `truncated = 1` when its box touches the image border. The split is 70/15/15 by
//! image index order of a seeded shuffle.

use crate::error::{Error, Result};
use crate::output::{JPEG_QUALITY, write_rgb_jpeg, write_rgb_png};
use crate::scene::{CameraConfig, ObjectClass, ObjectConfig, SceneConfig};
use crate::world::{CameraId, World};
use quick_xml::Writer;
use quick_xml::events::BytesText;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::path::Path;
use vservo_vision::render::{DirectionalLight, Frame};

/// Fewest visible pixels for an object to be annotated.
pub const MIN_PIXELS: usize = 20;

/// The classes placed on the table.
pub const TABLE_CLASSES: [ObjectClass; 6] = [
    ObjectClass::Bottle,
    ObjectClass::TvMonitor,
    ObjectClass::PottedPlant,
    ObjectClass::Box,
    ObjectClass::Cylinder,
    ObjectClass::Sphere,
];

/// One annotated object.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Annotation {
    /// Class name.
    pub name: String,
    /// `[xmin, ymin, xmax, ymax]`, 1-based inclusive pixels.
    pub bndbox: [usize; 4],
    /// Box touches the border.
    pub truncated: bool,
    /// Visible fraction below ½.
    pub difficult: bool,
}

/// How the random scenes vary beyond the base draw (module doc).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Variation {
    /// Fraction of the images seen from close up, as the hand camera sees its target while
    /// servoing, in [0, 1]; 0 by default (the data sets of earlier versions).
    pub close_views: f64,
    /// Domain randomisation ([`randomize_domain`]); off by default.
    pub domain_randomization: bool,
}

impl Variation {
    /// Checks `close_views` ∈ [0, 1].
    ///
    /// # Errors
    /// [`Error::Invalid`] naming the value.
    pub fn validate(&self) -> Result<()> {
        if (0.0..=1.0).contains(&self.close_views) {
            Ok(())
        } else {
            Err(Error::Invalid(format!(
                "close_views {} must lie in [0, 1]",
                self.close_views
            )))
        }
    }
}

/// The random scene of image `index` (module doc): the base draw, then a close-up view for a
/// fraction `close_views` of the images, then, with `domain_randomization`, the domain's draw.
#[must_use]
pub fn random_scene(seed: u64, index: u64, variation: &Variation) -> SceneConfig {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index);
    let mut scene = SceneConfig::default();
    scene.objects.clear();
    let t = scene.table.clone();
    let n = rng.random_range(2..=5);
    let colour = |rng: &mut ChaCha8Rng| {
        [
            rng.random_range(0.05..0.95),
            rng.random_range(0.05..0.95),
            rng.random_range(0.05..0.95),
        ]
    };
    for k in 0..n {
        let class = TABLE_CLASSES[rng.random_range(0..TABLE_CLASSES.len())];
        let x = t.centre[0] + rng.random_range(-0.4..0.4) * (t.size[0] - 0.15);
        let y = t.centre[1] + rng.random_range(-0.4..0.4) * (t.size[1] - 0.15);
        let c = colour(&mut rng);
        scene.objects.push(ObjectConfig {
            name: format!("{class}{k}"),
            class,
            position: [x, y, t.height],
            yaw: rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
            scale: rng.random_range(0.85..1.15),
            colour: Some(c),
            texture: (rng.random_range(0.0..1.0) < 0.15).then(|| "checker".to_string()),
            ..ObjectConfig::default()
        });
    }
    if rng.random_range(0.0..1.0) < 0.5 {
        let side = if rng.random_range(0.0..1.0) < 0.5 {
            1.0
        } else {
            -1.0
        };
        scene.objects.push(ObjectConfig {
            name: "chair".into(),
            class: ObjectClass::Chair,
            position: [
                t.centre[0] + rng.random_range(-0.3..0.3),
                side * (t.size[1] / 2.0 + rng.random_range(0.3..0.6)),
                0.0,
            ],
            yaw: rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
            colour: Some(colour(&mut rng)),
            ..ObjectConfig::default()
        });
    }
    let az: f64 = rng.random_range(-2.6..2.6);
    let el: f64 = rng.random_range(0.35..1.1);
    let dist = rng.random_range(1.2..2.4);
    let target = [
        t.centre[0] + rng.random_range(-0.15..0.15),
        t.centre[1] + rng.random_range(-0.15..0.15),
        t.height + 0.1,
    ];
    scene.side_camera = CameraConfig {
        eye: Some([
            target[0] + dist * el.cos() * az.cos(),
            target[1] + dist * el.cos() * az.sin(),
            target[2] + dist * el.sin(),
        ]),
        target: Some(target),
        ..CameraConfig::default()
    };
    scene.lighting.ambient = rng.random_range(0.2..0.5);
    scene.lighting.lights = vec![DirectionalLight {
        direction: [
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            -1.0,
        ],
        intensity: rng.random_range(0.5..0.9),
    }];
    // The arm stays out of the way (folded back) so it rarely hides the table.
    scene.robot.q = [3.0, -0.6, 1.2, 0.0, 0.5, 0.0];
    if variation.close_views > 0.0 {
        close_view(&mut scene, seed, index, variation.close_views);
    }
    if variation.domain_randomization {
        randomize_domain(&mut scene, seed, index);
    }
    scene
}

/// Domain randomisation of image `index`, from a stream of its own (so the base scene, its
/// objects' places and the camera, is the one drawn without it):
/// - floor: two random colours, 2–32 checker squares a side; table: a random colour;
///   background: a random colour;
/// - lighting: ambient 0.1–0.6, one or two lights of random direction, intensity 0.3–1.0;
/// - objects: scale 0.7–1.3 of the class's size, colour as drawn, a checker texture with
///   probability 0.3;
/// - 0–3 distractors on the table (never annotated): a flat sheet or book (box 10–30 × 8–25 ×
///   0.5–4 cm), a rod (box 20–35 cm × 1.5–3 cm × 1.5–3 cm) or a disc (cylinder r 3–8 cm,
///   0.5–2 cm high), shapes no class has;
/// - sensor: Gaussian pixel noise σ 0–3 levels.
pub fn randomize_domain(scene: &mut SceneConfig, seed: u64, index: u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xD0_3A1A_5EED);
    rng.set_stream(index);
    let colour = |rng: &mut ChaCha8Rng| -> [f32; 3] {
        [
            rng.random_range(0.02..0.98),
            rng.random_range(0.02..0.98),
            rng.random_range(0.02..0.98),
        ]
    };
    scene.floor.colours = [colour(&mut rng), colour(&mut rng)];
    scene.floor.squares = rng.random_range(2..=32);
    scene.table.colour = colour(&mut rng);
    scene.lighting.background = colour(&mut rng).map(|c| (c * 255.0) as u8);
    scene.lighting.ambient = rng.random_range(0.1..0.6);
    let lights = rng.random_range(1..=2);
    scene.lighting.lights = (0..lights)
        .map(|_| DirectionalLight {
            direction: [
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                -rng.random_range(0.3..1.0),
            ],
            intensity: rng.random_range(0.3..1.0) / f64::from(lights).sqrt(),
        })
        .collect();
    for o in &mut scene.objects {
        o.scale = rng.random_range(0.7..1.3);
        if rng.random_range(0.0..1.0) < 0.3 {
            o.texture = Some("checker".into());
        }
    }
    let t = scene.table.clone();
    for k in 0..rng.random_range(0..=3) {
        let (class, size) = match rng.random_range(0..3) {
            0 => (
                ObjectClass::Box,
                [
                    rng.random_range(0.10..0.30),
                    rng.random_range(0.08..0.25),
                    rng.random_range(0.005..0.04),
                ],
            ),
            1 => (
                ObjectClass::Box,
                [
                    rng.random_range(0.20..0.35),
                    rng.random_range(0.015..0.03),
                    rng.random_range(0.015..0.03),
                ],
            ),
            _ => {
                let r = rng.random_range(0.03..0.08);
                (ObjectClass::Cylinder, [r, r, rng.random_range(0.005..0.02)])
            }
        };
        scene.objects.push(ObjectConfig {
            name: format!("distractor{k}"),
            class,
            position: [
                t.centre[0] + rng.random_range(-0.45..0.45) * t.size[0],
                t.centre[1] + rng.random_range(-0.45..0.45) * t.size[1],
                t.height,
            ],
            yaw: rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
            colour: Some(colour(&mut rng)),
            size: Some(size),
            distractor: true,
            ..ObjectConfig::default()
        });
    }
    scene.sensor.pixel_noise = rng.random_range(0.0..3.0);
    scene.sensor.seed = index;
}

/// With probability `p`, moves the camera to a close-up of one table object, as the hand camera
/// sees its target while servoing (0.4–1.1 m away, 0.15–0.9 rad above the horizontal, any
/// azimuth), from its own stream so that the rest of the scene does not change.
fn close_view(scene: &mut SceneConfig, seed: u64, index: u64, p: f64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xC105_E0FF);
    rng.set_stream(index);
    if rng.random_range(0.0..1.0) >= p {
        return;
    }
    let table: Vec<[f64; 3]> = scene
        .objects
        .iter()
        .filter(|o| o.class != ObjectClass::Chair)
        .map(|o| o.position)
        .collect();
    if table.is_empty() {
        return;
    }
    let o = table[rng.random_range(0..table.len())];
    let az: f64 = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
    let el: f64 = rng.random_range(0.15..0.9);
    let dist = rng.random_range(0.4..1.1);
    let target = [
        o[0] + rng.random_range(-0.05..0.05),
        o[1] + rng.random_range(-0.05..0.05),
        o[2] + rng.random_range(0.03..0.12),
    ];
    scene.side_camera.eye = Some([
        target[0] + dist * el.cos() * az.cos(),
        target[1] + dist * el.cos() * az.sin(),
        target[2] + dist * el.sin(),
    ]);
    scene.side_camera.target = Some(target);
}

/// How the colour images of the data set are stored in `JPEGImages/`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ImageFormat {
    /// Baseline JPEG of quality [`JPEG_QUALITY`], `<id>.jpg`: what VOC loaders open by name.
    #[default]
    Jpeg,
    /// Lossless PNG, `<id>.png` (the XML's `<filename>` says so; loaders that hard-code `.jpg`
    /// will not find these).
    Png,
}

impl ImageFormat {
    /// The file extension, without the dot: `jpg` or `png`.
    #[must_use]
    pub fn extension(self) -> &'static str {
        match self {
            Self::Jpeg => "jpg",
            Self::Png => "png",
        }
    }
}

/// The VOC annotation XML of one image: `filename` is the image's name in `JPEGImages/`
/// (`000005.jpg`). Written with quick-xml, so names are escaped.
///
/// # Errors
/// [`Error::Invalid`] if the XML writer fails (it writes to memory, so only on a bug).
pub fn annotation_xml(
    filename: &str,
    width: usize,
    height: usize,
    objects: &[Annotation],
) -> Result<String> {
    let mut w = Writer::new_with_indent(Vec::new(), b'\t', 1);
    let text = |w: &mut Writer<Vec<u8>>, tag: &str, value: &str| -> std::io::Result<()> {
        w.create_element(tag)
            .write_text_content(BytesText::new(value))?;
        Ok(())
    };
    w.create_element("annotation")
        .write_inner_content(|w| {
            text(w, "folder", "VOCvservo")?;
            text(w, "filename", filename)?;
            w.create_element("source")
                .write_inner_content(|w| text(w, "database", "vservo synthetic"))?;
            w.create_element("size").write_inner_content(|w| {
                text(w, "width", &width.to_string())?;
                text(w, "height", &height.to_string())?;
                text(w, "depth", "3")
            })?;
            text(w, "segmented", "0")?;
            for o in objects {
                w.create_element("object").write_inner_content(|w| {
                    text(w, "name", &o.name)?;
                    text(w, "pose", "Unspecified")?;
                    text(w, "truncated", if o.truncated { "1" } else { "0" })?;
                    text(w, "difficult", if o.difficult { "1" } else { "0" })?;
                    w.create_element("bndbox").write_inner_content(|w| {
                        for (tag, v) in ["xmin", "ymin", "xmax", "ymax"].iter().zip(o.bndbox) {
                            text(w, tag, &v.to_string())?;
                        }
                        Ok(())
                    })?;
                    Ok(())
                })?;
            }
            Ok(())
        })
        .map_err(|e| Error::Invalid(format!("writing the annotation of {filename}: {e}")))?;
    let mut s = String::from_utf8(w.into_inner())
        .map_err(|e| Error::Invalid(format!("annotation of {filename}: {e}")))?;
    s.push('\n');
    Ok(s)
}

/// Renders image `index` of the data set and its annotations (distractors left out).
///
/// # Errors
/// Scene and render errors (none for the scenes [`random_scene`] draws).
pub fn render_sample(
    seed: u64,
    index: u64,
    variation: &Variation,
) -> Result<(Frame, Vec<Annotation>)> {
    let scene = random_scene(seed, index, variation);
    let mut world = World::new(scene, Path::new("random-scene.toml"), None)?;
    let intr = world.intrinsics(CameraId::Side)?;
    let mut frame = Frame::new(&intr);
    world.render(CameraId::Side, &mut frame)?;
    let truth = world.truth(CameraId::Side, &frame)?;
    let (w, h) = (frame.width, frame.height);
    let ann = truth
        .iter()
        .filter(|t| t.pixels >= MIN_PIXELS && !t.distractor)
        .filter_map(|t| {
            let b = t.bbox?;
            Some(Annotation {
                name: t.class.name().to_owned(),
                bndbox: [b[0] + 1, b[1] + 1, b[2] + 1, b[3] + 1],
                truncated: b[0] == 0 || b[1] == 0 || b[2] + 1 == w || b[3] + 1 == h,
                difficult: t.visible_fraction < 0.5,
            })
        })
        .collect();
    Ok((frame, ann))
}

/// Summary of a written data set.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DatasetSummary {
    /// Images written.
    pub images: usize,
    /// Objects annotated, per class.
    pub objects: std::collections::BTreeMap<String, usize>,
    /// Of those, marked difficult.
    pub difficult: usize,
    /// Split sizes (train, val, test).
    pub split: [usize; 3],
}

/// What [`write_dataset`] writes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DatasetConfig {
    /// Number of images (≥ 1).
    pub images: usize,
    /// Random seed: the same seed gives the same data set for any thread count.
    pub seed: u64,
    /// Image file format; JPEG by default.
    pub format: ImageFormat,
    /// Close-up views and domain randomisation ([`random_scene`]); neither by default (the data
    /// sets of earlier versions).
    pub variation: Variation,
}

impl Default for DatasetConfig {
    fn default() -> Self {
        Self {
            images: 500,
            seed: 0,
            format: ImageFormat::Jpeg,
            variation: Variation::default(),
        }
    }
}

/// Writes the data set of `cfg` under `dir` (module doc: images, annotations, image sets and
/// `summary.json`); `progress(done)` is called after each image.
///
/// # Errors
/// [`Error::Invalid`] for zero images; render and write errors naming the file.
pub fn write_dataset(
    dir: &Path,
    cfg: &DatasetConfig,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<DatasetSummary> {
    let DatasetConfig {
        images,
        seed,
        format,
        variation,
    } = *cfg;
    if images == 0 {
        return Err(Error::Invalid(
            "the data set needs at least one image".into(),
        ));
    }
    variation.validate()?;
    let done = std::sync::atomic::AtomicUsize::new(0);
    let results: Vec<Result<Vec<Annotation>>> = (0..images)
        .into_par_iter()
        .map(|i| {
            let (frame, ann) = render_sample(seed, i as u64, &variation)?;
            let id = format!("{i:06}");
            let filename = format!("{id}.{}", format.extension());
            let image = dir.join("JPEGImages").join(&filename);
            match format {
                ImageFormat::Jpeg => write_rgb_jpeg(&image, &frame, JPEG_QUALITY)?,
                ImageFormat::Png => write_rgb_png(&image, &frame)?,
            }
            vservo_io::write_atomic(
                &dir.join("Annotations").join(format!("{id}.xml")),
                annotation_xml(&filename, frame.width, frame.height, &ann)?.as_bytes(),
            )?;
            progress(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1);
            Ok(ann)
        })
        .collect();
    let mut summary = DatasetSummary {
        images,
        objects: Default::default(),
        difficult: 0,
        split: [0; 3],
    };
    for r in results {
        for a in r? {
            *summary.objects.entry(a.name.clone()).or_default() += 1;
            summary.difficult += usize::from(a.difficult);
        }
    }
    let mut order: Vec<usize> = (0..images).collect();
    order.shuffle(&mut ChaCha8Rng::seed_from_u64(seed ^ 0x5EED_5917));
    let n_train = images * 70 / 100;
    let n_val = images * 15 / 100;
    let parts = [
        &order[..n_train],
        &order[n_train..n_train + n_val],
        &order[n_train + n_val..],
    ];
    for (name, (k, ids)) in ["train", "val", "test"]
        .iter()
        .zip(parts.iter().enumerate())
    {
        let mut ids = ids.to_vec();
        ids.sort_unstable();
        let text: String = ids.iter().map(|i| format!("{i:06}\n")).collect();
        vservo_io::write_atomic(
            &dir.join("ImageSets")
                .join("Main")
                .join(format!("{name}.txt")),
            text.as_bytes(),
        )?;
        summary.split[k] = ids.len();
    }
    let json = serde_json::to_string_pretty(&summary)
        .map_err(|e| Error::Invalid(format!("summary.json: {e}")))?;
    vservo_io::write_atomic(&dir.join("summary.json"), json.as_bytes())?;
    Ok(summary)
}
