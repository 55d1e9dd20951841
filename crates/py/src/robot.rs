//! `vservo.Robot`: a six-revolute-joint arm (the ER20-1780 preset or a URDF), its forward
//! kinematics, Jacobians and inverse kinematics, as `vservo robot fk | jacobian | ik` compute
//! them (the same library calls, so the same bits).

use crate::convert::{OrPy, array1, bad, joints, matrix6, pose, pose_array, to_py};
use numpy::{PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;
use vservo_robot::math::JointVec;
use vservo_robot::{Chain, Frame};

/// A six-revolute-joint arm.
///
/// Robot(name="er20-1780", d6=0.104): a preset (the paper's ESTUN ER20-1780, flange offset d6
/// in m). Robot.from_urdf(path, tip=None): a URDF arm. Frames: "flange", "tool", "camera".
#[pyclass(module = "vservo._vservo", frozen)]
pub struct Robot {
    pub(crate) chain: Chain,
}

fn frame(s: &str) -> PyResult<Frame> {
    match s {
        "flange" => Ok(Frame::Flange),
        "tool" => Ok(Frame::Tool),
        "camera" => Ok(Frame::Camera),
        _ => Err(bad(
            "frame",
            format!("{s:?} is not one of \"flange\", \"tool\", \"camera\""),
        )),
    }
}

#[pymethods]
impl Robot {
    #[new]
    #[pyo3(signature = (name = "er20-1780", d6 = 0.104))]
    fn new(name: &str, d6: f64) -> PyResult<Self> {
        if !(d6.is_finite() && d6 >= 0.0) {
            return Err(bad("d6", format!("{d6} is not a finite length >= 0")));
        }
        Ok(Self {
            chain: Chain::preset(name, d6).py()?,
        })
    }

    /// A URDF arm; `tip` names the flange link (default: followed from the root).
    #[staticmethod]
    #[pyo3(signature = (path, tip = None))]
    fn from_urdf(path: PathBuf, tip: Option<&str>) -> PyResult<Self> {
        if !path.is_file() {
            return Err(pyo3::exceptions::PyFileNotFoundError::new_err(format!(
                "{}: no such file",
                path.display()
            )));
        }
        Ok(Self {
            chain: Chain::from_urdf_file(&path, tip).py()?,
        })
    }

    /// The arm's name.
    #[getter]
    fn name(&self) -> &str {
        self.chain.name()
    }

    /// Joint limits: a dict of 6-vectors "min", "max" (rad), "max_velocity" (rad/s),
    /// "max_acceleration" (rad/s²).
    fn limits<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let l = self.chain.limits();
        let d = PyDict::new(py);
        d.set_item("min", array1(py, &l.map(|x| x.min)))?;
        d.set_item("max", array1(py, &l.map(|x| x.max)))?;
        d.set_item("max_velocity", array1(py, &l.map(|x| x.max_velocity)))?;
        d.set_item(
            "max_acceleration",
            array1(py, &l.map(|x| x.max_acceleration)),
        )?;
        Ok(d)
    }

    /// The 4×4 pose of `frame` in the base frame at joints `q` (rad).
    #[pyo3(signature = (q, frame = "flange"))]
    fn fk<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray1<'py, f64>,
        frame: &str,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let f = self::frame(frame)?;
        let q = joints(&q, "q")?;
        Ok(pose_array(py, &self.chain.fk_frame(&q, f)))
    }

    /// The 6×6 Jacobian of `frame` at `q`, rows (v, ω): expressed in the base frame
    /// (`expressed="base"`, roboticstoolbox `jacob0`) or in `frame` itself ("local", `jacobe`).
    #[pyo3(signature = (q, frame = "flange", expressed = "base"))]
    fn jacobian<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray1<'py, f64>,
        frame: &str,
        expressed: &str,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let f = self::frame(frame)?;
        let q = joints(&q, "q")?;
        let j = match expressed {
            "base" => self.chain.jacobian_base(&q, f),
            "local" => self.chain.jacobian_local(&q, f),
            _ => {
                return Err(bad(
                    "expressed",
                    format!("{expressed:?} is not \"base\" or \"local\""),
                ));
            }
        };
        Ok(matrix6(py, &j))
    }

    /// Inverse kinematics of the flange pose `pose` (4×4): every solution (`all=True`, the
    /// analytic branches) or the one nearest `seed`; each a dict with "q", "branch" (shoulder,
    /// elbow, wrist; None from the numeric solver), "within_limits" and the residuals.
    /// `numeric=True` uses the numeric solver (any arm). An unreachable pose is a ValueError.
    #[pyo3(signature = (pose, seed = None, all = true, numeric = false))]
    fn ik<'py>(
        &self,
        py: Python<'py>,
        pose: PyReadonlyArray2<'py, f64>,
        seed: Option<PyReadonlyArray1<'py, f64>>,
        all: bool,
        numeric: bool,
    ) -> PyResult<Vec<Bound<'py, PyDict>>> {
        let target = self::pose_checked(&pose)?;
        let seed = match seed {
            Some(s) => joints(&s, "seed")?,
            None => JointVec::zeros(),
        };
        let (_, found) =
            vservo_robot::solve_pose(&self.chain, &target, &seed, all, numeric).py()?;
        found
            .iter()
            .map(|s| {
                let d = PyDict::new(py);
                d.set_item("q", array1(py, s.q.as_slice()))?;
                d.set_item("branch", to_py(py, &s.branch)?)?;
                d.set_item("within_limits", s.within_limits)?;
                d.set_item("position_residual", s.position_residual)?;
                d.set_item("orientation_residual", s.orientation_residual)?;
                Ok(d)
            })
            .collect()
    }

    fn __repr__(&self) -> String {
        format!("Robot({:?})", self.chain.name())
    }
}

fn pose_checked(p: &PyReadonlyArray2<'_, f64>) -> PyResult<vservo_robot::math::Pose> {
    pose(p, "pose")
}
