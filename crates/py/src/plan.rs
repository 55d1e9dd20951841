//! `vservo.plan_dataset`: the paper's dataset of 3-5-3 trajectories timed by PSO, as
//! `vservo plan dataset` generates it, as numpy columns; and `vservo.Predictor`, a motion
//! predictor (a committed model such as `bilstm-kan`, a model folder, or a classical baseline)
//! on a history of target positions.

use crate::convert::{OrPy, bad, to_py};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use std::sync::Mutex;
use vservo_plan::dataset::{self, DatasetConfig};
use vservo_plan::plan::Solver;
use vservo_robot::Chain;
use vservo_run::PredictorChoice;

/// The dataset (`vservo plan dataset`): `(columns, meta)`, columns a dict of numpy arrays in file
/// order (traj_id and step int64; t, x, y, z and with `joints` q1…q6, qd1…, qdd1… float64), meta
/// the file's metadata. Releases the GIL.
#[pyfunction]
#[pyo3(signature = (trajectories = 1000, seed = 0, speed_scale = None, joints = false,
    solver = "pso"))]
pub fn plan_dataset<'py>(
    py: Python<'py>,
    trajectories: usize,
    seed: u64,
    speed_scale: Option<f64>,
    joints: bool,
    solver: &str,
) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyAny>)> {
    if trajectories == 0 {
        return Err(bad("trajectories", "must be at least 1"));
    }
    let mut cfg = DatasetConfig {
        trajectories,
        seed,
        joint_columns: joints,
        solver: match solver {
            "pso" => Solver::Pso,
            "ratio" => Solver::RatioSearch,
            _ => {
                return Err(bad(
                    "solver",
                    format!("{solver:?} is not \"pso\" or \"ratio\""),
                ));
            }
        },
        ..DatasetConfig::default()
    };
    if let Some(s) = speed_scale {
        cfg.speed_scale = s;
    }
    let chain = Chain::er20_1780(0.104).py()?;
    let data = py
        .detach(|| dataset::generate(&chain, &cfg, &|_| {}))
        .py()?;
    let cols = PyDict::new(py);
    let rows: Vec<(usize, usize, &dataset::TrajectoryRows)> = data
        .trajectories
        .iter()
        .enumerate()
        .flat_map(|(k, tr)| (0..tr.t.len()).map(move |i| (k, i, tr)))
        .collect();
    let ints = |f: &dyn Fn(&(usize, usize, &dataset::TrajectoryRows)) -> usize| {
        PyArray1::from_iter(py, rows.iter().map(|r| f(r) as i64))
    };
    cols.set_item("traj_id", ints(&|r| r.0))?;
    cols.set_item("step", ints(&|r| r.1))?;
    cols.set_item(
        "t",
        PyArray1::from_iter(py, rows.iter().map(|(_, i, tr)| tr.t[*i])),
    )?;
    for (c, name) in ["x", "y", "z"].iter().enumerate() {
        cols.set_item(
            *name,
            PyArray1::from_iter(py, rows.iter().map(|(_, i, tr)| tr.xyz[*i][c])),
        )?;
    }
    if joints {
        for (d, prefix) in ["q", "qd", "qdd"].iter().enumerate() {
            for j in 0..6 {
                cols.set_item(
                    format!("{prefix}{}", j + 1),
                    PyArray1::from_iter(py, rows.iter().map(|(_, i, tr)| tr.joints[*i][d][j])),
                )?;
            }
        }
    }
    Ok((cols, to_py(py, &data.meta)?))
}

/// Rows of `v` as an N×6 array.
fn rows6<'py>(py: Python<'py>, v: &[vservo_robot::math::JointVec]) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((v.len(), 6), |(i, j)| v[i][j]).into_pyarray(py)
}

/// One random 3-5-3 trajectory of `seed` (`vservo plan trajectory`): a dict of "waypoints" (4×6
/// joints, rad), "waypoint_positions" (4×3 flange positions, m), "before" (the equal split's
/// segment times, s), "after" (optimised by `solver`), "exact_total" (the exact optimum's total,
/// s), "gap_to_exact", "reference_total" (the time-optimal rest-to-rest reference, s), "samples"
/// (t, and q, qd, qdd as N×6) and "route" (N×3 flange positions). Releases the GIL.
#[pyfunction]
#[pyo3(signature = (seed = 0, speed_scale = 1.0, solver = "pso", table7_as_printed = false,
    d6 = 0.104))]
pub fn plan_trajectory<'py>(
    py: Python<'py>,
    seed: u64,
    speed_scale: f64,
    solver: &str,
    table7_as_printed: bool,
    d6: f64,
) -> PyResult<Bound<'py, PyDict>> {
    use vservo_plan::plan::{PlanConfig, plan_random_scaled};
    use vservo_plan::pso::PsoConfig;
    let cfg = PlanConfig {
        solver: match solver {
            "pso" => Solver::Pso,
            "ratio" => Solver::RatioSearch,
            _ => {
                return Err(bad(
                    "solver",
                    format!("{solver:?} is not \"pso\" or \"ratio\""),
                ));
            }
        },
        pso: if table7_as_printed {
            PsoConfig::table7_as_printed()
        } else {
            PsoConfig::table7()
        },
        ..PlanConfig::default()
    };
    let chain = Chain::er20_1780(d6).py()?;
    let (plan, _) = py
        .detach(|| plan_random_scaled(&chain, speed_scale, &cfg, seed))
        .py()?;
    let d = PyDict::new(py);
    d.set_item("waypoints", rows6(py, &plan.waypoints))?;
    let wp = &plan.waypoint_positions;
    d.set_item(
        "waypoint_positions",
        Array2::from_shape_fn((4, 3), |(i, k)| wp[i][k]).into_pyarray(py),
    )?;
    d.set_item("before", plan.before.to_vec())?;
    d.set_item("after", plan.after.to_vec())?;
    d.set_item("exact_total", plan.exact.as_ref().map(|e| e.total))?;
    d.set_item("gap_to_exact", plan.gap_to_exact)?;
    d.set_item("reference_total", plan.reference.as_ref().map(|r| r.total))?;
    let s = &plan.after_samples;
    let samples = PyDict::new(py);
    samples.set_item("t", PyArray1::from_slice(py, &s.t))?;
    samples.set_item("q", rows6(py, &s.q))?;
    samples.set_item("qd", rows6(py, &s.qd))?;
    samples.set_item("qdd", rows6(py, &s.qdd))?;
    d.set_item("samples", samples)?;
    let r = &plan.route;
    d.set_item(
        "route",
        Array2::from_shape_fn((r.len(), 3), |(i, k)| r[i][k]).into_pyarray(py),
    )?;
    Ok(d)
}

/// A motion predictor: `predict(history)` gives the `horizon` next target positions (m) after
/// `window` past ones, `period` s apart.
///
/// Predictor(name="bilstm-kan", models=None): a committed model (bilstm-kan,
/// transformer-mlp+ridge), a model folder, or a baseline (hold, const-vel, const-acc, kalman,
/// ridge; ridge is fitted on the dataset first, a few seconds).
#[pyclass(module = "vservo._vservo", frozen)]
pub struct Predictor {
    // boxed: a network's tensors are over-aligned (64 B); Python objects are 16-B aligned
    inner: Box<Mutex<Box<dyn vservo_run::Predictor>>>,
}

#[pymethods]
impl Predictor {
    #[new]
    #[pyo3(signature = (name = "bilstm-kan", models = None))]
    fn new(py: Python<'_>, name: &str, models: Option<PathBuf>) -> PyResult<Self> {
        let choice = PredictorChoice::parse(name, models.as_deref()).py()?;
        let p = py
            .detach(|| choice.build(None))
            .py()?
            .ok_or_else(|| bad("name", format!("{name:?} predicts nothing")))?;
        Ok(Self {
            inner: Box::new(Mutex::new(p)),
        })
    }

    /// History length W (samples).
    #[getter]
    fn window(&self) -> usize {
        self.lock().window()
    }

    /// Prediction horizon H (samples).
    #[getter]
    fn horizon(&self) -> usize {
        self.lock().horizon()
    }

    /// Sample period (s).
    #[getter]
    fn period(&self) -> f64 {
        self.lock().period()
    }

    /// Its name.
    #[getter]
    fn name(&self) -> String {
        self.lock().name()
    }

    /// The H next positions (H×3, m) after `history` (W×3 positions, m, oldest first).
    fn predict<'py>(
        &self,
        py: Python<'py>,
        history: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let h = history.as_array();
        let w = self.window();
        if h.shape() != [w, 3] {
            return Err(bad(
                "history",
                format!("expected a {w} x 3 array, got {:?}", h.shape()),
            ));
        }
        if h.iter().any(|x| !x.is_finite()) {
            return Err(bad("history", "not finite"));
        }
        let hist: Vec<[f64; 3]> = h.rows().into_iter().map(|r| [r[0], r[1], r[2]]).collect();
        let out = py.detach(|| self.lock().predict(&hist)).py()?;
        let a = Array2::from_shape_fn((out.len(), 3), |(i, k)| out[i][k]);
        Ok(a.into_pyarray(py))
    }
}

impl Predictor {
    fn lock(&self) -> std::sync::MutexGuard<'_, Box<dyn vservo_run::Predictor>> {
        self.inner
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}
