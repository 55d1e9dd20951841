//! The closed loop (`vservo run`) and the benchmark suite (`vservo run --suite`, its shards and
//! their merge) from Python. Reports and traces come back as the Python objects of their JSON
//! (`report.json`, `trace.json`, `suite.json`); `vservo.run` turns the trace into arrays.

use crate::convert::{OrPy, bad, to_py};
use pyo3::prelude::*;
use pyo3::types::PyString;
use std::path::PathBuf;
use vservo_run::suite::{self, Shard, SuiteConfig, SuiteResult};
use vservo_run::{DetectorChoice, PredictorChoice, RunSpec, Scenario};

/// The scenario `name_or_path` with the run's overrides (`latency`: frames, or "auto").
pub(crate) fn scenario(
    name_or_path: &str,
    seconds: Option<f64>,
    latency: Option<&Bound<'_, PyAny>>,
) -> PyResult<Scenario> {
    let mut sc = Scenario::load(name_or_path).py()?;
    if let Some(l) = latency {
        if let Ok(s) = l.cast::<PyString>() {
            if s.to_cow()? != "auto" {
                return Err(bad("latency", "expected a number of frames or \"auto\""));
            }
            sc.clocks.latency_auto = true;
        } else {
            let frames: u32 = l
                .extract()
                .map_err(|_| bad("latency", "expected a number of frames >= 0 or \"auto\""))?;
            sc.clocks.latency_frames = frames;
            sc.clocks.latency_auto = false;
        }
    }
    if let Some(s) = seconds {
        sc.seconds = s;
    }
    // the scenario's own checks, seconds among them (as the CLI)
    sc.validate().py()?;
    Ok(sc)
}

/// One closed-loop run, as `vservo run --no-animation`: returns (report, trace), the objects of
/// the CLI's report.json and trace.json. `progress(t, seconds)` is called after every camera
/// frame with the simulated time (an exception in it stops the calls and is raised after the
/// run). Releases the GIL while the loop runs.
#[pyfunction]
#[pyo3(signature = (scenario = "static", detector = "oracle", predictor = "none", seed = 0,
    seconds = None, latency = None, models = None, progress = None))]
#[allow(clippy::too_many_arguments)]
pub fn run<'py>(
    py: Python<'py>,
    scenario: &str,
    detector: &str,
    predictor: &str,
    seed: u64,
    seconds: Option<f64>,
    latency: Option<&Bound<'py, PyAny>>,
    models: Option<PathBuf>,
    progress: Option<Py<PyAny>>,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let sc = self::scenario(scenario, seconds, latency)?;
    let spec = RunSpec {
        predictor: PredictorChoice::parse(predictor, models.as_deref()).py()?,
        detector: DetectorChoice::parse(detector, models.as_deref()).py()?,
        scenario: sc,
        seed,
        animate: false,
    };
    let mut raised: Option<PyErr> = None;
    let out = py.detach(|| {
        let mut cb = |t: f64, total: f64| {
            if let (Some(f), None) = (&progress, &raised) {
                Python::attach(|py| {
                    if let Err(e) = f.call1(py, (t, total)) {
                        raised = Some(e);
                    }
                });
            }
        };
        vservo_run::run(&spec, None, &mut cb)
    });
    if let Some(e) = raised {
        return Err(e);
    }
    let out = out.py()?;
    Ok((to_py(py, &out.report)?, to_py(py, &out.trace)?))
}

/// The scenario `name_or_path` (a preset: static, moving, moving-fast; or a TOML file) as TOML,
/// as `vservo run --print-scenario` prints it: a file to start from.
#[pyfunction]
pub fn scenario_toml(name_or_path: &str) -> PyResult<String> {
    Scenario::load(name_or_path).py()?.to_toml().py()
}

/// The standard suite's configuration (`vservo run --suite`) as a dict to edit.
#[pyfunction]
#[pyo3(signature = (models = None))]
pub fn suite_config(py: Python<'_>, models: Option<PathBuf>) -> PyResult<Bound<'_, PyAny>> {
    to_py(py, &SuiteConfig::standard(models.as_deref()))
}

fn from_py<T: serde::de::DeserializeOwned>(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<T> {
    let text: String = obj
        .py()
        .import("json")?
        .call_method1("dumps", (obj,))?
        .extract()?;
    serde_json::from_str(&text).map_err(|e| bad(what, e))
}

/// Runs slice `k` of `n` (1-based) of the suite `config` (a dict of [`suite_config`]'s form),
/// as `vservo run --suite --shard k/n`; returns the slice's result (suite.json's object).
/// Releases the GIL.
#[pyfunction]
#[pyo3(signature = (config, k = 1, n = 1))]
pub fn suite_shard<'py>(
    py: Python<'py>,
    config: &Bound<'py, PyAny>,
    k: usize,
    n: usize,
) -> PyResult<Bound<'py, PyAny>> {
    let cfg: SuiteConfig = from_py(config, "suite config")?;
    let shard = Shard::parse(&format!("{k}/{n}")).py()?;
    let res = py
        .detach(|| suite::run_suite(&cfg, Some(shard), &|_, _| {}))
        .py()?;
    to_py(py, &res)
}

/// Merges shard results into one (as `vservo run --merge`).
#[pyfunction]
pub fn suite_merge<'py>(
    py: Python<'py>,
    parts: Vec<Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyAny>> {
    let parts: Vec<SuiteResult> = parts
        .iter()
        .map(|p| from_py(p, "suite result"))
        .collect::<PyResult<_>>()?;
    to_py(py, &suite::merge(parts).py()?)
}

/// Writes a suite result as the CLI does: `dir/suite.json` and `dir/suite.md` (atomically).
/// Returns the table's markdown.
#[pyfunction]
pub fn suite_write(result: &Bound<'_, PyAny>, dir: PathBuf) -> PyResult<String> {
    let res: SuiteResult = from_py(result, "suite result")?;
    suite::write_result(&res, &dir).py()?;
    Ok(suite::markdown(&res))
}
