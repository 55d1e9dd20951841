//! One module per command group; each turns its clap structs into library calls.

pub mod robot;
pub mod servo;
pub mod sim;

/// The planner's trajectories as target motions for the simulator: seed → (period, flange
/// displacement from its start). Until the planner is wired, a clear error.
pub fn plan_source() -> impl Fn(u64) -> vservo_sim::Result<(f64, Vec<vservo_robot::math::Vec3>)> {
    |_seed| {
        Err(vservo_sim::Error::Invalid(
            "trajectory353 motion is not available in this build".into(),
        ))
    }
}
