//! The planner as the source of target motion: the world (`sim`) moves a `trajectory353` target
//! along displacements it is given, and this module gives them, so that neither `sim` nor `plan`
//! knows the other.
//!
//! A track is the flange displacement from its start of a random 3-5-3 trajectory of the ER20-1780 (the planner's
//! data-set settings: `DatasetConfig::default()` waypoints and speed scale, PSO timing), sampled
//! every `period` seconds, in the base frame (m).

use crate::error::Result;
use vservo_plan::motion::random_flange_motion;
use vservo_robot::math::Vec3;

/// Displacements from the start (m) of the random trajectory `seed`, every `period` s (linear
/// between the planner's samples), start to end.
pub fn planner_track(seed: u64, period: f64) -> Result<Vec<[f64; 3]>> {
    let m = random_flange_motion(seed)?;
    let (p0, route) = (m.period, m.displacements);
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

/// The displacement source the simulator's `trajectory353` motion asks for: `(period,
/// displacement from the start)`.
pub fn displacement_source(seed: u64) -> vservo_sim::Result<(f64, Vec<Vec3>)> {
    let m = random_flange_motion(seed).map_err(|e| {
        vservo_sim::Error::Invalid(format!("trajectory353 motion, seed {seed}: {e}"))
    })?;
    Ok((m.period, m.displacements))
}

/// The simulated world of a scene file, or the built-in scene, with the planner's 3-5-3
/// trajectories for the `trajectory353` motion ([`displacement_source`]): the world every
/// face (CLI, ROS bridge, Python) opens.
///
/// # Errors
/// The scene's read, parse and build errors.
pub fn load_world(scene: Option<&std::path::Path>) -> vservo_sim::Result<vservo_sim::World> {
    vservo_sim::World::load(scene, Some(&displacement_source))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn tracks_are_resampled_routes() {
        let m = random_flange_motion(3).unwrap();
        let (p0, route) = (m.period, m.displacements);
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
