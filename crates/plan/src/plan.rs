//! One planned trajectory, with everything the figures need: the 3-D route (Fig. 35), the PSO
//! best-cost history (Fig. 36) and joint position, velocity and acceleration before and after
//! the optimisation (Fig. 37).
//!
//! Pipeline: waypoints → [`Problem`] → "before" = the shortest equal split meeting every limit
//! ([`Problem::equal_split`]) → "after" by the chosen [`Solver`] → optionally the exact optimum
//! ([`crate::ratio`]) and the rsruckig reference ([`crate::reference`]) for comparison →
//! samples on a time grid.
//!
//! PSO searches `t ∈ [f T_eq, T_eq]³` with `T_eq` the equal split's *total* (the optimum's total
//! is at most `T_eq`, so every optimal segment lies in the box) and `f` = `lower_fraction`
//! (default 0.01); particle 0 starts at the equal split. Its best point is then moved onto the
//! limits by the closed-form time scaling ([`Problem::scale_to_limits`]), so "after" is always
//! feasible and never longer than the equal split; the raw PSO result is kept too.

use crate::cost::{DEFAULT_PENALTY_WEIGHT, Problem};
use crate::error::{Error, Result};
use crate::pso::{self, PsoConfig};
use crate::ratio::{self, RatioOptimum, RatioSearchConfig};
use crate::reference::{self, ReferenceTiming};
use crate::spline::{Durations, Peaks, Spline353};
use crate::waypoints::{self, Rejections, WaypointConfig, Waypoints};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use vservo_robot::ik::AnalyticIk;
use vservo_robot::math::{JointVec, Pose, Real, Vec3};
use vservo_robot::{Chain, DOF, JointLimits};

/// Fine sampling period (s): a quarter of the 0.05 s control period, so every 4th sample is one
/// control step, as in the paper's dataset.
pub const SAMPLE_PERIOD: Real = 0.0125;

/// How "after" durations are found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum Solver {
    /// The paper's particle swarm ([`crate::pso`]) on the penalised cost.
    #[default]
    Pso,
    /// The deterministic exact ratio search ([`crate::ratio`]).
    RatioSearch,
}

/// Settings of the duration optimisation and sampling.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PlanConfig {
    /// Which solver gives "after" (default PSO).
    pub solver: Solver,
    /// PSO settings (default Table 7 with c1 = c2 = 2).
    pub pso: PsoConfig,
    /// Penalty weight `w > 1` of the cost (dimensionless, default 10).
    pub penalty_weight: Real,
    /// Lower PSO bound as a fraction of the equal split's total, in (0, 1) (default 0.01).
    pub lower_fraction: Real,
    /// Ratio search settings.
    pub ratio: RatioSearchConfig,
    /// Also run the exact ratio search and report PSO's gap to it (default true).
    pub compare_exact: bool,
    /// Also compute the rsruckig rest-to-rest reference (default true).
    pub compare_reference: bool,
    /// Jerk limit of the reference per joint (rad/s³); `None` = infinite (default).
    pub reference_jerk: Option<[Real; DOF]>,
    /// Sampling period of [`PlannedTrajectory::after_samples`] (s, default 0.0125).
    pub sample_period: Real,
}

impl Default for PlanConfig {
    fn default() -> Self {
        Self {
            solver: Solver::Pso,
            pso: PsoConfig::table7(),
            penalty_weight: DEFAULT_PENALTY_WEIGHT,
            lower_fraction: 0.01,
            ratio: RatioSearchConfig::default(),
            compare_exact: true,
            compare_reference: true,
            reference_jerk: None,
            sample_period: SAMPLE_PERIOD,
        }
    }
}

impl PlanConfig {
    /// Checks every field's range.
    pub fn validate(&self) -> Result<()> {
        self.pso.validate()?;
        self.ratio.validate()?;
        if !(self.penalty_weight > 1.0 && self.penalty_weight.is_finite()) {
            return Err(Error::InvalidParameter {
                name: "penalty_weight",
                value: self.penalty_weight,
                expected: "finite and greater than 1 (exact penalty)",
            });
        }
        if !(self.lower_fraction > 0.0 && self.lower_fraction < 1.0) {
            return Err(Error::InvalidParameter {
                name: "lower_fraction",
                value: self.lower_fraction,
                expected: "in (0, 1)",
            });
        }
        check_period(self.sample_period)
    }
}

fn check_period(p: Real) -> Result<()> {
    if p.is_finite() && p > 0.0 {
        Ok(())
    } else {
        Err(Error::InvalidParameter {
            name: "sample_period",
            value: p,
            expected: "positive and finite (s)",
        })
    }
}

/// The PSO's part of a plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PsoTiming {
    /// The swarm's best durations (s), as found.
    pub raw: Durations,
    /// Their penalised cost (s).
    pub raw_cost: Real,
    /// `raw` moved onto the limits by time scaling (s): feasible.
    pub durations: Durations,
    /// Best cost after initialisation and after each iteration (s), Fig. 36.
    pub history: Vec<Real>,
    /// Cost evaluations made.
    pub evaluations: usize,
}

/// Runs the PSO on `problem` (module doc); `before` is the equal split.
pub fn optimise_pso<R: Rng + ?Sized>(
    problem: &Problem,
    before: &Durations,
    cfg: &PlanConfig,
    rng: &mut R,
) -> Result<PsoTiming> {
    let total: Real = before.iter().sum();
    let lo = [cfg.lower_fraction * total; 3];
    let hi = [total; 3];
    let w = cfg.penalty_weight;
    let out = pso::minimize(&cfg.pso, lo, hi, &[*before], rng, |t| problem.cost(t, w))?;
    let durations = match problem.scale_to_limits(&out.best) {
        Some(d) => d,
        None => repair_towards(problem, before, &out.best),
    };
    // Never worse than the equal split the swarm was seeded with.
    let durations = if durations.iter().sum::<Real>() <= before.iter().sum::<Real>() {
        durations
    } else {
        *before
    };
    Ok(PsoTiming {
        raw: out.best,
        raw_cost: out.best_cost,
        durations,
        history: out.history,
        evaluations: out.evaluations,
    })
}

/// The position-feasible shape nearest `best` on the segment from the (feasible) equal split
/// `before` to `best`, by bisection on the mix, scaled onto the limits.
fn repair_towards(problem: &Problem, before: &Durations, best: &Durations) -> Durations {
    let mix =
        |s: Real| -> Durations { std::array::from_fn(|i| before[i] * (1.0 - s) + best[i] * s) };
    let (mut ok, mut bad) = (0.0, 1.0);
    for _ in 0..40 {
        let mid = 0.5 * (ok + bad);
        if problem.scale_to_limits(&mix(mid)).is_some() {
            ok = mid;
        } else {
            bad = mid;
        }
    }
    problem.scale_to_limits(&mix(ok)).unwrap_or(*before)
}

/// `q`, `q̇`, `q̈` of all joints on a time grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Samples {
    /// Times (s): `k · period` up to the duration, then the end time itself.
    pub t: Vec<Real>,
    /// Positions (rad).
    pub q: Vec<JointVec>,
    /// Velocities (rad/s).
    pub qd: Vec<JointVec>,
    /// Accelerations (rad/s²).
    pub qdd: Vec<JointVec>,
}

impl Samples {
    /// Samples `spline` every `period` s (the end time included).
    pub fn of(spline: &Spline353, period: Real) -> Result<Self> {
        check_period(period)?;
        let total = spline.duration();
        let n = (total / period).floor() as usize;
        let mut t: Vec<Real> = (0..=n).map(|k| k as Real * period).collect();
        if t.last().is_some_and(|&l| total - l > 1e-12) {
            t.push(total);
        }
        let mut out = Self {
            q: Vec::with_capacity(t.len()),
            qd: Vec::with_capacity(t.len()),
            qdd: Vec::with_capacity(t.len()),
            t: Vec::new(),
        };
        for &tt in &t {
            let (q, v, a) = spline.state_at(tt);
            out.q.push(q);
            out.qd.push(v);
            out.qdd.push(a);
        }
        out.t = t;
        Ok(out)
    }
}

/// A whole planned trajectory (module doc). Serialisable for the CLI's JSON output.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlannedTrajectory {
    /// Joint-space waypoints: start, via 1, via 2, end (rad).
    pub waypoints: [JointVec; 4],
    /// Their flange positions in the base frame (m).
    pub waypoint_positions: [Vec3; 4],
    /// The limits planned against.
    pub limits: [JointLimits; DOF],
    /// The solver that gave `after`.
    pub solver: Solver,
    /// The shortest feasible equal split (s).
    pub before: Durations,
    /// The optimised durations (s), feasible.
    pub after: Durations,
    /// PSO details when the solver was PSO.
    pub pso: Option<PsoTiming>,
    /// The exact optimum, when computed.
    pub exact: Option<RatioOptimum>,
    /// `T_after / T_exact − 1` (≥ 0 up to rounding), when the exact optimum was computed.
    pub gap_to_exact: Option<Real>,
    /// The rsruckig reference, when computed.
    pub reference: Option<ReferenceTiming>,
    /// `T_after / T_reference`, when the reference was computed.
    pub reference_ratio: Option<Real>,
    /// Exact peaks per joint before.
    pub peaks_before: [Peaks; DOF],
    /// Exact peaks per joint after.
    pub peaks_after: [Peaks; DOF],
    /// Jerk jumps at via 1 and via 2 per joint, after (rad/s³).
    pub jerk_jumps_after: [[Real; 2]; DOF],
    /// Samples of the equal-split trajectory.
    pub before_samples: Samples,
    /// Samples of the optimised trajectory.
    pub after_samples: Samples,
    /// Flange positions (m) at `after_samples.t`: the 3-D route of Fig. 35.
    pub route: Vec<Vec3>,
}

impl PlannedTrajectory {
    /// The optimised spline.
    #[must_use]
    pub fn after_spline(&self) -> Spline353 {
        Spline353::new(&self.waypoints, self.after)
    }
    /// The equal-split spline.
    #[must_use]
    pub fn before_spline(&self) -> Spline353 {
        Spline353::new(&self.waypoints, self.before)
    }
}

/// The "before" and "after" durations of one problem, without sampling (the dataset's path).
#[derive(Debug, Clone, PartialEq)]
pub struct Timing {
    /// Equal split (s).
    pub before: Durations,
    /// Optimised (s).
    pub after: Durations,
    /// PSO details when the solver was PSO.
    pub pso: Option<PsoTiming>,
    /// The ratio-search optimum when the solver was the ratio search.
    pub exact: Option<RatioOptimum>,
}

/// Times one problem with the configured solver; fails with [`Error::PositionInfeasible`] when
/// the equal-split path leaves the position limits.
pub fn time<R: Rng + ?Sized>(problem: &Problem, cfg: &PlanConfig, rng: &mut R) -> Result<Timing> {
    let before = problem
        .equal_split()
        .ok_or_else(|| equal_split_infeasible(problem))?;
    match cfg.solver {
        Solver::Pso => {
            let p = optimise_pso(problem, &before, cfg, rng)?;
            Ok(Timing {
                before,
                after: p.durations,
                pso: Some(p),
                exact: None,
            })
        }
        Solver::RatioSearch => {
            let e = ratio::search(problem, &cfg.ratio)?;
            Ok(Timing {
                before,
                after: e.durations,
                pso: None,
                exact: Some(e),
            })
        }
    }
}

fn equal_split_infeasible(problem: &Problem) -> Error {
    let peaks = problem.spline([1.0; 3]).peaks();
    let l = problem.limits();
    let j = (0..DOF)
        .max_by(|&a, &b| {
            let d =
                |j: usize| (l[j].min - peaks[j].min_position).max(peaks[j].max_position - l[j].max);
            d(a).total_cmp(&d(b))
        })
        .unwrap_or(0);
    let value = if peaks[j].max_position > l[j].max {
        peaks[j].max_position
    } else {
        peaks[j].min_position
    };
    Error::PositionInfeasible {
        joint: j + 1,
        value,
        min: l[j].min,
        max: l[j].max,
    }
}

/// Plans through joint-space `waypoints` under `limits` (module doc); `seed` drives the PSO.
pub fn plan_joint_waypoints(
    chain: &Chain,
    waypoints: &[JointVec; 4],
    limits: &[JointLimits; DOF],
    cfg: &PlanConfig,
    seed: u64,
) -> Result<PlannedTrajectory> {
    cfg.validate()?;
    let problem = Problem::try_new(waypoints, limits)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let timing = time(&problem, cfg, &mut rng)?;
    let exact = match (timing.exact, cfg.compare_exact) {
        (Some(e), _) => Some(e),
        (None, true) => Some(ratio::search(&problem, &cfg.ratio)?),
        (None, false) => None,
    };
    let after_total: Real = timing.after.iter().sum();
    let reference = if cfg.compare_reference {
        Some(reference::rest_to_rest(
            waypoints,
            limits,
            cfg.reference_jerk.as_ref(),
        )?)
    } else {
        None
    };
    let before_spline = problem.spline(timing.before);
    let after_spline = problem.spline(timing.after);
    let after_samples = Samples::of(&after_spline, cfg.sample_period)?;
    let route = after_samples
        .q
        .iter()
        .map(|q| chain.fk(q).translation.vector)
        .collect();
    Ok(PlannedTrajectory {
        waypoints: *waypoints,
        waypoint_positions: waypoints.map(|q| chain.fk(&q).translation.vector),
        limits: *limits,
        solver: cfg.solver,
        before: timing.before,
        after: timing.after,
        pso: timing.pso,
        gap_to_exact: exact.map(|e| after_total / e.total - 1.0),
        exact,
        reference_ratio: reference.map(|r| r.ratio(after_total)),
        reference,
        peaks_before: before_spline.peaks(),
        peaks_after: after_spline.peaks(),
        jerk_jumps_after: after_spline.jerk_jumps(),
        before_samples: Samples::of(&before_spline, cfg.sample_period)?,
        after_samples,
        route,
    })
}

/// Plans through four flange poses `b_m_e` (IK on the start's branch, start nearest `home`).
pub fn plan_poses(
    chain: &Chain,
    poses: &[Pose; 4],
    home: &JointVec,
    limits: &[JointLimits; DOF],
    cfg: &PlanConfig,
    seed: u64,
) -> Result<PlannedTrajectory> {
    let w = waypoints::from_poses(chain, poses, home)?;
    plan_joint_waypoints(chain, &w.q, limits, cfg, seed)
}

/// Draws waypoints whose equal-split path stays within the position limits (module doc of
/// [`crate::waypoints`]), counting rejections; the RNG then goes on to drive the PSO.
pub fn draw_feasible<R: Rng + ?Sized>(
    chain: &Chain,
    ik: &AnalyticIk,
    limits: &[JointLimits; DOF],
    wcfg: &WaypointConfig,
    rng: &mut R,
    rejections: &mut Rejections,
    trajectory: usize,
) -> Result<(Waypoints, Problem)> {
    for _ in 0..wcfg.max_attempts {
        let w = waypoints::draw(chain, ik, wcfg, rng, rejections, trajectory)?;
        let problem = Problem::try_new(&w.q, limits)?;
        if problem.equal_split().is_some() {
            return Ok((w, problem));
        }
        rejections.path_out_of_limits += 1;
    }
    Err(Error::TooManyRejections {
        trajectory,
        attempts: wcfg.max_attempts,
    })
}

/// `vservo plan trajectory`: a random trajectory of `seed` with the default waypoints, planned
/// against the robot's limits scaled by `speed_scale` in (0, 1] (velocities × s, accelerations
/// × s², [`crate::cost::scale_limits`]).
pub fn plan_random_scaled(
    chain: &Chain,
    speed_scale: Real,
    cfg: &PlanConfig,
    seed: u64,
) -> Result<(PlannedTrajectory, Rejections)> {
    if !(speed_scale > 0.0 && speed_scale <= 1.0) {
        return Err(Error::InvalidParameter {
            name: "speed_scale",
            value: speed_scale,
            expected: "in (0, 1]: the robot's limits are the ceiling",
        });
    }
    let limits = crate::cost::scale_limits(&chain.limits(), speed_scale);
    plan_random(chain, &limits, &WaypointConfig::default(), cfg, seed)
}

/// Draws a random trajectory with `seed` (ChaCha8, stream 0) and plans it.
pub fn plan_random(
    chain: &Chain,
    limits: &[JointLimits; DOF],
    wcfg: &WaypointConfig,
    cfg: &PlanConfig,
    seed: u64,
) -> Result<(PlannedTrajectory, Rejections)> {
    wcfg.validate()?;
    let ik = chain.analytic_ik()?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut rej = Rejections::default();
    let (w, _) = draw_feasible(chain, &ik, limits, wcfg, &mut rng, &mut rej, 0)?;
    let plan = plan_joint_waypoints(chain, &w.q, limits, cfg, rng.random())?;
    Ok((plan, rej))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cost::tests::case;

    #[test]
    fn pso_within_half_a_percent_of_exact_on_fixed_cases() {
        let chain = Chain::er20_1780(0.104).unwrap();
        let limits = chain.limits();
        let ik = chain.analytic_ik().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut rej = Rejections::default();
        let mut cases = vec![case().0];
        for t in 0..7 {
            let (w, _) = draw_feasible(
                &chain,
                &ik,
                &limits,
                &WaypointConfig::default(),
                &mut rng,
                &mut rej,
                t,
            )
            .unwrap();
            cases.push(w.q);
        }
        let cfg = PlanConfig::default();
        for (k, w) in cases.iter().enumerate() {
            let plan = plan_joint_waypoints(&chain, w, &limits, &cfg, k as u64).unwrap();
            let gap = plan.gap_to_exact.unwrap();
            let pso = plan.pso.as_ref().unwrap();
            let raw_gap = pso.raw_cost / plan.exact.unwrap().total - 1.0;
            eprintln!(
                "case {k}: gap {gap:.2e}, raw {raw_gap:.2e}, ruckig ratio {:.3}",
                plan.reference_ratio.unwrap()
            );
            assert!(gap < 0.005 && gap > -1e-9, "case {k}: PSO gap {gap}");
            assert!(raw_gap < 0.005, "case {k}: raw PSO gap {raw_gap}");
            assert!(plan.after.iter().sum::<Real>() <= plan.before.iter().sum::<Real>() + 1e-12);
            assert!(plan.after_spline().limit_usage(&limits).is_within(1e-9));
            assert!(pso.history.windows(2).all(|h| h[1] <= h[0]));
            let s = &plan.after_samples;
            assert_eq!(s.t.len(), plan.route.len());
            assert!((s.t.last().unwrap() - plan.after.iter().sum::<Real>()).abs() < 1e-12);
            assert!(s.qd.last().unwrap().norm() < 1e-9);
        }
    }
}
