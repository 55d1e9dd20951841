//! # vservo-detect: DETR detection and VOC evaluation
//!
//! Object detection for the servo target (Hao et al., Electronics 2024, 13, 3487, §3.2 and
//! §4.2, Table 6, Figs. 21-33): PASCAL VOC data ([`voc`]), the VOC devkit metric ([`eval`]),
//! box algebra ([`boxes`]), an exact assignment solver ported from scipy ([`lsap`]) and DETR's
//! Hungarian matcher ([`matcher`]).
//!
//! Box conventions: inside the crate a box is `[x0, y0, x1, y1]` in continuous pixel
//! coordinates of the original image (origin at the top-left corner of the top-left pixel,
//! x right, y down, width `x1 − x0`), or normalised `(cx, cy, w, h)` in [0, 1] for DETR.
//! VOC files (annotations and devkit results) hold 1-based inclusive pixel indices; they are
//! converted at the file edge ([`voc::from_devkit`], [`voc::to_devkit`]), except by [`eval`],
//! which is the devkit metric and works on the files' own numbers.
//!
//! DETR (Carion et al., ECCV 2020) on burn 0.22: the model ([`model`]), Hugging Face
//! `DetrForObjectDetection` folders loaded and saved with tensor-for-tensor parity ([`hf`]),
//! `DetrImageProcessor`'s pipeline ([`preprocess`], [`postprocess`]), and the one-call
//! detector the closed loop uses, [`Detr`] (RGB8 row-major in, boxes in pixels out):
//! ```no_run
//! # fn main() -> vservo_detect::Result<()> {
//! let detr = vservo_detect::Detr::load("models/small-detr")?;
//! let (w, h) = (320, 240);
//! let rgb = vec![0u8; w * h * 3]; // RGB8, row-major
//! for d in detr.detect(&rgb, w, h, 0.5)? {
//!     println!("{} {:.2} {:?}", d.class_name, d.score, d.box_xyxy);
//! }
//! # Ok(()) }
//! ```
//!
//! Data and evaluation: PASCAL VOC folders and devkit results files ([`voc`]), the VOC devkit
//! metric with PR curves and F1 ([`eval`]), box algebra ([`boxes`]), scipy's exact assignment
//! solver ([`lsap`]) and DETR's Hungarian matcher ([`matcher`]).
//!
#![warn(missing_docs)]

pub mod anchor;
pub mod boxes;
pub mod crop;
pub mod denoise;
pub mod dense;
pub mod error;
pub mod eval;
pub(crate) mod extras;
pub mod hf;
pub mod hf_config;
pub mod infer;
pub(crate) mod loss;
pub mod lsap;
pub mod matcher;
pub mod model;
pub mod postprocess;
pub mod preprocess;
pub mod source;
pub mod speed;
pub mod step_speed;
pub mod train;
pub mod voc;

use std::path::{Path, PathBuf};

use burn::tensor::{Device, Tensor, TensorData};

pub use error::{Error, Result};
pub use model::{DetrConfig, DetrModel};
pub use postprocess::Detection;
pub use preprocess::ProcessorConfig;

/// The device of the enabled backend (burn-flex on the CPU by default).
#[must_use]
pub fn default_device() -> Device {
    Device::default()
}

/// Resolve `--weights`: an existing folder, or the name of a committed model (`small-detr`)
/// found by [`vservo_models::find`] (`models`, then `VSERVO_MODELS`, then the copy embedded in
/// the binary); anything else is returned as the path it names, for the loader to report.
///
/// # Errors
/// Writing the embedded copy to the cache failed.
pub fn resolve_weights(name: &str, models: Option<&Path>) -> Result<PathBuf> {
    let p = PathBuf::from(name);
    if p.exists() || name.contains('/') {
        return Ok(p);
    }
    let found = vservo_models::find(name, models).map_err(|e| Error::Invalid {
        what: format!("model {name}"),
        value: e.to_string(),
        expected: "a writable cache folder (VSERVO_CACHE)".into(),
    })?;
    Ok(found.unwrap_or(p))
}

/// A tensor's values on the host as `f32` (`what` names it in the error).
pub(crate) fn host_f32<const D: usize>(t: Tensor<D>, what: &str) -> Result<Vec<f32>> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .map_err(|e| Error::Image {
            what: what.into(),
            msg: format!("{e:?}"),
        })
}

/// Raw model output for one image.
#[derive(Debug, Clone, PartialEq)]
pub struct RawOutput {
    /// `[Q, num_labels + 1]` row-major.
    pub logits: Vec<f32>,
    /// `[Q, 4]` `(cx, cy, w, h)` in `[0, 1]`.
    pub boxes: Vec<f32>,
    /// `num_labels + 1`.
    pub classes_plus_one: usize,
}

/// A loaded DETR with its image processor: the detector of the closed loop.
#[derive(Debug, Clone)]
pub struct Detr {
    /// Shape and class names.
    pub config: DetrConfig,
    /// Weights (read-only: the folded inference trunk is built from them).
    model: DetrModel,
    /// Pre-processing settings.
    pub processor: ProcessorConfig,
    /// The backbone and projection folded for inference ([`model::fused`]); `None` on an
    /// autodiff device or for a layer it does not run.
    fused: Option<model::fused::FusedTrunk>,
    device: Device,
}

impl Detr {
    /// Load a Hugging Face DETR folder (see [`hf`]) on the default device.
    pub fn load(dir: impl AsRef<Path>) -> Result<Self> {
        Self::load_on(dir, &default_device())
    }

    /// Load on `device`.
    pub fn load_on(dir: impl AsRef<Path>, device: &Device) -> Result<Self> {
        let l = hf::load_folder(dir.as_ref(), device)?;
        Ok(Self::from_parts(l.config, l.model, l.processor, device))
    }

    /// Wrap a model in memory.
    #[must_use]
    pub fn from_parts(
        config: DetrConfig,
        model: DetrModel,
        processor: ProcessorConfig,
        device: &Device,
    ) -> Self {
        let fused = (!device.is_autodiff())
            .then(|| {
                model::fused::FusedTrunk::new(&model.backbone, &model.input_projection, device)
            })
            .flatten();
        Self {
            config,
            model,
            processor,
            fused,
            device: device.clone(),
        }
    }

    /// The weights.
    #[must_use]
    pub fn model(&self) -> &DetrModel {
        &self.model
    }

    /// Whether inference runs the folded channels-last trunk ([`model::fused`]).
    #[must_use]
    pub fn is_fused(&self) -> bool {
        self.fused.is_some()
    }

    /// Run inference through the model's own modules (burn's convolutions and batch-norm,
    /// the path training differentiates) instead of the folded trunk.
    #[must_use]
    pub fn without_fused(mut self) -> Self {
        self.fused = None;
        self
    }

    /// Save as a Hugging Face folder that transformers loads back.
    pub fn save(&self, dir: impl AsRef<Path>) -> Result<()> {
        hf::save_folder(dir.as_ref(), &self.config, &self.model, &self.processor)
    }

    /// The model's output on already pre-processed `pixel_values` `[3, height, width]`.
    pub fn forward_pixels(
        &self,
        pixel_values: &[f32],
        width: usize,
        height: usize,
    ) -> Result<RawOutput> {
        if pixel_values.len() != 3 * width * height {
            return Err(Error::Image {
                what: "pixel_values".into(),
                msg: format!("{} values for 3×{height}×{width}", pixel_values.len()),
            });
        }
        let out = match &self.fused {
            Some(f) => {
                let (tokens, grid) = f.forward(pixel_values, 1, height, width)?;
                let enc = self
                    .model
                    .encode_tokens(tokens, grid, [height, width], None);
                self.model.forward_encoded(enc, false)
            }
            None => {
                let x: Tensor<4> = Tensor::from_data(
                    TensorData::new(pixel_values.to_vec(), [1, 3, height, width]),
                    &self.device,
                );
                self.model.forward(x, None, false)?
            }
        };
        let [_, _, c1] = out.last.logits.dims();
        Ok(RawOutput {
            logits: host_f32(out.last.logits, "model logits")?,
            boxes: host_f32(out.last.boxes, "model boxes")?,
            classes_plus_one: c1,
        })
    }

    /// Pre-process and run one RGB8 image (row-major, `height × width × 3`).
    pub fn forward_rgb(&self, rgb: &[u8], width: usize, height: usize) -> Result<RawOutput> {
        let p = preprocess::preprocess(rgb, width, height, &self.processor)?;
        self.forward_pixels(&p.pixel_values, p.width, p.height)
    }

    /// Detect objects in one RGB8 image: detections with `score > threshold`, in query
    /// order, boxes in pixels of this image.
    pub fn detect(
        &self,
        rgb: &[u8],
        width: usize,
        height: usize,
        threshold: f32,
    ) -> Result<Vec<Detection>> {
        let raw = self.forward_rgb(rgb, width, height)?;
        Ok(postprocess::post_process(
            &raw.logits,
            &raw.boxes,
            raw.classes_plus_one,
            width,
            height,
            threshold,
            &self.config.id2label,
        ))
    }
}
