//! `vservo.Detector`: a DETR folder (Hugging Face `DetrForObjectDetection` layout, or the name
//! of a committed model such as `small-detr`) run on RGB images, as `vservo detect infer` runs
//! it; and VOC07 evaluation, as `vservo detect eval`.

use crate::convert::{OrPy, bad};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyReadonlyArray3};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use std::sync::Mutex;
use vservo_detect::Detr;

/// A DETR detector.
///
/// Detector(weights="small-detr", threshold=0.5, models=None): a DETR folder or a committed
/// model's name (looked for in `models`, then $VSERVO_MODELS, then the copies built in).
#[pyclass(module = "vservo._vservo", frozen)]
pub struct Detector {
    // boxed: burn-flex tensors are over-aligned (64 B) and a Python object is only 16-B aligned
    detr: Box<Mutex<Detr>>,
    threshold: f32,
    folder: PathBuf,
}

#[pymethods]
impl Detector {
    #[new]
    #[pyo3(signature = (weights = "small-detr", threshold = 0.5, models = None))]
    fn new(weights: &str, threshold: f32, models: Option<PathBuf>) -> PyResult<Self> {
        if !(0.0..=1.0).contains(&threshold) {
            return Err(bad("threshold", format!("{threshold} is not in [0, 1]")));
        }
        let dir = vservo_detect::resolve_weights(weights, models.as_deref()).py()?;
        if !dir.join("config.json").is_file() {
            return Err(pyo3::exceptions::PyFileNotFoundError::new_err(format!(
                "{weights}: not a committed model's name nor a DETR folder ({} has no config.json)",
                dir.display()
            )));
        }
        let detr = Detr::load(&dir).py()?;
        Ok(Self {
            detr: Box::new(Mutex::new(detr)),
            threshold,
            folder: dir,
        })
    }

    /// The class names, by label id.
    #[getter]
    fn classes(&self) -> Vec<String> {
        let d = self
            .detr
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        d.config.id2label.clone()
    }

    /// The model's folder.
    #[getter]
    fn folder(&self) -> PathBuf {
        self.folder.clone()
    }

    /// Detections in `rgb` (uint8 H×W×3): a dict of "boxes" (N×4 float64, x0 y0 x1 y1 px),
    /// "scores" (N float32), "labels" (N int64 ids) and "classes" (N names), best first.
    /// Releases the GIL while the network runs.
    #[pyo3(signature = (rgb, threshold = None))]
    fn detect<'py>(
        &self,
        py: Python<'py>,
        rgb: PyReadonlyArray3<'py, u8>,
        threshold: Option<f32>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let th = threshold.unwrap_or(self.threshold);
        if !(0.0..=1.0).contains(&th) {
            return Err(bad("threshold", format!("{th} is not in [0, 1]")));
        }
        let shape = rgb.as_array().shape().to_vec();
        if shape.len() != 3 || shape[2] != 3 || shape[0] == 0 || shape[1] == 0 {
            return Err(bad(
                "rgb",
                format!("expected a non-empty H x W x 3 uint8 array, got shape {shape:?}"),
            ));
        }
        let (h, w) = (shape[0], shape[1]);
        // zero-copy when C-contiguous; a strided view is copied once
        let owned;
        let pixels: &[u8] = match rgb.as_slice() {
            Ok(s) => s,
            Err(_) => {
                owned = rgb.as_array().iter().copied().collect::<Vec<u8>>();
                &owned
            }
        };
        let mut dets = py
            .detach(|| {
                let d = self
                    .detr
                    .lock()
                    .unwrap_or_else(std::sync::PoisonError::into_inner);
                d.detect(pixels, w, h, th)
            })
            .py()?;
        dets.sort_by(|a, b| b.score.total_cmp(&a.score));
        let n = dets.len();
        let boxes = Array2::from_shape_fn((n, 4), |(i, k)| f64::from(dets[i].box_xyxy[k]));
        let out = PyDict::new(py);
        out.set_item("boxes", boxes.into_pyarray(py))?;
        out.set_item(
            "scores",
            PyArray1::from_iter(py, dets.iter().map(|d| d.score)),
        )?;
        out.set_item(
            "labels",
            PyArray1::from_iter(py, dets.iter().map(|d| d.label as i64)),
        )?;
        out.set_item(
            "classes",
            dets.iter()
                .map(|d| d.class_name.clone())
                .collect::<Vec<_>>(),
        )?;
        Ok(out)
    }

    fn __repr__(&self) -> String {
        format!("Detector({:?})", self.folder.display().to_string())
    }
}

/// VOC07 evaluation of a DETR on a VOC folder's split, as `vservo detect eval` (a dict: mAP,
/// per-class AP, precision/recall points).
#[pyfunction]
#[pyo3(signature = (weights, data, split = "test", models = None))]
pub fn evaluate<'py>(
    py: Python<'py>,
    weights: &str,
    data: PathBuf,
    split: &str,
    models: Option<PathBuf>,
) -> PyResult<Bound<'py, PyAny>> {
    if !data.is_dir() {
        return Err(pyo3::exceptions::PyFileNotFoundError::new_err(format!(
            "{}: no such VOC folder",
            data.display()
        )));
    }
    let dir = vservo_detect::resolve_weights(weights, models.as_deref()).py()?;
    let detr = Detr::load(&dir).py()?;
    let ev = py
        .detach(|| {
            use vservo_detect::eval::EvalConfig;
            use vservo_detect::voc::{DetectionSource, evaluate_voc};
            let source = DetectionSource::Detector(&detr);
            evaluate_voc(
                &data,
                split,
                &source,
                &EvalConfig::default(),
                None,
                &mut |_, _| {},
            )
        })
        .py()?;
    crate::convert::json(py, &ev.report.summary_json())
}
