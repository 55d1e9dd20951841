//! Between Python and the crates: arrays checked for shape and finiteness, errors as Python
//! exceptions, JSON values as Python objects.

use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use vservo_robot::math::{JointVec, Pose};

/// A library error as a Python exception: `OSError` when an I/O error is among its causes,
/// `ValueError` otherwise; the message is the CLI's (the error and its causes).
pub fn err(e: &(dyn std::error::Error + 'static)) -> PyErr {
    let mut msg = e.to_string();
    let mut io = false;
    let mut cause = e.source();
    while let Some(c) = cause {
        io |= c.is::<std::io::Error>();
        let s = c.to_string();
        if !msg.contains(&s) {
            msg.push_str(": ");
            msg.push_str(&s);
        }
        cause = c.source();
    }
    io |= e.is::<std::io::Error>();
    if io {
        PyOSError::new_err(msg)
    } else {
        PyValueError::new_err(msg)
    }
}

/// `Result<T, E>` into `PyResult<T>` through [`err`].
pub trait OrPy<T> {
    /// The Python exception of the error.
    fn py(self) -> PyResult<T>;
}

impl<T, E: std::error::Error + 'static> OrPy<T> for Result<T, E> {
    fn py(self) -> PyResult<T> {
        self.map_err(|e| err(&e))
    }
}

/// A `ValueError` naming `what`.
pub fn bad(what: &str, why: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(format!("{what}: {why}"))
}

/// `n` finite numbers from a 1-D array (any stride).
pub fn vector(a: &PyReadonlyArray1<'_, f64>, n: usize, what: &str) -> PyResult<Vec<f64>> {
    let v = a.as_array();
    if v.len() != n {
        return Err(bad(what, format!("expected {n} values, got {}", v.len())));
    }
    let out: Vec<f64> = v.iter().copied().collect();
    if let Some(i) = out.iter().position(|x| !x.is_finite()) {
        return Err(bad(what, format!("element {i} is {}", out[i])));
    }
    Ok(out)
}

/// Six joint angles (rad).
pub fn joints(a: &PyReadonlyArray1<'_, f64>, what: &str) -> PyResult<JointVec> {
    Ok(JointVec::from_column_slice(&vector(a, 6, what)?))
}

/// A 4×4 homogeneous pose: finite, last row `0 0 0 1`, rotation orthonormal with det +1
/// (within 1e-6).
pub fn pose(a: &PyReadonlyArray2<'_, f64>, what: &str) -> PyResult<Pose> {
    let m = a.as_array();
    if m.shape() != [4, 4] {
        return Err(bad(
            what,
            format!("expected a 4x4 array, got {:?}", m.shape()),
        ));
    }
    if m.iter().any(|x| !x.is_finite()) {
        return Err(bad(what, "not finite"));
    }
    let last = [m[[3, 0]], m[[3, 1]], m[[3, 2]], m[[3, 3]]];
    if last != [0.0, 0.0, 0.0, 1.0] {
        return Err(bad(what, format!("last row {last:?} is not [0, 0, 0, 1]")));
    }
    let r = nalgebra::Matrix3::<f64>::from_fn(|i, j| m[[i, j]]);
    let off = (r.transpose() * r - nalgebra::Matrix3::<f64>::identity()).amax();
    if off > 1e-6 || (r.determinant() - 1.0).abs() > 1e-6 {
        return Err(bad(
            what,
            "the 3x3 block is not a rotation (orthonormal, det +1)",
        ));
    }
    let rot = nalgebra_rotation(&r);
    Ok(Pose::from_parts(
        nalgebra::Translation3::new(m[[0, 3]], m[[1, 3]], m[[2, 3]]),
        rot,
    ))
}

fn nalgebra_rotation(r: &nalgebra::Matrix3<f64>) -> nalgebra::UnitQuaternion<f64> {
    nalgebra::UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(*r))
}

/// A pose as a 4×4 array (the CLI's rows, bit for bit).
pub fn pose_array<'py>(py: Python<'py>, p: &Pose) -> Bound<'py, PyArray2<f64>> {
    let rows = vservo_robot::math::pose_rows(p);
    numpy::ndarray::Array2::from_shape_fn((4, 4), |(i, j)| rows[i][j]).into_pyarray(py)
}

/// A 6×6 matrix as an array.
pub fn matrix6<'py>(
    py: Python<'py>,
    m: &vservo_robot::math::Jacobian,
) -> Bound<'py, PyArray2<f64>> {
    numpy::ndarray::Array2::from_shape_fn((6, 6), |(i, j)| m[(i, j)]).into_pyarray(py)
}

/// A vector as a 1-D array.
pub fn array1<'py>(py: Python<'py>, v: &[f64]) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_slice(py, v)
}

/// A JSON value as the Python object `json.loads` would give.
pub fn json<'py>(py: Python<'py>, v: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    use serde_json::Value;
    Ok(match v {
        Value::Null => py.None().into_bound(py),
        Value::Bool(b) => b.into_pyobject(py)?.to_owned().into_any(),
        Value::Number(n) => match (n.as_i64(), n.as_u64()) {
            (Some(i), _) => i.into_pyobject(py)?.into_any(),
            (None, Some(u)) => u.into_pyobject(py)?.into_any(),
            _ => n.as_f64().unwrap_or(f64::NAN).into_pyobject(py)?.into_any(),
        },
        Value::String(s) => s.into_pyobject(py)?.into_any(),
        Value::Array(a) => {
            let l = PyList::empty(py);
            for x in a {
                l.append(json(py, x)?)?;
            }
            l.into_any()
        }
        Value::Object(o) => {
            let d = PyDict::new(py);
            for (k, x) in o {
                d.set_item(k, json(py, x)?)?;
            }
            d.into_any()
        }
    })
}

/// Any serialisable value as a Python object (through its JSON form).
pub fn to_py<'py, T: serde::Serialize>(py: Python<'py>, v: &T) -> PyResult<Bound<'py, PyAny>> {
    let j = serde_json::to_value(v).map_err(|e| bad("serialisation", e))?;
    json(py, &j)
}
