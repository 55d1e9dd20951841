#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers may panic

//! Regression: when a quintic's position overshoot bounds the duration ratios, PSO's best used to
//! sit just outside the position limits (the position penalty was as mild as the velocity one),
//! time scaling could not repair it, and the plan fell back to the equal split: 44% and 71%
//! slower than the exact optimum on seeds 14 and 16.

use vservo_plan::plan::{PlanConfig, plan_random};
use vservo_plan::waypoints::WaypointConfig;
use vservo_robot::Chain;

#[test]
fn pso_stays_within_half_a_percent_when_position_limits_bind() {
    let chain = Chain::er20_1780(0.104).unwrap();
    for seed in [14, 16, 9, 12] {
        let (plan, _) = plan_random(
            &chain,
            &chain.limits(),
            &WaypointConfig::default(),
            &PlanConfig::default(),
            seed,
        )
        .unwrap();
        let gap = plan.gap_to_exact.unwrap();
        assert!(
            gap < 0.005,
            "seed {seed}: PSO {:?} is {:.2}% above the exact optimum",
            plan.after,
            100.0 * gap
        );
    }
}
