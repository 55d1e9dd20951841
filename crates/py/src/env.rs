//! `vservo._vservo.ServoEnv`: the servo task one step at a time (`vservo_run::env`), the core
//! of the Gymnasium environment `vservo.gym.ServoEnv` (which adds the spaces and the checks).

use crate::convert::{OrPy, array1, bad};
use crate::run::scenario;
use numpy::ndarray::Array3;
use numpy::{IntoPyArray, PyArray1, PyArray3, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use std::sync::Mutex;
use vservo_run::env::{ActionKind, EnvConfig, EnvObservation, RewardConfig};
use vservo_run::{DetectorChoice, PredictorChoice, RunSpec};

/// The servo task as an environment: reset(seed) -> observation; step(action) ->
/// (observation, reward, terminated, truncated, info); law_action() -> the IBVS law's action.
///
/// ServoEnv(scenario="static", detector="oracle", action="joints", seconds=None, models=None,
/// reward=None, start_azimuth=0.35): `action` "joints" (rad/s) or "twist" (camera frame,
/// m/s and rad/s); `reward` a dict of error_scale_px, converged_bonus, lost_penalty,
/// limit_penalty.
#[pyclass(module = "vservo._vservo", frozen)]
pub struct ServoEnv {
    // boxed: a DETR inside holds over-aligned (64 B) tensors; Python objects are 16-B aligned
    inner: Box<Mutex<vservo_run::env::ServoEnv>>,
}

impl ServoEnv {
    fn lock(&self) -> std::sync::MutexGuard<'_, vservo_run::env::ServoEnv> {
        self.inner
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

fn observation<'py>(py: Python<'py>, o: &EnvObservation) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("box", array1(py, &o.box_px))?;
    d.set_item("error", array1(py, &o.error_px))?;
    d.set_item("depth", array1(py, &[o.depth]))?;
    d.set_item("detected", i64::from(o.detected))?;
    d.set_item("q", array1(py, &o.q))?;
    d.set_item("q_dot", array1(py, &o.q_dot))?;
    Ok(d)
}

#[pymethods]
impl ServoEnv {
    #[new]
    #[pyo3(signature = (scenario = "static", detector = "oracle", action = "joints",
        seconds = None, models = None, reward = None, start_azimuth = 0.35))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        scenario: &str,
        detector: &str,
        action: &str,
        seconds: Option<f64>,
        models: Option<PathBuf>,
        reward: Option<&Bound<'_, PyDict>>,
        start_azimuth: f64,
    ) -> PyResult<Self> {
        let sc = self::scenario(scenario, seconds, None)?;
        let action = match action {
            "joints" => ActionKind::Joints,
            "twist" => ActionKind::Twist,
            _ => {
                return Err(bad(
                    "action",
                    format!("{action:?} is not \"joints\" or \"twist\""),
                ));
            }
        };
        let mut r = RewardConfig::default();
        if let Some(d) = reward {
            for (k, v) in d.iter() {
                let key: String = k.extract()?;
                let v: f64 = v
                    .extract()
                    .map_err(|_| bad("reward", format!("{key} is not a number")))?;
                match key.as_str() {
                    "error_scale_px" => r.error_scale_px = v,
                    "converged_bonus" => r.converged_bonus = v,
                    "lost_penalty" => r.lost_penalty = v,
                    "limit_penalty" => r.limit_penalty = v,
                    _ => {
                        return Err(bad(
                            "reward",
                            format!(
                                "unknown term {key:?} (error_scale_px, converged_bonus, lost_penalty, limit_penalty)"
                            ),
                        ));
                    }
                }
            }
        }
        let spec = RunSpec {
            scenario: sc,
            seed: 0,
            detector: DetectorChoice::parse(detector, models.as_deref()).py()?,
            predictor: PredictorChoice::None,
            animate: false,
        };
        let cfg = EnvConfig {
            action,
            reward: r,
            start_azimuth,
            ..EnvConfig::new(spec)
        };
        let env = py.detach(|| vservo_run::env::ServoEnv::new(cfg)).py()?;
        Ok(Self {
            inner: Box::new(Mutex::new(env)),
        })
    }

    /// Each action component's bound (|a_i| <= bound_i; larger actions are clipped).
    #[getter]
    fn action_bounds<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        array1(py, &self.lock().action_bounds())
    }

    /// Joint position limits (rad): (min, max), two 6-vectors.
    #[getter]
    fn joint_limits<'py>(
        &self,
        py: Python<'py>,
    ) -> (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>) {
        let l = self.lock().chain().limits();
        (array1(py, &l.map(|x| x.min)), array1(py, &l.map(|x| x.max)))
    }

    /// Joint velocity limits (rad/s), a 6-vector.
    #[getter]
    fn max_joint_velocity<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let l = self.lock().chain().limits();
        array1(py, &l.map(|x| x.max_velocity))
    }

    /// (height, width) of the hand camera's image.
    #[getter]
    fn image_shape(&self) -> (usize, usize) {
        let e = self.lock();
        let i = e.intrinsics();
        (i.height_px as usize, i.width_px as usize)
    }

    /// Seconds of simulated time per step.
    #[getter]
    fn dt(&self) -> f64 {
        1.0 / f64::from(self.lock().config().spec.scenario.clocks.camera_hz)
    }

    /// Simulated seconds before an episode is truncated.
    #[getter]
    fn seconds(&self) -> f64 {
        self.lock().config().spec.scenario.seconds
    }

    /// The episode's desired box s* (px).
    fn desired_box<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(array1(py, &self.lock().desired_box().py()?))
    }

    /// Starts an episode drawn from `seed`; returns its first observation.
    fn reset<'py>(&self, py: Python<'py>, seed: u64) -> PyResult<Bound<'py, PyDict>> {
        let o = py.detach(|| self.lock().reset(seed)).py()?;
        observation(py, &o)
    }

    /// Holds `action` (6 numbers) for one camera frame: (observation, reward, terminated,
    /// truncated, info).
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &self,
        py: Python<'py>,
        action: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<(Bound<'py, PyDict>, f64, bool, bool, Bound<'py, PyDict>)> {
        let a: Vec<f64> = action.as_array().iter().copied().collect();
        let s = py.detach(|| self.lock().step(&a)).py()?;
        let info = PyDict::new(py);
        info.set_item("t", s.info.t)?;
        info.set_item("error_px", s.info.error_px)?;
        info.set_item("true_error_px", s.info.true_error_px)?;
        info.set_item("converged", s.info.converged)?;
        info.set_item("lost", s.info.lost)?;
        info.set_item("joint_limit", s.info.joint_limit)?;
        Ok((
            observation(py, &s.observation)?,
            s.reward,
            s.terminated,
            s.truncated,
            info,
        ))
    }

    /// The IBVS law's action on the current observation (zeros while it holds).
    fn law_action<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let a = self.lock().law_action().py()?;
        Ok(array1(py, &a))
    }

    /// The hand camera's last image (uint8 H×W×3, a copy).
    fn image<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<u8>>> {
        let e = self.lock();
        let i = e.intrinsics();
        let (h, w) = (i.height_px as usize, i.width_px as usize);
        let a =
            Array3::from_shape_vec((h, w, 3), e.image().to_vec()).map_err(|e| bad("image", e))?;
        Ok(a.into_pyarray(py))
    }
}
