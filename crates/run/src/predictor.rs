//! The prediction stage: the measured history of the target's position in the base frame in,
//! its next positions out.
//!
//! [`Predictor`] sees `W` positions sampled every `Δt` (the predictor's own period, 0.05 s for
//! every predictor of `crates/learn`), the last one the latest measurement, and returns the `H`
//! positions at `Δt, 2Δt, …, HΔt` after it. The loop resamples its measurements (camera frames at
//! 30 Hz, delayed by the detection latency) onto that grid by linear interpolation
//! ([`MotionEstimate::from_history`]) and reads the prediction back as a position and velocity at
//! any time ahead, which feed the latency compensation and the feed-forward term of the law.
//!
//! Units: the predictors of `crates/learn` were fitted on flange trajectories of the planner at
//! full scale and speed. A scenario's target moves along such a trajectory scaled by `s` in space
//! and slowed by `k` in time; the loop therefore feeds them the history in *model units*, sampled
//! every `kΔt` and divided by `s`, and scales the prediction back (`PredictorUnits`). That is the
//! same as fitting every predictor on the scaled data set, and it is what a user deploying a model
//! trained on a different motion scale would do.
//!
//! The choices ([`PredictorChoice`]): `none` (the classic law on the delayed measurement, no
//! compensation), `hold` (the target is assumed still: the delayed measurement is moved into the
//! current camera pose, which compensates the camera's own motion during the latency, and no
//! feed-forward), `const-vel`, `const-acc`, `kalman` (constant-acceleration Kalman, `(q, r)` tuned
//! on training trajectories), `ridge` (one linear map of the window), and any trained model folder
//! of `crates/learn` (`bilstm-kan` names the committed `models/bilstm-kan`).

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use vservo_learn::baselines::Baseline;
use vservo_learn::data::WindowSet;

/// A position predictor (module doc).
pub trait Predictor: Send {
    /// Its name, for reports.
    fn name(&self) -> String;
    /// History length `W` (samples).
    fn window(&self) -> usize;
    /// Prediction horizon `H` (samples).
    fn horizon(&self) -> usize;
    /// Sample period `Δt` (s).
    fn period(&self) -> f64;
    /// The `H` next positions (m) after `history` (`W` positions, m, oldest first).
    fn predict(&mut self, history: &[[f64; 3]]) -> Result<Vec<[f64; 3]>>;
}

/// Which predictor a run uses.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PredictorChoice {
    /// No prediction: the law acts on the delayed measurement.
    None,
    /// Zero target motion, with the camera's own motion compensated.
    Hold,
    /// Constant velocity.
    ConstVel,
    /// Constant acceleration.
    ConstAcc,
    /// Constant-acceleration Kalman filter.
    Kalman,
    /// Ridge regression on the window.
    Ridge,
    /// A trained model folder of `crates/learn`.
    Model(PathBuf),
}

impl PredictorChoice {
    /// Parses `none|hold|const-vel|const-acc|kalman|ridge|bilstm-kan|DIR`: a model folder, or
    /// the name of a committed model (`bilstm-kan`, `transformer-mlp+ridge`) found by
    /// `vservo_models::find` (`models`, then `VSERVO_MODELS`, then the copy embedded in the
    /// binary).
    pub fn parse(s: &str, models: Option<&Path>) -> Result<Self> {
        Ok(match s {
            "none" => Self::None,
            "hold" => Self::Hold,
            "const-vel" | "cv" => Self::ConstVel,
            "const-acc" | "ca" => Self::ConstAcc,
            "kalman" | "kalman-ca" => Self::Kalman,
            "ridge" => Self::Ridge,
            other => {
                let path = PathBuf::from(other);
                if path.is_dir() {
                    return Ok(Self::Model(path));
                }
                let found = vservo_models::find(other, models).map_err(|e| Error::Predictor {
                    name: other.into(),
                    message: e.to_string(),
                })?;
                match found {
                    Some(dir) => Self::Model(dir),
                    None => {
                        return Err(Error::Predictor {
                            name: other.into(),
                            message: format!(
                                "not a predictor name (none, hold, const-vel, const-acc, kalman, ridge), a model folder, nor a committed model ({}) in {}${} or the binary",
                                vservo_models::embedded_names().join(", "),
                                models.map_or(String::new(), |m| format!("{}, ", m.display())),
                                vservo_models::ENV,
                            ),
                        });
                    }
                }
            }
        })
    }

    /// The short name used in reports and tables.
    #[must_use]
    pub fn label(&self) -> String {
        match self {
            Self::None => "none".into(),
            Self::Hold => "hold".into(),
            Self::ConstVel => "const-vel".into(),
            Self::ConstAcc => "const-acc".into(),
            Self::Kalman => "kalman".into(),
            Self::Ridge => "ridge".into(),
            Self::Model(p) => crate::folder_label(p),
        }
    }

    /// Whether the loop compensates the latency at all (every choice but `none`).
    #[must_use]
    pub fn compensates(&self) -> bool {
        !matches!(self, Self::None)
    }

    /// The predictor of this choice: `None` for `none` and `hold` (no motion is predicted), a
    /// loaded model for a folder, a classical one from `baselines` (fitted here when `None`).
    pub fn build(&self, baselines: Option<&FittedBaselines>) -> Result<Option<Box<dyn Predictor>>> {
        Ok(match self {
            Self::None | Self::Hold => None,
            Self::Model(dir) => Some(Box::new(ModelPredictor::load(dir)?)),
            other => match baselines {
                Some(b) => b.predictor(other)?,
                None => FittedBaselines::fit(60, 10, 10)?.predictor(other)?,
            },
        })
    }
}

/// A classical predictor of `crates/learn` on a fixed window.
#[derive(Debug, Clone)]
pub struct BaselinePredictor {
    baseline: Baseline,
    window: usize,
    horizon: usize,
    period: f64,
}

impl BaselinePredictor {
    /// `baseline` on windows of `window` samples every `period` s, predicting `horizon` steps.
    #[must_use]
    pub fn new(baseline: Baseline, window: usize, horizon: usize, period: f64) -> Self {
        Self {
            baseline,
            window,
            horizon,
            period,
        }
    }
}

impl Predictor for BaselinePredictor {
    fn name(&self) -> String {
        self.baseline.name().into()
    }
    fn window(&self) -> usize {
        self.window
    }
    fn horizon(&self) -> usize {
        self.horizon
    }
    fn period(&self) -> f64 {
        self.period
    }
    fn predict(&mut self, history: &[[f64; 3]]) -> Result<Vec<[f64; 3]>> {
        check_history(history, self.window, &self.name())?;
        Ok(self.baseline.predict(history, self.horizon, self.period))
    }
}

fn check_history(history: &[[f64; 3]], window: usize, name: &str) -> Result<()> {
    if history.len() != window {
        return Err(Error::Predictor {
            name: name.into(),
            message: format!("history of {} samples, expected {window}", history.len()),
        });
    }
    if history.iter().flatten().any(|v| !v.is_finite()) {
        return Err(Error::Predictor {
            name: name.into(),
            message: "non-finite position in the history".into(),
        });
    }
    Ok(())
}

/// A trained network of `crates/learn`.
pub struct ModelPredictor {
    name: String,
    model: vservo_learn::train::TrainedModel,
}

impl std::fmt::Debug for ModelPredictor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ModelPredictor")
            .field("name", &self.name)
            .finish_non_exhaustive()
    }
}

impl ModelPredictor {
    /// Loads a model folder written by `vservo learn train`.
    pub fn load(dir: &Path) -> Result<Self> {
        let device = vservo_learn::default_device();
        let name = crate::folder_label(dir);
        let model =
            vservo_learn::train::load_model(dir, &device).map_err(|e| Error::Predictor {
                name: dir.display().to_string(),
                message: e.to_string(),
            })?;
        Ok(Self { name, model })
    }
}

impl Predictor for ModelPredictor {
    fn name(&self) -> String {
        self.name.clone()
    }
    fn window(&self) -> usize {
        self.model.window()
    }
    fn horizon(&self) -> usize {
        self.model.horizon()
    }
    fn period(&self) -> f64 {
        self.model.dt
    }
    fn predict(&mut self, history: &[[f64; 3]]) -> Result<Vec<[f64; 3]>> {
        let (w, h) = (self.window(), self.horizon());
        check_history(history, w, &self.name)?;
        let out = self.model.predict(history)?;
        if out.len() != h {
            return Err(Error::Predictor {
                name: self.name.clone(),
                message: format!("the model predicted {} steps, expected {h}", out.len()),
            });
        }
        if out.iter().flatten().any(|v| !v.is_finite()) {
            return Err(Error::Predictor {
                name: self.name.clone(),
                message: "the model predicted a non-finite position".into(),
            });
        }
        Ok(out)
    }
}

/// The classical predictors fitted once on planner trajectories, shared by every run of a
/// process (fitting takes a second; a suite runs hundreds of loops).
#[derive(Debug, Clone)]
pub struct FittedBaselines {
    /// Window `W` (samples).
    pub window: usize,
    /// Horizon `H` (samples).
    pub horizon: usize,
    /// Period `Δt` (s).
    pub period: f64,
    /// Hold, const-vel, const-acc, Kalman, ridge (learn's order).
    pub baselines: Vec<Baseline>,
    /// Trajectories they were fitted on (seeds `FIT_SEED0…`).
    pub trajectories: usize,
}

/// First planner seed of the fitting trajectories, far from any scenario's target seed.
pub const FIT_SEED0: u64 = 1_000_000;

impl FittedBaselines {
    /// Fits Kalman `(q, r)` and ridge on `n` random 3-5-3 flange trajectories of the planner
    /// (seeds `FIT_SEED0 + i`, 80 % train, 20 % validation), windows of `window`, horizon `horizon`,
    /// at the data set's 0.05 s.
    pub fn fit(n: usize, window: usize, horizon: usize) -> Result<Self> {
        if n < 5 || window < 3 || horizon == 0 {
            return Err(crate::error::invalid(
                "baseline fit",
                format!("need ≥ 5 trajectories, W ≥ 3, H ≥ 1 (got {n}, {window}, {horizon})"),
            ));
        }
        let period = 0.05;
        let tracks: Vec<Vec<[f64; 3]>> = {
            use rayon::prelude::*;
            (0..n as u64)
                .into_par_iter()
                .map(|i| crate::target::planner_track(FIT_SEED0 + i, period))
                .collect::<Result<Vec<_>>>()?
        };
        let build = |range: std::ops::Range<usize>| {
            let mut ws = WindowSet {
                window,
                horizon,
                ..WindowSet::default()
            };
            for ti in range {
                let p = &tracks[ti];
                let mut t = window - 1;
                while t + horizon < p.len() {
                    ws.hist.extend_from_slice(&p[t + 1 - window..=t]);
                    ws.future.extend_from_slice(&p[t + 1..=t + horizon]);
                    ws.near_via.extend(std::iter::repeat_n(false, horizon));
                    ws.traj.push(ti);
                    ws.step.push(t);
                    t += 2;
                }
            }
            ws
        };
        let n_train = (n * 4).div_ceil(5).min(n - 1);
        let (train, val) = (build(0..n_train), build(n_train..n));
        let baselines = vservo_learn::baselines::fit_baselines(&train, &val, period)?;
        Ok(Self {
            window,
            horizon,
            period,
            baselines,
            trajectories: n,
        })
    }

    fn get(&self, name: &str) -> Result<Baseline> {
        self.baselines
            .iter()
            .find(|b| b.name() == name)
            .cloned()
            .ok_or_else(|| Error::Predictor {
                name: name.into(),
                message: "not among the fitted baselines".into(),
            })
    }

    /// The predictor of `choice`; `None` for [`PredictorChoice::None`] and `Hold` (the loop handles
    /// both without a model). Loads model folders.
    pub fn predictor(&self, choice: &PredictorChoice) -> Result<Option<Box<dyn Predictor>>> {
        let b = |name: &str| -> Result<Option<Box<dyn Predictor>>> {
            Ok(Some(Box::new(BaselinePredictor::new(
                self.get(name)?,
                self.window,
                self.horizon,
                self.period,
            ))))
        };
        match choice {
            PredictorChoice::None | PredictorChoice::Hold => Ok(None),
            PredictorChoice::ConstVel => b("const-vel"),
            PredictorChoice::ConstAcc => b("const-acc"),
            PredictorChoice::Kalman => b("kalman-ca"),
            PredictorChoice::Ridge => b("ridge"),
            PredictorChoice::Model(dir) => Ok(Some(Box::new(ModelPredictor::load(dir)?))),
        }
    }
}

/// Scale between the world and a predictor's units (module doc).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PredictorUnits {
    /// Spatial scale `s` of the target motion relative to the training data, `> 0`. Default 1.
    pub motion_scale: f64,
    /// Time scale `k` (> 1: the target moves slower than the training data), `> 0`. Default 1.
    pub time_scale: f64,
}

impl Default for PredictorUnits {
    fn default() -> Self {
        Self {
            motion_scale: 1.0,
            time_scale: 1.0,
        }
    }
}

/// A predicted motion, read at any time after the latest measurement.
#[derive(Debug, Clone, PartialEq)]
pub struct MotionEstimate {
    /// Time of the latest measurement (s).
    pub t0: f64,
    /// Positions (m, world) at `t0 + j·step`, `j = 0…H` (`j = 0` the measurement).
    pub positions: Vec<[f64; 3]>,
    /// Step between positions (s, world time).
    pub step: f64,
}

impl MotionEstimate {
    /// Resamples `history` (`(capture time s, position m)`, increasing times) onto the predictor's
    /// grid ending at the latest sample, and predicts. `None` when the history is too short.
    pub fn from_history(
        predictor: &mut dyn Predictor,
        history: &[(f64, [f64; 3])],
        units: PredictorUnits,
    ) -> Result<Option<Self>> {
        let (w, step) = (predictor.window(), predictor.period() * units.time_scale);
        let Some(&(t0, p0)) = history.last() else {
            return Ok(None);
        };
        let span = (w - 1) as f64 * step;
        if history[0].0 > t0 - span + 1e-9 {
            return Ok(None);
        }
        let s = units.motion_scale;
        let mut window = Vec::with_capacity(w);
        for j in (0..w).rev() {
            let p = interpolate(history, t0 - j as f64 * step);
            window.push([0, 1, 2].map(|i| (p[i] - p0[i]) / s));
        }
        let future = predictor.predict(&window)?;
        let mut positions = vec![p0];
        positions.extend(future.iter().map(|f| [0, 1, 2].map(|i| p0[i] + f[i] * s)));
        Ok(Some(Self {
            t0,
            positions,
            step,
        }))
    }

    /// The predicted position (m) at time `t ≥ t0` (linear between samples, linear extrapolation
    /// past the horizon).
    #[must_use]
    pub fn position(&self, t: f64) -> [f64; 3] {
        let x = ((t - self.t0) / self.step).max(0.0);
        let n = self.positions.len() - 1;
        let k = (x.floor() as usize).min(n.saturating_sub(1));
        let f = x - k as f64;
        let (a, b) = (self.positions[k], self.positions[(k + 1).min(n)]);
        [0, 1, 2].map(|i| a[i] + (b[i] - a[i]) * f)
    }

    /// The predicted velocity (m/s) at time `t`, by a central difference of half a step.
    #[must_use]
    pub fn velocity(&self, t: f64) -> [f64; 3] {
        let h = self.step / 2.0;
        let t = t.max(self.t0 + h);
        let (a, b) = (self.position(t - h), self.position(t + h));
        [0, 1, 2].map(|i| (b[i] - a[i]) / (2.0 * h))
    }
}

/// Linear interpolation of a time-stamped track at `t` (clamped to its ends).
#[must_use]
pub fn interpolate(track: &[(f64, [f64; 3])], t: f64) -> [f64; 3] {
    let k = track.partition_point(|(ti, _)| *ti <= t);
    if k == 0 {
        return track[0].1;
    }
    if k >= track.len() {
        return track[track.len() - 1].1;
    }
    let ((ta, a), (tb, b)) = (track[k - 1], track[k]);
    let f = if tb > ta { (t - ta) / (tb - ta) } else { 0.0 };
    [0, 1, 2].map(|i| a[i] + (b[i] - a[i]) * f)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn the_committed_model_loads_and_predicts_a_smooth_motion() {
        let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models");
        let choice = PredictorChoice::parse("bilstm-kan", Some(&models)).unwrap();
        let PredictorChoice::Model(dir) = choice else {
            panic!("bilstm-kan is a model folder")
        };
        let mut p = ModelPredictor::load(&dir).unwrap();
        // A straight line at 0.2 m/s, as offsets from the latest sample (model units).
        let w = p.window();
        let dt = p.period();
        let hist: Vec<[f64; 3]> = (0..w)
            .map(|k| {
                let back = (w - 1 - k) as f64 * dt;
                [-0.2 * back, 0.0, 0.0]
            })
            .collect();
        let f = p.predict(&hist).unwrap();
        assert_eq!(f.len(), p.horizon());
        // It continues the line: step k ahead is 0.2 (k + 1) dt along x (0.1 m at the 0.5 s
        // horizon) and nothing across it. Measured: within 0.6 mm along x and 1.6 mm across
        // (the bounds leave 2-3× that); a model that stops (hold) misses by up to 0.1 m, one
        // that turns or drifts across shows in y or z.
        for (k, p) in f.iter().enumerate() {
            let want = 0.2 * (k + 1) as f64 * dt;
            assert!(
                (p[0] - want).abs() < 2e-3,
                "step {k}: x {} vs {want}: {f:?}",
                p[0]
            );
            assert!(p[1].abs() < 3e-3 && p[2].abs() < 3e-3, "step {k}: {p:?}");
        }
        assert!((f[f.len() - 1][0] - 0.1).abs() < 2e-3, "{f:?}");
    }

    #[test]
    fn const_vel_estimate_extrapolates_a_straight_line_exactly() {
        let mut p = BaselinePredictor::new(Baseline::ConstVel, 10, 10, 0.05);
        // 30 Hz samples of p(t) = (0.1 t, −0.2 t, 1), in world units scaled by 0.5 and slowed 2×.
        let hist: Vec<(f64, [f64; 3])> = (0..40)
            .map(|k| {
                let t = k as f64 / 30.0;
                (t, [0.1 * t, -0.2 * t, 1.0])
            })
            .collect();
        let units = PredictorUnits {
            motion_scale: 0.5,
            time_scale: 2.0,
        };
        let m = MotionEstimate::from_history(&mut p, &hist, units)
            .unwrap()
            .unwrap();
        let t = 39.0 / 30.0 + 0.37;
        let q = m.position(t);
        assert!((q[0] - 0.1 * t).abs() < 1e-12 && (q[1] + 0.2 * t).abs() < 1e-12);
        let v = m.velocity(t);
        assert!((v[0] - 0.1).abs() < 1e-9 && (v[1] + 0.2).abs() < 1e-9 && v[2].abs() < 1e-12);
    }

    #[test]
    fn short_history_gives_no_estimate_and_bad_history_an_error() {
        let mut p = BaselinePredictor::new(Baseline::Hold, 10, 10, 0.05);
        let hist = vec![(0.0, [0.0; 3]), (0.1, [0.0; 3])];
        assert!(
            MotionEstimate::from_history(&mut p, &hist, PredictorUnits::default())
                .unwrap()
                .is_none()
        );
        assert!(p.predict(&[[f64::NAN; 3]; 10]).is_err());
        assert!(p.predict(&[[0.0; 3]; 3]).is_err());
    }

    #[test]
    fn unknown_predictor_names_are_refused_clearly() {
        let e = PredictorChoice::parse("no-such-model", Some(Path::new("models")))
            .unwrap_err()
            .to_string();
        assert!(e.contains("no-such-model") && e.contains("ridge"), "{e}");
        assert_eq!(
            PredictorChoice::parse("kalman", None).unwrap(),
            PredictorChoice::Kalman
        );
    }
}
