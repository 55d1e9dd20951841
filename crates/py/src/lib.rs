//! # vservo-py
//!
//! The native half of the `vservo` Python package (`vservo._vservo`; the Python half is
//! `python/vservo`): thin PyO3 wrappers over the library crates, no second implementation.
//!
//! Conventions, as the CLI's: SI units and radians; poses are 4×4 homogeneous `float64`
//! arrays (`a_m_b`: frame `b` in frame `a`); joints and twists `float64` vectors; images `uint8`
//! `H×W×3` (RGB, row-major), depth `float32` `H×W` (m, `inf` where nothing is hit). Arrays are
//! read without a copy when they are C-contiguous and of the right dtype; anything else is a
//! `TypeError` or a `ValueError` naming the argument, never a crash. Library errors become
//! `OSError` when a file could not be read or written and `ValueError` otherwise, with the
//! CLI's message. Calls that take longer than a few milliseconds (a run, a detection, the suite)
//! release the GIL.
//!
//! Why PyO3 + numpy by hand and not a binding generator: the API is small and its arrays must
//! be numpy's own (zero-copy, dtype-checked), which is what the `numpy` crate does.

mod convert;
mod detect;
mod env;
mod plan;
mod robot;
mod run;
mod servo;
mod sim;

use pyo3::prelude::*;

/// vservo's native module (see the `vservo` package for the documented API).
#[pymodule]
fn _vservo(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<robot::Robot>()?;
    m.add_class::<sim::World>()?;
    m.add_class::<detect::Detector>()?;
    m.add_class::<env::ServoEnv>()?;
    m.add_class::<plan::Predictor>()?;
    m.add_class::<servo::Task>()?;
    m.add_function(wrap_pyfunction!(plan::plan_dataset, m)?)?;
    m.add_function(wrap_pyfunction!(plan::plan_trajectory, m)?)?;
    m.add_function(wrap_pyfunction!(detect::evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(sim::voc_dataset, m)?)?;
    m.add_function(wrap_pyfunction!(run::run, m)?)?;
    m.add_function(wrap_pyfunction!(run::scenario_toml, m)?)?;
    m.add_function(wrap_pyfunction!(run::suite_config, m)?)?;
    m.add_function(wrap_pyfunction!(run::suite_shard, m)?)?;
    m.add_function(wrap_pyfunction!(run::suite_merge, m)?)?;
    m.add_function(wrap_pyfunction!(run::suite_write, m)?)?;
    Ok(())
}
