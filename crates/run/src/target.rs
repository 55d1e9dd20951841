//! The planner as the source of target motion: the world (`sim`) moves a `trajectory353` target
//! along displacements it is given, and this module gives them, so that neither `sim` nor `plan`
//! knows the other.
//!
//! A track is the flange position of a random 3-5-3 trajectory of the ER20-1780 (the planner's
//! data-set settings: `DatasetConfig::default()` waypoints and speed scale, PSO timing), sampled
//! every `period` seconds, in the base frame (m).

use crate::error::Result;
use vservo_plan::dataset::DatasetConfig;
use vservo_plan::plan::{PlanConfig, plan_random};
use vservo_robot::Chain;
use vservo_robot::math::Vec3;

/// Positions (m) of the random trajectory `seed`, every `period` s (linear between the planner's
/// samples), start to end.
pub fn planner_track(seed: u64, period: f64) -> Result<Vec<[f64; 3]>> {
    let (p0, route) = planner_route(seed)?;
    let n = ((route.len() - 1) as f64 * p0 / period).floor() as usize + 1;
    Ok((0..n)
        .map(|k| {
            let x = k as f64 * period / p0;
            let i = (x.floor() as usize).min(route.len() - 1);
            let j = (i + 1).min(route.len() - 1);
            let f = x - i as f64;
            let p = route[i] + (route[j] - route[i]) * f;
            [p.x, p.y, p.z]
        })
        .collect())
}

/// `(sample period s, flange positions m)` of the random trajectory `seed`.
pub fn planner_route(seed: u64) -> Result<(f64, Vec<Vec3>)> {
    let chain = Chain::er20_1780(0.104)?;
    let d = DatasetConfig::default();
    let limits = vservo_plan::cost::scale_limits(&chain.limits(), d.speed_scale);
    let cfg = PlanConfig {
        compare_exact: false,
        compare_reference: false,
        ..PlanConfig::default()
    };
    let (plan, _) = plan_random(&chain, &limits, &d.waypoints, &cfg, seed)?;
    Ok((cfg.sample_period, plan.route))
}

/// The displacement source the simulator's `trajectory353` motion asks for: `(period,
/// displacement from the start)`.
pub fn displacement_source(seed: u64) -> vservo_sim::Result<(f64, Vec<Vec3>)> {
    let (period, route) = planner_route(seed).map_err(|e| {
        vservo_sim::Error::Invalid(format!("trajectory353 motion, seed {seed}: {e}"))
    })?;
    let start = route.first().copied().unwrap_or_else(Vec3::zeros);
    Ok((period, route.iter().map(|p| p - start).collect()))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn tracks_are_resampled_routes() {
        let (p0, route) = planner_route(3).unwrap();
        let t = planner_track(3, 0.05).unwrap();
        let k = (0.05 / p0).round() as usize;
        assert!((0.05 / p0 - k as f64).abs() < 1e-9);
        for (i, p) in t.iter().enumerate().take(50) {
            let r = route[i * k];
            assert!((p[0] - r.x).abs() < 1e-12 && (p[2] - r.z).abs() < 1e-12);
        }
        let (_, d) = displacement_source(3).unwrap();
        assert_eq!(d[0], Vec3::zeros());
    }
}
