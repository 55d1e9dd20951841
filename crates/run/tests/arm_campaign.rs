//! Seeded campaign: the ER20-1780 servos the four points from 100 random feasible starts,
//! converging every time without leaving its position or velocity limits, and never producing
//! a non-finite command.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

use vservo_robot::Chain;
use vservo_run::experiments::arm::{ArmScenarioConfig, run_arm_seeded};

#[test]
fn converges_from_100_random_feasible_starts_within_limits() {
    let cfg = ArmScenarioConfig::default();
    let limits = Chain::er20_1780(cfg.d6).unwrap().limits();
    let (mut iters, mut worst_iters, mut max_kappa, mut min_kappa) = (0, 0, 0.0_f64, f64::MAX);
    let mut limit_scaled = 0;
    for seed in 0..100 {
        let run = run_arm_seeded(&cfg, seed).unwrap_or_else(|e| panic!("seed {seed}: {e}"));
        assert!(
            run.converged,
            "seed {seed}: not converged after {} iterations, ‖e‖ = {:.3e}, start {:?}",
            run.iterations, run.final_norm_e, run.q_start
        );
        for r in &run.records {
            let r = r.joints.as_ref().expect("arm records carry joints");
            for i in 0..6 {
                assert!(
                    limits[i].contains(r.q[i]),
                    "seed {seed}: joint {} at {}",
                    i + 1,
                    r.q[i]
                );
                assert!(r.q_dot[i].is_finite());
                assert!(r.q_dot[i].abs() <= limits[i].max_velocity * (1.0 + 1e-12));
            }
        }
        iters += run.iterations;
        worst_iters = worst_iters.max(run.iterations);
        max_kappa = max_kappa.max(run.max_condition);
        min_kappa = min_kappa.min(run.min_condition);
        limit_scaled += run.limit_scaled_iterations;
    }
    eprintln!(
        "100 runs: mean {} iterations, worst {worst_iters}, κ in [{min_kappa:.2}, {max_kappa:.2}], {limit_scaled} limit-scaled iterations",
        iters / 100
    );
}

#[test]
fn a_four_point_start_behind_the_camera_is_an_error() {
    use vservo_run::experiments::PoseSpec;
    use vservo_run::experiments::four_points::{FourPointsConfig, run_four_points};
    let cfg = FourPointsConfig {
        c_m_o: PoseSpec::from_deg([0.0, 0.0, -1.0], [0.0; 3]),
        ..FourPointsConfig::default()
    };
    assert!(matches!(
        run_four_points(&cfg),
        Err(vservo_servo::Error::InvalidDepth { .. })
    ));
}
