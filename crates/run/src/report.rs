//! The report of a run (`report.json`): convergence, pixel errors over the tracking phase,
//! faults, prediction error, per-stage times and the real-time factor.
//!
//! Pixel errors are the RMS over the four corners of the distance between the ground-truth box
//! of the target and the desired box (px, see [`crate::closed_loop`]). `rms_error_px`,
//! `p95_error_px` and `max_error_px` are over the camera frames of the tracking phase (from the
//! servo phase's convergence to the end; for a static target the time it holds still);
//! `final_error_px` is the last frame's. `prediction_rmse_mm` compares the predicted target
//! position with the true one, shifted by the mean offset between the measured point (the box
//! centre on the object's surface) and the object's frame over the tracking phase.
//! Wall-clock fields (`wall_s`, `real_time_factor`, `stage_ms`) are the only ones that differ
//! between two runs of the same seed.

use crate::box_servo::DesiredView;
pub use crate::record::Phase;
use crate::record::Trace;
use crate::spec::RunSpec;
pub use crate::timing::{Stage, StageTimes};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Something that happened during a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Event {
    /// Time (s).
    pub t: f64,
    /// What it is about.
    pub kind: EventKind,
    /// Details.
    pub detail: String,
}

impl Event {
    /// An event.
    #[must_use]
    pub fn new(t: f64, kind: EventKind, detail: &str) -> Self {
        Self {
            t,
            kind,
            detail: detail.into(),
        }
    }
}

/// What an [`Event`] is about; serialised (and displayed) as its kebab-case name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EventKind {
    /// A phase began (the detail names it).
    Phase,
    /// No detection for `lost_search_frames` frames: the side camera searches.
    Lost,
    /// No detection for `lost_hold_frames` frames: the arm holds still.
    Hold,
    /// The side camera does not see the target.
    Search,
    /// No depth inside the box: the last depth is reused.
    DepthHole,
    /// The law refused a step: the arm holds.
    Law,
    /// A degenerate box: the arm holds.
    Features,
    /// The integrator refused a step at a joint limit: the arm stops.
    JointLimit,
    /// A look-at pose out of reach.
    Unreachable,
    /// The predictor failed: the step goes on without it.
    Predictor,
    /// The servo phase did not converge within `servo_timeout`.
    Timeout,
    /// The desired view's box could not be taught as asked (`detection.teach`).
    Teach,
    /// The approach turned to the hand camera's fix of the target.
    Reaim,
}

impl EventKind {
    /// Every kind.
    pub const ALL: [Self; 13] = [
        Self::Phase,
        Self::Lost,
        Self::Hold,
        Self::Search,
        Self::DepthHole,
        Self::Law,
        Self::Features,
        Self::JointLimit,
        Self::Unreachable,
        Self::Predictor,
        Self::Timeout,
        Self::Teach,
        Self::Reaim,
    ];

    /// The kebab-case name (as serialised).
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Phase => "phase",
            Self::Lost => "lost",
            Self::Hold => "hold",
            Self::Search => "search",
            Self::DepthHole => "depth-hole",
            Self::Law => "law",
            Self::Features => "features",
            Self::JointLimit => "joint-limit",
            Self::Unreachable => "unreachable",
            Self::Predictor => "predictor",
            Self::Timeout => "timeout",
            Self::Teach => "teach",
            Self::Reaim => "reaim",
        }
    }
}

impl std::fmt::Display for EventKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.name())
    }
}

/// Fault and limit counters.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Counters {
    /// Servo/track frames where the target was not visible at all (ground truth).
    pub frames_lost: usize,
    /// Servo/track frames without a usable detection of the target.
    pub frames_without_detection: usize,
    /// Integration steps refused at a joint position or velocity limit.
    pub joint_limit_hits: usize,
    /// Control steps scaled by the joint velocity or position limits.
    pub limit_scaled: usize,
    /// Control steps scaled by the singularity stage.
    pub singularity_scaled: usize,
    /// Frames whose box had no depth.
    pub depth_holes: usize,
    /// Servo/track frames whose box touched the image border.
    pub truncated_frames: usize,
    /// Detections with non-finite numbers or an empty box.
    pub invalid_detections: usize,
    /// Control steps the law refused (held still).
    pub law_errors: usize,
    /// Searches with the side camera after losing the target.
    pub searches: usize,
    /// Side-camera looks that did not find the target.
    pub side_misses: usize,
    /// Look-at poses out of reach.
    pub unreachable: usize,
    /// Predictor failures (the step ran without prediction).
    pub predictor_errors: usize,
    /// Whether the servo phase exceeded its timeout.
    pub servo_timed_out: bool,
}

/// One stage in the report.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StageReport {
    /// Calls.
    pub calls: usize,
    /// Total (ms).
    pub total_ms: f64,
    /// Mean per call (ms).
    pub mean_ms: f64,
}

/// `report.json` (module doc).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// Scenario name.
    pub scenario: String,
    /// Seed.
    pub seed: u64,
    /// Detector.
    pub detector: String,
    /// Predictor choice.
    pub predictor: String,
    /// Detection latency (camera frames).
    pub latency_frames: u32,
    /// Simulated duration (s).
    pub seconds: f64,
    /// Whether the servo phase converged (error below the threshold for the required frames).
    pub converged: bool,
    /// Time of convergence since the start of the run (s).
    pub time_to_converge_s: Option<f64>,
    /// Duration of the servo phase until convergence (s).
    pub servo_time_s: Option<f64>,
    /// Last frame's error (px).
    pub final_error_px: Option<f64>,
    /// RMS error over the tracking phase (px).
    pub rms_error_px: Option<f64>,
    /// 95th percentile of the error over the tracking phase (px).
    pub p95_error_px: Option<f64>,
    /// Largest error over the tracking phase (px).
    pub max_error_px: Option<f64>,
    /// Frames of the tracking phase with the target visible.
    pub tracking_frames: usize,
    /// Servo/track frames where the target was not visible at all.
    pub frames_lost: usize,
    /// Integration steps refused at a joint limit.
    pub joint_limit_hits: usize,
    /// RMS error of the predicted target position over the tracking phase (mm).
    pub prediction_rmse_mm: Option<f64>,
    /// Simulated seconds per wall second.
    pub real_time_factor: f64,
    /// Wall time of the run (s).
    pub wall_s: f64,
    /// Wall time per stage.
    pub stage_ms: BTreeMap<String, StageReport>,
    /// Fault and limit counters.
    pub counters: Counters,
    /// The desired box (px) and its depth (m).
    pub desired_box_px: [f64; 4],
    /// Depth of the desired view (m).
    pub desired_depth_m: f64,
    /// Events, in time order.
    pub events: Vec<Event>,
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    // Linear interpolation between closest ranks (numpy's default).
    let x = p * (sorted.len() - 1) as f64;
    let (i, f) = (x.floor() as usize, x - x.floor());
    let j = (i + 1).min(sorted.len() - 1);
    sorted[i] + (sorted[j] - sorted[i]) * f
}

impl Report {
    /// Builds the report from a run's records.
    #[allow(clippy::too_many_arguments)]
    #[must_use]
    pub fn build(
        spec: &RunSpec,
        desired: &DesiredView,
        trace: &Trace,
        events: &[Event],
        counters: &Counters,
        times: &StageTimes,
        track_start: Option<f64>,
        wall: f64,
        detector: String,
    ) -> Self {
        let sc = &spec.scenario;
        let tracking: Vec<f64> = match track_start {
            Some(t0) => trace
                .frames
                .iter()
                .filter(|f| f.t >= t0)
                .filter_map(|f| f.error_px)
                .collect(),
            None => Vec::new(),
        };
        let mut sorted = tracking.clone();
        sorted.sort_by(f64::total_cmp);
        let rms = (!tracking.is_empty())
            .then(|| (tracking.iter().map(|e| e * e).sum::<f64>() / tracking.len() as f64).sqrt());
        let servo_start = events
            .iter()
            .rev()
            .find(|e| {
                e.kind == EventKind::Phase
                    && e.detail == "servo"
                    && track_start.is_some_and(|t| e.t <= t)
            })
            .map(|e| e.t);
        // Prediction error over the tracking phase.
        let prediction_rmse_mm = track_start.and_then(|t0| {
            let fr: Vec<_> = trace.frames.iter().filter(|f| f.t >= t0).collect();
            let off: Vec<[f64; 3]> = fr
                .iter()
                .filter_map(|f| {
                    f.estimated_target
                        .map(|e| [0, 1, 2].map(|i| e[i] - f.true_target[i]))
                })
                .collect();
            if off.is_empty() {
                return None;
            }
            let mean = [0, 1, 2].map(|i| off.iter().map(|o| o[i]).sum::<f64>() / off.len() as f64);
            let mut se = Vec::new();
            for c in trace.control.iter().filter(|c| c.t >= t0) {
                let Some(p) = c.target.as_ref().and_then(|x| x.predicted_target) else {
                    continue;
                };
                let k = trace.frames.partition_point(|f| f.t <= c.t + 1e-9);
                let Some(f) = k.checked_sub(1).map(|k| &trace.frames[k]) else {
                    continue;
                };
                se.push(
                    (0..3)
                        .map(|i| (p[i] - f.true_target[i] - mean[i]).powi(2))
                        .sum::<f64>(),
                );
            }
            (!se.is_empty()).then(|| (se.iter().sum::<f64>() / se.len() as f64).sqrt() * 1e3)
        });
        let stage = |s: &Stage| StageReport {
            calls: s.calls(),
            total_ms: s.total().as_secs_f64() * 1e3,
            mean_ms: if s.calls() > 0 {
                s.total().as_secs_f64() * 1e3 / s.calls() as f64
            } else {
                0.0
            },
        };
        let mut stage_ms = BTreeMap::new();
        for (n, s) in [
            ("render", &times.render),
            ("detect", &times.detect),
            ("features", &times.features),
            ("predict", &times.predict),
            ("law", &times.law),
            ("control", &times.control),
            ("integrate", &times.integrate),
            ("animation", &times.output),
        ] {
            stage_ms.insert(n.to_string(), stage(s));
        }
        Self {
            scenario: sc.name.clone(),
            seed: spec.seed,
            detector,
            predictor: spec.predictor.label(),
            latency_frames: sc.clocks.latency_frames,
            seconds: sc.seconds,
            converged: track_start.is_some(),
            time_to_converge_s: track_start,
            servo_time_s: track_start.zip(servo_start).map(|(a, b)| a - b),
            final_error_px: trace.frames.last().and_then(|f| f.error_px),
            rms_error_px: rms,
            p95_error_px: (!sorted.is_empty()).then(|| percentile(&sorted, 0.95)),
            max_error_px: sorted.last().copied(),
            tracking_frames: tracking.len(),
            frames_lost: counters.frames_lost,
            joint_limit_hits: counters.joint_limit_hits,
            prediction_rmse_mm,
            real_time_factor: if wall > 0.0 {
                sc.seconds / wall
            } else {
                f64::INFINITY
            },
            wall_s: wall,
            stage_ms,
            counters: counters.clone(),
            desired_box_px: desired.box_px,
            desired_depth_m: desired.z,
            events: events.to_vec(),
        }
    }

    /// The report with its wall-clock fields zeroed, for reproducibility checks.
    #[must_use]
    pub fn without_wall_clock(&self) -> Self {
        Self {
            real_time_factor: 0.0,
            wall_s: 0.0,
            stage_ms: BTreeMap::new(),
            ..self.clone()
        }
    }

    /// A few lines for a terminal.
    #[must_use]
    pub fn summary(&self) -> String {
        let f = |v: Option<f64>| v.map_or_else(|| "—".into(), |v| format!("{v:.2}"));
        format!(
            "{} seed {}, detector {}, predictor {}, latency {} frames: {}\n  error (px, tracking phase, {} frames): final {}, RMS {}, p95 {}, max {}\n  frames lost {}, joint-limit hits {}, prediction RMSE {} mm\n  {:.1} s simulated in {:.2} s wall: real-time factor {:.1} (render {:.2} ms/frame, detect {:.2} ms/frame)",
            self.scenario,
            self.seed,
            self.detector,
            self.predictor,
            self.latency_frames,
            match self.time_to_converge_s {
                Some(t) => format!("converged at {t:.2} s"),
                None => "did not converge".into(),
            },
            self.tracking_frames,
            f(self.final_error_px),
            f(self.rms_error_px),
            f(self.p95_error_px),
            f(self.max_error_px),
            self.frames_lost,
            self.joint_limit_hits,
            f(self.prediction_rmse_mm),
            self.seconds,
            self.wall_s,
            self.real_time_factor,
            self.stage_ms.get("render").map_or(0.0, |s| s.mean_ms),
            self.stage_ms.get("detect").map_or(0.0, |s| s.mean_ms),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[allow(clippy::unwrap_used)]
    fn event_kinds_serialise_and_display_as_their_names() {
        for k in EventKind::ALL {
            assert_eq!(serde_json::to_value(k).unwrap(), k.name());
            let back: EventKind = serde_json::from_value(k.name().into()).unwrap();
            assert_eq!(back, k);
            assert_eq!(format!("{k:>12}"), format!("{:>12}", k.name()));
        }
        let names: std::collections::BTreeSet<_> =
            EventKind::ALL.iter().map(|k| k.name()).collect();
        assert_eq!(names.len(), EventKind::ALL.len());
    }

    #[test]
    fn percentile_matches_numpy_linear() {
        let v = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert!((percentile(&v, 0.95) - 4.8).abs() < 1e-12);
        assert_eq!(percentile(&v, 0.0), 1.0);
        assert_eq!(percentile(&[7.0], 0.95), 7.0);
    }
}
