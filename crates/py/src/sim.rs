//! `vservo.World`: the embedded simulator (the built-in scene or a `vservo sim scene` TOML):
//! the arm's joints, the objects' motion clock, and renders of the hand and the side camera
//! with their ground-truth boxes.

use crate::convert::{OrPy, array1, bad, joints, pose_array, to_py};
use numpy::ndarray::{Array2, Array3};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use std::sync::Mutex;
use vservo_sim::CameraId;
use vservo_vision::render::Frame;

/// The simulated cell: the arm, the table and its objects, the hand and the side camera.
///
/// World(scene=None): the built-in scene, or a scene TOML file (`vservo sim scene`).
#[pyclass(module = "vservo._vservo", frozen)]
pub struct World {
    // boxed, as every class here: Python objects are only 16-B aligned
    inner: Box<Mutex<vservo_sim::World>>,
}

pub(crate) fn camera(s: &str) -> PyResult<CameraId> {
    match s {
        "hand" => Ok(CameraId::Hand),
        "side" => Ok(CameraId::Side),
        _ => Err(bad("camera", format!("{s:?} is not \"hand\" or \"side\""))),
    }
}

impl World {
    fn lock(&self) -> std::sync::MutexGuard<'_, vservo_sim::World> {
        // a panic cannot poison it (no user code runs under the lock); take it back if it did
        self.inner
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

/// An image and its depth as numpy arrays.
pub(crate) type Images<'py> = (Bound<'py, PyArray3<u8>>, Bound<'py, PyArray2<f32>>);

/// An RGB8 frame as `H×W×3` and its depth as `H×W` (the vectors move into numpy, no copy).
pub(crate) fn frame_arrays(py: Python<'_>, f: Frame) -> PyResult<Images<'_>> {
    let (w, h) = (f.width, f.height);
    let rgb = Array3::from_shape_vec((h, w, 3), f.rgb).map_err(|e| bad("image", e))?;
    let depth = Array2::from_shape_vec((h, w), f.depth).map_err(|e| bad("depth", e))?;
    Ok((rgb.into_pyarray(py), depth.into_pyarray(py)))
}

/// A render: the images and the true boxes.
type Render<'py> = (
    Bound<'py, PyArray3<u8>>,
    Bound<'py, PyArray2<f32>>,
    Vec<Bound<'py, PyDict>>,
);

#[pymethods]
impl World {
    #[new]
    #[pyo3(signature = (scene = None))]
    fn new(scene: Option<PathBuf>) -> PyResult<Self> {
        if let Some(p) = &scene
            && !p.is_file()
        {
            return Err(pyo3::exceptions::PyFileNotFoundError::new_err(format!(
                "{}: no such scene file",
                p.display()
            )));
        }
        let w = vservo_run::target::load_world(scene.as_deref()).py()?;
        Ok(Self {
            inner: Box::new(Mutex::new(w)),
        })
    }

    /// Joint positions (rad).
    #[getter]
    fn joints<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        array1(py, self.lock().joints().as_slice())
    }

    /// Places the arm at `q` (rad; a ValueError outside the joint limits).
    fn set_joints(&self, q: PyReadonlyArray1<'_, f64>) -> PyResult<()> {
        let q = joints(&q, "q")?;
        self.lock().set_joints(&q).py()
    }

    /// The objects' motion clock (s).
    #[getter]
    fn time(&self) -> f64 {
        self.lock().time()
    }

    /// Sets the objects' motion clock (s).
    fn set_time(&self, t: f64) -> PyResult<()> {
        self.lock().set_time(t).py()
    }

    /// Number of objects in the scene.
    #[getter]
    fn object_count(&self) -> usize {
        self.lock().object_count()
    }

    /// The 4×4 world pose of object `i` at the current time.
    fn object_pose<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let p = self
            .lock()
            .object_pose(i)
            .ok_or_else(|| pyo3::exceptions::PyIndexError::new_err(format!("no object {i}")))?;
        Ok(pose_array(py, &p))
    }

    /// The 4×4 world pose of `camera` ("hand" or "side").
    fn camera_pose<'py>(
        &self,
        py: Python<'py>,
        camera: &str,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let c = self::camera(camera)?;
        Ok(pose_array(py, &self.lock().camera_pose(c).py()?))
    }

    /// The pinhole intrinsics of `camera`: fx, fy, cx, cy (px), width, height.
    fn intrinsics<'py>(&self, py: Python<'py>, camera: &str) -> PyResult<Bound<'py, PyAny>> {
        let c = self::camera(camera)?;
        to_py(py, &self.lock().intrinsics(c).py()?)
    }

    /// Renders `camera`: (rgb uint8 H×W×3, depth float32 H×W in m, boxes), boxes a list of dicts
    /// per visible object: name, class, bbox [x0, y0, x1, y1] (inclusive pixel indices), pixels,
    /// visible_fraction and the object's pose in the camera (c_t_o m, c_tu_o rad).
    #[pyo3(signature = (camera = "hand"))]
    fn render<'py>(&self, py: Python<'py>, camera: &str) -> PyResult<Render<'py>> {
        let c = self::camera(camera)?;
        let (frame, truth) = py
            .detach(|| {
                let mut w = self.lock();
                let intr = w.intrinsics(c)?;
                let mut f = Frame::new(&intr);
                w.render(c, &mut f)?;
                let t = w.truth(c, &f)?;
                Ok::<_, vservo_sim::Error>((f, t))
            })
            .py()?;
        let boxes = truth
            .iter()
            .filter(|t| t.bbox.is_some())
            .map(|t| {
                let d = PyDict::new(py);
                d.set_item("name", &t.name)?;
                d.set_item("class", t.class.name())?;
                d.set_item("bbox", t.bbox.map(|b| b.to_vec()))?;
                d.set_item("pixels", t.pixels)?;
                d.set_item("visible_fraction", t.visible_fraction)?;
                d.set_item("c_t_o", t.c_t_o.to_vec())?;
                d.set_item("c_tu_o", t.c_tu_o.to_vec())?;
                Ok(d)
            })
            .collect::<PyResult<Vec<_>>>()?;
        let (rgb, depth) = frame_arrays(py, frame)?;
        Ok((rgb, depth, boxes))
    }

    fn __repr__(&self) -> String {
        let w = self.lock();
        format!(
            "World({} objects, t = {} s, arm {:?})",
            w.object_count(),
            w.time(),
            w.chain().name()
        )
    }
}

/// Writes a PASCAL VOC data set of random scenes (`vservo sim dataset`): `images` renders under
/// `out` (JPEGImages, Annotations, ImageSets/Main train/val/test, summary.json), a fraction
/// `close_views` seen from close up as the hand camera sees its target, with `randomize` domain
/// randomisation (`vservo sim dataset --randomize`). Returns the summary. Releases the GIL.
#[pyfunction]
#[pyo3(signature = (out, images = 500, seed = 0, close_views = 0.0, png = false, randomize = false))]
pub fn voc_dataset(
    py: Python<'_>,
    out: PathBuf,
    images: usize,
    seed: u64,
    close_views: f64,
    png: bool,
    randomize: bool,
) -> PyResult<Bound<'_, PyAny>> {
    // close_views and images are checked by write_dataset
    use vservo_sim::voc;
    let cfg = voc::DatasetConfig {
        images,
        seed,
        format: if png {
            voc::ImageFormat::Png
        } else {
            voc::ImageFormat::Jpeg
        },
        variation: voc::Variation {
            close_views,
            domain_randomization: randomize,
        },
    };
    let summary = py.detach(|| voc::write_dataset(&out, &cfg, &|_| {})).py()?;
    to_py(py, &summary)
}
