//! Planned trajectories as target motions for the simulator (`trajectory353` motion in a scene).
//!
//! Seed `s` plans the random 3-5-3 trajectory of the dataset's defaults ([`DatasetConfig`]: the
//! ER20 with d6 = 0.104 m, its limits scaled by `speed_scale`, the default waypoint draw) with PSO
//! timing, and returns the flange route relative to its start, `p_k − p_0` in the base frame (m),
//! sampled every `sample_period` (s). The same seed gives the same motion as trajectory `s` of a
//! dataset planned with the same defaults.

use crate::dataset::DatasetConfig;
use crate::error::Result;
use crate::plan::{PlanConfig, plan_random};
use vservo_robot::Chain;
use vservo_robot::math::Vec3;

/// A planned flange motion: sample period (s) and displacements from the start (m).
#[derive(Debug, Clone, PartialEq)]
pub struct FlangeMotion {
    /// Time between samples (s).
    pub period: f64,
    /// Flange position minus its start position at each sample (base frame, m).
    pub displacements: Vec<Vec3>,
}

/// The flange motion of random trajectory `seed` (see the [module docs](self)).
///
/// # Errors
/// Planning errors of [`plan_random`] (for instance too many rejected waypoint draws).
pub fn random_flange_motion(seed: u64) -> Result<FlangeMotion> {
    let chain = Chain::er20_1780(0.104)?;
    let d = DatasetConfig::default();
    let limits = crate::cost::scale_limits(&chain.limits(), d.speed_scale);
    let cfg = PlanConfig {
        compare_exact: false,
        compare_reference: false,
        ..PlanConfig::default()
    };
    let (plan, _) = plan_random(&chain, &limits, &d.waypoints, &cfg, seed)?;
    let start = plan.route.first().copied().unwrap_or_else(Vec3::zeros);
    Ok(FlangeMotion {
        period: cfg.sample_period,
        displacements: plan.route.iter().map(|p| p - start).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn starts_at_zero_and_is_deterministic() {
        let a = random_flange_motion(3).unwrap();
        assert!(a.period > 0.0 && a.displacements.len() > 10);
        assert_eq!(a.displacements[0], Vec3::zeros());
        assert_eq!(a, random_flange_motion(3).unwrap());
        assert_ne!(a, random_flange_motion(4).unwrap());
    }
}
