//! Wall time per stage of a run (the report's `stage_ms`): each stage adds the duration of every
//! call; nothing here changes what a run computes.

use std::time::Duration;

/// Accumulated wall time of one stage.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Stage {
    calls: usize,
    total: Duration,
}

impl Stage {
    /// Calls so far.
    #[must_use]
    pub fn calls(&self) -> usize {
        self.calls
    }

    /// Their total time.
    #[must_use]
    pub fn total(&self) -> Duration {
        self.total
    }

    /// Adds one call.
    pub fn add(&mut self, d: Duration) {
        self.calls += 1;
        self.total += d;
    }
}

/// Wall time per stage.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageTimes {
    /// Rendering the hand camera.
    pub render: Stage,
    /// The detector.
    pub detect: Stage,
    /// Measurements and features.
    pub features: Stage,
    /// The predictor.
    pub predict: Stage,
    /// The law and the arm's safety stages.
    pub law: Stage,
    /// The whole control step.
    pub control: Stage,
    /// Joint integration.
    pub integrate: Stage,
    /// Animation frames.
    pub output: Stage,
}
