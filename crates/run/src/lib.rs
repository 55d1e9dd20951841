//! # vservo-run
//!
//! The whole system of Hao et al. (Electronics 2024, 13, 3487, Fig. 13) as one loop: the
//! eye-in-hand camera's rendered image goes to a [`detector`]; the target's box becomes image
//! features; the IBVS law turns the feature error into a camera twist and, through the arm's
//! Jacobian, into joint velocities; a [`predictor`] fed the measured history of the target lets
//! the arm compensate the detection latency and move ahead of a moving target. The world is the
//! embedded simulator (`vservo-sim`), the law is `vservo-servo`, target motion comes from the
//! planner ([`target`]); neither `sim` nor `servo` knows the other: [`closed_loop`] joins them.
//!
//! - [`scenario`]: the TOML scenario (presets `static`, `moving`, `moving-fast`);
//! - [`box_servo`]: the law's half of the loop, measured boxes in, joint velocities out (also
//!   what `vservo-ros` runs against a robot over ROS 2);
//! - [`closed_loop`]: clocks, phases, latency, faults ([`closed_loop::run`]);
//! - [`spec`]: what one run is ([`RunSpec`]: scenario, detector, predictor, seed);
//! - [`record`]: the one per-step record of every run, the loop's phases and its trace;
//! - [`timing`]: wall time per stage;
//! - [`report`]: `report.json`; [`figures`]: the PNG plots and the animation;
//! - [`suite`]: the benchmark matrix, sharded and merged;
//! - [`experiments`]: the geometric experiments (ViSP's four-point replay, the arm campaign);
//! - [`env`]: the servo task one step at a time, for learning (Python's `vservo.gym`);
//! - [`detector_data`]: the simulator as the detector's endless training stream.
//!
//! One run (the README's example; a doc test):
//!
//! ```
//! # fn main() -> Result<(), vservo_run::Error> {
//! use vservo_run::{DetectorChoice, PredictorChoice, RunSpec, Scenario};
//!
//! let mut scenario = Scenario::load("moving")?; // a preset or a TOML file
//! scenario.clocks.latency_frames = 2;
//! # scenario.seconds = 2.0;
//! let spec = RunSpec {
//!     scenario,
//!     seed: 0,
//!     detector: DetectorChoice::Oracle, // or DetectorChoice::parse("small-detr", None)?
//!     predictor: PredictorChoice::parse("kalman", None)?,
//!     animate: false,
//! };
//! let out = vservo_run::run(&spec, None, &mut |_t, _seconds| {})?;
//! println!("{}", out.report.summary());
//! # Ok(())
//! # }
//! ```
//!
//! Conventions: SI units, world frame = robot base frame, poses `a_m_b`, pixels in continuous
//! coordinates (pixel `(i, j)` spans `[i, i+1) × [j, j+1)`).

pub mod box_servo;
pub mod closed_loop;
pub mod detector;
pub mod detector_data;
pub mod env;
pub mod error;
pub mod experiments;
pub mod figures;
pub mod observer;
pub mod predictor;
pub mod record;
pub mod report;
pub mod scenario;
pub mod spec;
pub mod suite;
pub mod target;
pub mod timing;

pub use box_servo::{BoxServo, DesiredView, Measurement, ServoStep};
pub use closed_loop::{DetectorChoice, RunOutput, RunSpec, run, run_observed};
pub use detector::{Detection, Detector, Observation, OracleDetector};
pub use error::{Error, Result};
pub use figures::{run_to_folder, run_to_folder_observed};
pub use observer::{ControlView, FrameView, NoObserver, Observer};
pub use predictor::{FittedBaselines, Predictor, PredictorChoice};
pub use record::StepRecord;
pub use report::{EventKind, Report};
pub use scenario::Scenario;

/// The short name of a model folder in reports: its last component (the whole path when it has
/// none).
pub(crate) fn folder_label(dir: &std::path::Path) -> String {
    dir.file_name().map_or_else(
        || dir.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}
