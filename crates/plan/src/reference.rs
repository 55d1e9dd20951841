//! A time-optimal reference on the same waypoints and limits: three synchronised rest-to-rest
//! moves (start → via 1 → via 2 → end), each computed by rsruckig (the Rust port of Ruckig,
//! Berscheid & Kröger, RSS 2021).
//!
//! The 3-5-3 spline is bounded in velocity and acceleration only, so the reference uses the same
//! per-joint `v̄_j`, `ā_j` and, by default, an **infinite jerk limit**: Ruckig then plans its
//! second-order (acceleration-limited, bang-bang/trapezoidal) profiles, the exact time-optimal
//! rest-to-rest motion; all joints are time-synchronised to the slowest. A finite jerk limit
//! (rad/s³) can be given to compare with jerk-limited (third-order) motion instead.
//!
//! The reference stops at each via while the spline passes through without stopping, so the
//! spline could in principle be faster; in practice its cubic end segments (via velocity three
//! times the segment's mean speed) make it slower, and [`ReferenceTiming::ratio`] reports by how
//! much.

use crate::cost::validate_limits;
use crate::error::{Error, Result};
use rsruckig::prelude::*;
use serde::{Deserialize, Serialize};
use vservo_robot::math::{JointVec, Real};
use vservo_robot::{DOF, JointLimits};

/// Durations of the three rest-to-rest reference moves.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ReferenceTiming {
    /// Duration of each move (s).
    pub moves: [Real; 3],
    /// Their total (s).
    pub total: Real,
    /// The jerk limit used per joint (rad/s³; `∞` for acceleration-limited profiles).
    pub max_jerk: [Real; DOF],
}

impl ReferenceTiming {
    /// `spline_total / reference_total`: how many times longer the spline takes.
    #[must_use]
    pub fn ratio(&self, spline_total: Real) -> Real {
        spline_total / self.total
    }
}

/// The time-optimal rest-to-rest reference through `waypoints` (module doc); `max_jerk` `None`
/// means an infinite jerk limit.
pub fn rest_to_rest(
    waypoints: &[JointVec; 4],
    limits: &[JointLimits; DOF],
    max_jerk: Option<&[Real; DOF]>,
) -> Result<ReferenceTiming> {
    validate_limits(limits)?;
    let jerk = max_jerk.copied().unwrap_or([Real::INFINITY; DOF]);
    for (j, &v) in jerk.iter().enumerate() {
        if v.is_nan() || v <= 0.0 {
            return Err(Error::InvalidLimit {
                joint: j + 1,
                what: "jerk",
                value: v,
            });
        }
    }
    let mut moves = [0.0; 3];
    for (k, mv) in moves.iter_mut().enumerate() {
        let mut otg = Ruckig::<DOF, ThrowErrorHandler>::new(None, crate::pso::CONTROL_PERIOD);
        let mut input = InputParameter::<DOF>::new(None);
        for j in 0..DOF {
            input.current_position[j] = waypoints[k][j];
            input.target_position[j] = waypoints[k + 1][j];
            input.max_velocity[j] = limits[j].max_velocity;
            input.max_acceleration[j] = limits[j].max_acceleration;
            input.max_jerk[j] = jerk[j];
        }
        let mut traj = Trajectory::<DOF>::new(None);
        otg.calculate(&input, &mut traj)
            .map_err(|e| Error::Reference {
                segment: k + 1,
                message: e.to_string(),
            })?;
        *mv = traj.get_duration();
    }
    Ok(ReferenceTiming {
        moves,
        total: moves.iter().sum(),
        max_jerk: jerk,
    })
}

/// The exact time of a rest-to-rest move of distance `d` (rad) under `v̄`, `ā` (bang-bang when
/// `|d| ≤ v̄²/ā`, trapezoid otherwise): `2√(|d|/ā)` or `|d|/v̄ + v̄/ā`. Used to check rsruckig.
#[must_use]
pub fn trapezoid_time(d: Real, max_velocity: Real, max_acceleration: Real) -> Real {
    let d = d.abs();
    if d * max_acceleration <= max_velocity * max_velocity {
        2.0 * (d / max_acceleration).sqrt()
    } else {
        d / max_velocity + max_velocity / max_acceleration
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cost::tests::case;

    #[test]
    fn matches_the_synchronised_trapezoid() {
        let (w, l) = case();
        let r = rest_to_rest(&w, &l, None).unwrap();
        for k in 0..3 {
            let want = (0..DOF)
                .map(|j| {
                    trapezoid_time(
                        w[k + 1][j] - w[k][j],
                        l[j].max_velocity,
                        l[j].max_acceleration,
                    )
                })
                .fold(0.0, Real::max);
            assert!(
                (r.moves[k] - want).abs() < 1e-9,
                "move {k}: {} vs {want}",
                r.moves[k]
            );
        }
        let jerky = rest_to_rest(&w, &l, Some(&[50.0; DOF])).unwrap();
        assert!(jerky.total > r.total);
        assert!(rest_to_rest(&w, &l, Some(&[0.0; DOF])).is_err());
    }
}
