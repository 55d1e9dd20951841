//! `vservo.Task`: the IBVS task on point features, ViSP's `vpServo` shape
//! (`compute_control_law`), on `vservo_servo::Task`: `v = −λ J⁺ e`, `J = L̂` (camera twist) or
//! `J = L̂ c_J` (joint velocities, with the robot Jacobian in the camera frame).

use crate::convert::{OrPy, array1, bad};
use numpy::{PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::sync::Mutex;
use vservo_servo::{
    Feature, Gain, InteractionKind, LawConfig, LawInput, PointFeature, Task as Law,
};

/// An IBVS task on N points.
///
/// Task(desired, interaction="desired", gain=0.5): `desired` an N×3 array of the desired
/// points' normalised coordinates and depth (x, y, Z); `interaction` "desired" (ViSP's
/// default, L(s*)), "current" (L(s)) or "mean".
#[pyclass(module = "vservo._vservo", frozen)]
pub struct Task {
    law: Law,
    ws: Box<Mutex<vservo_servo::Workspace>>,
}

fn points(a: &PyReadonlyArray2<'_, f64>, what: &str) -> PyResult<Vec<Feature>> {
    let m = a.as_array();
    if m.ncols() != 3 || m.nrows() == 0 {
        return Err(bad(
            what,
            format!("expected an N x 3 array of (x, y, Z), got {:?}", a.shape()),
        ));
    }
    m.rows()
        .into_iter()
        .map(|r| {
            PointFeature::try_new(r[0], r[1], r[2])
                .map(Feature::Point)
                .py()
        })
        .collect()
}

#[pymethods]
impl Task {
    #[new]
    #[pyo3(signature = (desired, interaction = "desired", gain = 0.5))]
    fn new(desired: PyReadonlyArray2<'_, f64>, interaction: &str, gain: f64) -> PyResult<Self> {
        let interaction = match interaction {
            "desired" => InteractionKind::Desired,
            "current" => InteractionKind::Current,
            "mean" => InteractionKind::Mean,
            _ => {
                return Err(bad(
                    "interaction",
                    format!("{interaction:?} is not \"desired\", \"current\" or \"mean\""),
                ));
            }
        };
        let cfg = LawConfig {
            interaction,
            gain: Gain::Constant { lambda: gain },
            ..LawConfig::default()
        };
        let law = Law::new(points(&desired, "desired")?, cfg).py()?;
        let ws = law.workspace();
        Ok(Self {
            law,
            ws: Box::new(Mutex::new(ws)),
        })
    }

    /// The law on the current points (N×3, x, y, Z): a dict of "v" (the camera twist, or joint
    /// velocities when `c_j`, the 6×6 robot Jacobian in the camera frame, is given), "e" (s − s*),
    /// "norm_e", "rank", "singular_values" and "lambda".
    #[pyo3(signature = (current, c_j = None))]
    fn compute_control_law<'py>(
        &self,
        py: Python<'py>,
        current: PyReadonlyArray2<'py, f64>,
        c_j: Option<PyReadonlyArray2<'py, f64>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let cur = points(&current, "current")?;
        let j = match &c_j {
            Some(a) => {
                let m = a.as_array();
                if m.shape() != [6, 6] {
                    return Err(bad("c_j", format!("expected 6 x 6, got {:?}", m.shape())));
                }
                Some(vservo_robot::math::Jacobian::from_fn(|i, k| m[[i, k]]))
            }
            None => None,
        };
        let input = LawInput {
            c_j: j.as_ref(),
            ..LawInput::default()
        };
        let mut ws = self
            .ws
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let out = self.law.compute(&cur, &input, &mut ws).py()?;
        let d = PyDict::new(py);
        d.set_item("v", array1(py, out.v.as_slice()))?;
        d.set_item("e", array1(py, ws.error()))?;
        d.set_item("norm_e", out.norm_e)?;
        d.set_item("rank", out.rank)?;
        d.set_item(
            "singular_values",
            array1(py, out.singular_values.as_slice()),
        )?;
        d.set_item("lambda", out.lambda)?;
        Ok(d)
    }

    /// The arm's eye-in-hand command for the current points seen at joints `q` (the law in joint
    /// space with the arm's safety stages: singularity damping, joint-limit avoidance in the
    /// null space, velocity and position limits over the period `dt`): a dict of "q_dot",
    /// "camera_twist", "condition" (κ of c_J), "singularity_scale", "velocity_scale",
    /// "position_scale" and "null_space_dim".
    #[pyo3(signature = (robot, q, current, dt = 0.04))]
    fn arm_command<'py>(
        &self,
        py: Python<'py>,
        robot: PyRef<'py, crate::robot::Robot>,
        q: numpy::PyReadonlyArray1<'py, f64>,
        current: PyReadonlyArray2<'py, f64>,
        dt: f64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let q = crate::convert::joints(&q, "q")?;
        let cur = points(&current, "current")?;
        let arm = vservo_servo::arm::ArmController::new(
            robot.chain.clone(),
            vservo_servo::arm::ArmConfig {
                dt,
                ..Default::default()
            },
        )
        .py()?;
        let mut ws = self
            .ws
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let c = arm
            .command(&q, &self.law, &cur, &LawInput::default(), &mut ws)
            .py()?;
        let d = PyDict::new(py);
        d.set_item("q_dot", array1(py, c.q_dot.as_slice()))?;
        d.set_item("camera_twist", array1(py, c.camera_twist.as_slice()))?;
        d.set_item("condition", c.condition)?;
        d.set_item("singularity_scale", c.singularity_scale)?;
        d.set_item("velocity_scale", c.velocity_scale)?;
        d.set_item("position_scale", c.position_scale)?;
        d.set_item("null_space_dim", c.null_space_dim)?;
        Ok(d)
    }

    /// Rows of the task (2 per point).
    #[getter]
    fn dim(&self) -> usize {
        self.law.dim()
    }
}
