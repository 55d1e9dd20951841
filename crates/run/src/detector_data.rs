//! The simulated cell as the detector's training data without end (issue 29, item 3): where the
//! simulator and the detector meet, [`SimImages`] implements `vservo_detect`'s
//! [`ImageSource`] with the VOC writer's scenes (`vservo_sim::voc`), and [`train_detector`]
//! trains on a VOC folder or on that stream, as a recipe says.
//!
//! Image `i` of the stream is image `i` of `vservo sim dataset --seed S` with the same
//! variation, before any file format: the same scene, pixels and boxes (continuous corners,
//! `[xmin − 1, ymin − 1, xmax, ymax]` of the annotation), so a stream run and a folder run of the
//! same seed see the same images, the folder's through JPEG (tested against the PNG folder).
//!
//! A recipe is a `TrainConfig` TOML with an optional `[stream]` table ([`StreamConfig`]):
//! ```toml
//! epochs = 20
//! [stream]
//! seed = 11                    # the scenes' seed
//! images_per_epoch = 840       # epoch e trains on images e·n … e·n + n − 1
//! close_views = 0.3            # hand-camera close-ups
//! domain_randomization = true  # colours, lights, sizes, distractors, noise
//! ```

use std::ops::ControlFlow;
use std::path::Path;
use std::sync::Arc;

use serde::{Deserialize, Serialize};
use vservo_detect::source::{ImageSource, LabelledBox, LabelledImage};
use vservo_detect::train::{Progress, TrainConfig, TrainData, TrainReport};
use vservo_sim::voc::{self, Variation};

use crate::error::{Error, Result};

/// The VOC writer's random scenes, image by image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimImages {
    /// The scenes' seed.
    pub seed: u64,
    /// Close views and domain randomisation.
    pub variation: Variation,
}

impl ImageSource for SimImages {
    fn classes(&self) -> Vec<String> {
        let mut names: Vec<String> = voc::TABLE_CLASSES
            .iter()
            .chain(&[vservo_sim::scene::ObjectClass::Chair])
            .map(|c| c.name().to_owned())
            .collect();
        // the order a VOC folder's classes take (sorted names), so either trains the same head
        names.sort();
        names
    }

    fn image(&self, index: u64) -> vservo_detect::Result<LabelledImage> {
        let (frame, ann) = voc::render_sample(self.seed, index, &self.variation).map_err(|e| {
            vservo_detect::Error::Invalid {
                what: format!("simulated image {index} of seed {}", self.seed),
                value: e.to_string(),
                expected: "a scene the simulator renders".into(),
            }
        })?;
        let objects = ann
            .into_iter()
            .map(|a| LabelledBox {
                class: a.name,
                bbox: vservo_detect::voc::from_devkit(a.bndbox.map(|v| v as f64)),
            })
            .collect();
        Ok(LabelledImage {
            rgb: frame.rgb,
            width: frame.width,
            height: frame.height,
            objects,
        })
    }

    fn describe(&self) -> serde_json::Value {
        serde_json::json!({"simulator": {"seed": self.seed, "variation": self.variation}})
    }
}

/// The `[stream]` table of a recipe: the simulator as the training data.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StreamConfig {
    /// The scenes' seed (use one no validation or test set was drawn with). Default 1000.
    pub seed: u64,
    /// Images per epoch (≥ 1). Default 840, a 1200-image folder's training split.
    pub images_per_epoch: usize,
    /// Images rendered ahead of the training step (≥ 1). Default 8.
    pub prefetch: usize,
    /// Fraction of hand-camera close-ups, in [0, 1]. Default 0.3.
    pub close_views: f64,
    /// Domain randomisation (`vservo_sim::voc::randomize_domain`). Default true.
    pub domain_randomization: bool,
}

impl Default for StreamConfig {
    fn default() -> Self {
        Self {
            seed: 1000,
            images_per_epoch: 840,
            prefetch: 8,
            close_views: 0.3,
            domain_randomization: true,
        }
    }
}

impl StreamConfig {
    /// The training data this table names.
    ///
    /// # Errors
    /// [`Error::Invalid`] for zero images or look-ahead, or `close_views` outside [0, 1].
    pub fn data(&self) -> Result<TrainData> {
        let variation = Variation {
            close_views: self.close_views,
            domain_randomization: self.domain_randomization,
        };
        variation.validate()?;
        if self.images_per_epoch == 0 || self.prefetch == 0 {
            return Err(Error::Invalid {
                name: "[stream]".into(),
                message: format!(
                    "images_per_epoch {} and prefetch {} must be at least 1",
                    self.images_per_epoch, self.prefetch
                ),
            });
        }
        Ok(TrainData::Stream {
            source: Arc::new(SimImages {
                seed: self.seed,
                variation,
            }),
            images_per_epoch: self.images_per_epoch,
            prefetch: self.prefetch,
        })
    }
}

/// A training recipe: the detector's settings and, optionally, the simulator stream.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Recipe {
    /// Everything but the data (`vservo_detect::train::TrainConfig`).
    pub train: TrainConfig,
    /// `[stream]`: train on the simulator instead of a folder.
    pub stream: Option<StreamConfig>,
}

impl Recipe {
    /// Parses a recipe: the `[stream]` table, then the rest as a `TrainConfig` (both refuse
    /// unknown keys).
    ///
    /// # Errors
    /// [`Error::Scenario`] naming the file for malformed TOML or an unknown key;
    /// [`Error::Invalid`] for values out of range.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self> {
        let bad = |message: String| Error::Scenario {
            path: path.to_path_buf(),
            line: None,
            message,
        };
        let mut table: toml::Table = toml::from_str(text).map_err(|e| bad(e.to_string()))?;
        let stream = match table.remove("stream") {
            Some(v) => Some(
                v.try_into::<StreamConfig>()
                    .map_err(|e| bad(format!("[stream]: {e}")))?,
            ),
            None => None,
        };
        let train: TrainConfig = table.try_into().map_err(|e| bad(e.to_string()))?;
        train.validate().map_err(|e| bad(e.to_string()))?;
        Ok(Self { train, stream })
    }

    /// Reads a recipe file.
    ///
    /// # Errors
    /// [`Error::Io`] naming the file, then as [`Recipe::from_toml_str`].
    pub fn from_toml_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml_str(&text, path)
    }
}

/// Trains a DETR as `recipe` says, on the VOC folder `data` or on the recipe's `[stream]`
/// (exactly one of the two), on the default device; the rest as
/// `vservo_detect::train::train_on`.
///
/// # Errors
/// [`Error::Invalid`] for both or neither data source; the stream's and training's errors.
pub fn train_detector(
    data: Option<&Path>,
    recipe: &Recipe,
    out: &Path,
    from: Option<&Path>,
    hook: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
) -> Result<TrainReport> {
    let data = match (data, &recipe.stream) {
        (Some(dir), None) => TrainData::Voc(dir.to_path_buf()),
        (None, Some(s)) => s.data()?,
        (Some(_), Some(_)) => {
            return Err(Error::Invalid {
                name: "training data".into(),
                message: "both --data and a [stream] table: name one".into(),
            });
        }
        (None, None) => {
            return Err(Error::Invalid {
                name: "training data".into(),
                message: "neither --data nor a [stream] table in the config".into(),
            });
        }
    };
    let device = vservo_detect::default_device();
    vservo_detect::train::train_on(&data, out, from, &recipe.train, &device, hook).map_err(|e| {
        Error::Detector {
            name: "training".into(),
            message: e.to_string(),
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_stream_is_the_folder_of_the_same_seed() {
        let dir = std::env::temp_dir().join(format!("vservo-stream-{}", std::process::id()));
        let variation = Variation {
            close_views: 0.5,
            domain_randomization: true,
        };
        let cfg = voc::DatasetConfig {
            images: 4,
            seed: 9,
            format: voc::ImageFormat::Png,
            variation,
        };
        voc::write_dataset(&dir, &cfg, &|_| {}).unwrap();
        let src = SimImages { seed: 9, variation };
        let split = vservo_detect::voc::VocSplit::load(&dir, "train").unwrap();
        assert!(!split.annotations.is_empty());
        let mut classes_seen = std::collections::BTreeSet::new();
        for ann in &split.annotations {
            let i: u64 = ann.id.parse().unwrap();
            let got = src.image(i).unwrap();
            let (rgb, w, h) =
                vservo_detect::infer::read_rgb(&split.image_path(ann).unwrap()).unwrap();
            assert_eq!((got.width, got.height), (w, h));
            assert!(got.rgb == rgb, "image {i}: the PNG's pixels");
            let want: Vec<(String, [f64; 4])> = ann
                .objects
                .iter()
                .map(|o| (o.name.clone(), o.bbox))
                .collect();
            let have: Vec<(String, [f64; 4])> =
                got.objects.into_iter().map(|o| (o.class, o.bbox)).collect();
            assert_eq!(have, want, "image {i}: the annotation's boxes");
            classes_seen.extend(have.into_iter().map(|(c, _)| c));
        }
        // the source's label set holds every class the scenes draw, sorted as a folder's
        let classes = src.classes();
        assert!(classes.windows(2).all(|w| w[0] < w[1]));
        assert!(classes_seen.iter().all(|c| classes.contains(c)));
        assert_eq!(src.image(2).unwrap(), src.image(2).unwrap());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_recipe_splits_its_stream_table_from_the_training_settings() {
        let p = Path::new("recipe.toml");
        let r = Recipe::from_toml_str(
            "epochs = 3\n[stream]\nseed = 5\nimages_per_epoch = 12\n[crop]\nsize = [320, 240]\n",
            p,
        )
        .unwrap();
        assert_eq!(r.train.epochs, 3);
        assert!(r.train.crop.is_some());
        let s = r.stream.unwrap();
        assert_eq!((s.seed, s.images_per_epoch, s.prefetch), (5, 12, 8));
        assert!(s.domain_randomization && s.data().is_ok());
        assert_eq!(Recipe::from_toml_str("", p).unwrap(), Recipe::default());
        for (text, says) in [
            ("[stream]\nsede = 5\n", "sede"),
            ("epoch = 5\n", "epoch"),
            ("[stream]\nclose_views = 2.0\n", ""),
            ("[stream]\nimages_per_epoch = 0\n", ""),
            ("epochs = \"many\"\n", "epochs"),
            ("batch_size = 0\n", "batch"),
        ] {
            let err = Recipe::from_toml_str(text, p)
                .and_then(|r| r.stream.map_or(Ok(()), |s| s.data().map(|_| ())));
            let msg = err.expect_err(text).to_string();
            assert!(msg.contains(says), "{text}: {msg}");
        }
        let go = &mut |_: &Progress| ControlFlow::Continue(());
        let out = Path::new("/nonexistent/out");
        let both = Recipe {
            stream: Some(StreamConfig::default()),
            ..Recipe::default()
        };
        let err = train_detector(Some(p), &both, out, None, go).unwrap_err();
        assert!(err.to_string().contains("both"), "{err}");
        let err = train_detector(None, &Recipe::default(), out, None, go).unwrap_err();
        assert!(err.to_string().contains("neither"), "{err}");
    }
}
