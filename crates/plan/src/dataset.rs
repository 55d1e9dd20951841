//! The trajectory dataset of the paper's §3.3.2: `N` random 3-5-3 trajectories, each timed by
//! PSO, sampled every `Δt = 0.0125 s` and kept every 4th sample, so rows are one control period
//! (0.05 s) apart, with the flange position from FK.
//!
//! Columns: `traj_id, step, t, x, y, z` (step = row index within the trajectory, `t = step · 4Δt`
//! in s, `x, y, z` the flange position in the base frame in m), optionally
//! `q1..q6, qd1..qd6, qdd1..qdd6` (rad, rad/s, rad/s²).
//!
//! # Speed scaling
//!
//! At the ER20-1780's full limits the PSO-optimised trajectories last 5.55 s on average (seed 0), so 1000 of them
//! would give some 112,000 rows, not the paper's ≈ 280,000. The dataset therefore plans with the
//! velocity limits scaled by `s` and the accelerations by `s²` (default
//! [`DEFAULT_SPEED_SCALE`]); by time scaling every optimal duration then grows by exactly `1/s`,
//! the mean trajectory lasts ≈ 13.9 s and 1000 trajectories give ≈ 278 rows each. The scale, both
//! limit sets, `d6`, the seed and the settings are recorded in the file's metadata.
//!
//! # Determinism
//!
//! Trajectory `i` draws all its random numbers (waypoints, then PSO) from ChaCha8 seeded with
//! the dataset seed on stream `i`, and trajectories are computed in parallel (rayon) but stored
//! by index, so the output is byte-identical for any thread count.

use crate::cost::scale_limits;
use crate::error::{Error, Result};
use crate::plan::{self, PlanConfig, SAMPLE_PERIOD, Solver};
use crate::pso::PsoConfig;
use crate::spline::Durations;
use crate::waypoints::{Rejections, WaypointConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use vservo_robot::math::Real;
use vservo_robot::{Chain, DOF, JointLimits};

/// Default speed scale `s` (module doc): velocity limits × s, acceleration limits × s².
pub const DEFAULT_SPEED_SCALE: Real = 0.4;

/// Settings of a dataset (module doc).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DatasetConfig {
    /// Number of trajectories `N ≥ 1` (default 1000).
    pub trajectories: usize,
    /// Seed of the random streams (default 0).
    pub seed: u64,
    /// Speed scale `s` in (0, 1] (module doc, default [`DEFAULT_SPEED_SCALE`]).
    pub speed_scale: Real,
    /// Fine sampling period `Δt` (s, default 0.0125).
    pub sample_period: Real,
    /// Keep every `decimation`-th sample, ≥ 1 (default 4: rows 0.05 s apart).
    pub decimation: usize,
    /// Also write `q`, `q̇`, `q̈` columns (default false).
    pub joint_columns: bool,
    /// Solver of the durations (default PSO, the paper's).
    pub solver: Solver,
    /// PSO settings (default Table 7 with c1 = c2 = 2).
    pub pso: PsoConfig,
    /// Penalty weight of the cost (default 10).
    pub penalty_weight: Real,
    /// Waypoint drawing.
    pub waypoints: WaypointConfig,
}

impl Default for DatasetConfig {
    fn default() -> Self {
        let p = PlanConfig::default();
        Self {
            trajectories: 1000,
            seed: 0,
            speed_scale: DEFAULT_SPEED_SCALE,
            sample_period: SAMPLE_PERIOD,
            decimation: 4,
            joint_columns: false,
            solver: Solver::Pso,
            pso: p.pso,
            penalty_weight: p.penalty_weight,
            waypoints: WaypointConfig::default(),
        }
    }
}

impl DatasetConfig {
    /// Checks every field's range.
    pub fn validate(&self) -> Result<()> {
        let bad = |name, value: Real, expected| {
            Err(Error::InvalidParameter {
                name,
                value,
                expected,
            })
        };
        if self.trajectories == 0 {
            return bad("trajectories", 0.0, "at least 1");
        }
        if !(self.speed_scale > 0.0 && self.speed_scale <= 1.0) {
            return bad("speed_scale", self.speed_scale, "in (0, 1]");
        }
        if !(self.sample_period > 0.0 && self.sample_period.is_finite()) {
            return bad(
                "sample_period",
                self.sample_period,
                "positive and finite (s)",
            );
        }
        if self.decimation == 0 {
            return bad("decimation", 0.0, "at least 1");
        }
        self.plan_config().validate()?;
        self.waypoints.validate()
    }

    fn plan_config(&self) -> PlanConfig {
        PlanConfig {
            solver: self.solver,
            pso: self.pso,
            penalty_weight: self.penalty_weight,
            compare_exact: false,
            compare_reference: false,
            sample_period: self.sample_period,
            ..PlanConfig::default()
        }
    }
}

/// What the file's metadata records (JSON in Parquet key `vservo.dataset`, or the CSV's leading
/// `# ` line).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetMeta {
    /// Format tag, `"vservo-plan dataset v1"`.
    pub format: String,
    /// Robot preset name.
    pub robot: String,
    /// Flange offset `d6` of the chain (m), when it has a DH table.
    pub d6: Option<Real>,
    /// The settings used.
    pub config: DatasetConfig,
    /// The robot's limits.
    pub robot_limits: [JointLimits; DOF],
    /// The scaled limits planned against.
    pub planning_limits: [JointLimits; DOF],
    /// Seconds between rows (`sample_period · decimation`).
    pub row_period: Real,
    /// Column names in order.
    pub columns: Vec<String>,
    /// Total rows.
    pub rows: usize,
    /// Mean trajectory duration (s).
    pub mean_duration: Real,
    /// Mean duration of the equal split (s).
    pub mean_duration_before: Real,
    /// Rejected draws, summed over all trajectories.
    pub rejections: Rejections,
}

/// One trajectory of the dataset.
#[derive(Debug, Clone, PartialEq)]
pub struct TrajectoryRows {
    /// Equal split (s).
    pub before: Durations,
    /// Optimised durations (s).
    pub after: Durations,
    /// Rejected draws.
    pub rejections: Rejections,
    /// Row times (s).
    pub t: Vec<Real>,
    /// Flange positions (m).
    pub xyz: Vec<[Real; 3]>,
    /// `q`, `q̇`, `q̈` per row (empty unless joint columns were asked for).
    pub joints: Vec<[[Real; DOF]; 3]>,
}

/// A generated dataset.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    /// The metadata.
    pub meta: DatasetMeta,
    /// The trajectories, by index.
    pub trajectories: Vec<TrajectoryRows>,
}

/// Generates the dataset (module doc). `progress` is called with the number of trajectories
/// finished so far, from worker threads, once per trajectory.
pub fn generate(
    chain: &Chain,
    cfg: &DatasetConfig,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Dataset> {
    cfg.validate()?;
    let ik = chain.analytic_ik()?;
    let robot_limits = chain.limits();
    let limits = scale_limits(&robot_limits, cfg.speed_scale);
    crate::cost::validate_limits(&limits)?;
    let pcfg = cfg.plan_config();
    let row_period = cfg.sample_period * cfg.decimation as Real;
    let done = AtomicUsize::new(0);
    let trajectories: Vec<TrajectoryRows> = (0..cfg.trajectories)
        .into_par_iter()
        .map(|i| {
            let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
            rng.set_stream(i as u64);
            let mut rejections = Rejections::default();
            let (_, problem) = plan::draw_feasible(
                chain,
                &ik,
                &limits,
                &cfg.waypoints,
                &mut rng,
                &mut rejections,
                i,
            )?;
            let timing = plan::time(&problem, &pcfg, &mut rng)?;
            let spline = problem.spline(timing.after);
            let total = spline.duration();
            let n = (total / row_period + 1e-9).floor() as usize;
            let mut rows = TrajectoryRows {
                before: timing.before,
                after: timing.after,
                rejections,
                t: Vec::with_capacity(n + 1),
                xyz: Vec::with_capacity(n + 1),
                joints: Vec::new(),
            };
            for k in 0..=n {
                // Fine sample k·decimation, i.e. t = k·decimation·Δt.
                let t = (k * cfg.decimation) as Real * cfg.sample_period;
                let (q, qd, qdd) = spline.state_at(t);
                let p = chain.fk(&q).translation.vector;
                rows.t.push(t);
                rows.xyz.push([p.x, p.y, p.z]);
                if cfg.joint_columns {
                    rows.joints.push([
                        std::array::from_fn(|j| q[j]),
                        std::array::from_fn(|j| qd[j]),
                        std::array::from_fn(|j| qdd[j]),
                    ]);
                }
            }
            progress(done.fetch_add(1, Ordering::Relaxed) + 1);
            Ok(rows)
        })
        .collect::<Result<_>>()?;
    let rows = trajectories.iter().map(|t| t.t.len()).sum();
    let n = trajectories.len() as Real;
    let mut rejections = Rejections::default();
    for t in &trajectories {
        rejections.add(&t.rejections);
    }
    let mean = |f: &dyn Fn(&TrajectoryRows) -> Real| trajectories.iter().map(f).sum::<Real>() / n;
    let meta = DatasetMeta {
        format: "vservo-plan dataset v1".into(),
        robot: chain.name().to_owned(),
        d6: chain.dh().map(|dh| dh[5].d),
        config: *cfg,
        robot_limits,
        planning_limits: limits,
        row_period,
        columns: column_names(cfg.joint_columns),
        rows,
        mean_duration: mean(&|t| t.after.iter().sum()),
        mean_duration_before: mean(&|t| t.before.iter().sum()),
        rejections,
    };
    Ok(Dataset { meta, trajectories })
}

/// The column names, in file order.
#[must_use]
pub fn column_names(joint_columns: bool) -> Vec<String> {
    let mut c: Vec<String> = ["traj_id", "step", "t", "x", "y", "z"]
        .iter()
        .map(|s| (*s).to_owned())
        .collect();
    if joint_columns {
        for prefix in ["q", "qd", "qdd"] {
            for j in 1..=DOF {
                c.push(format!("{prefix}{j}"));
            }
        }
    }
    c
}

impl Dataset {
    /// The metadata as one line of JSON.
    pub fn meta_json(&self) -> Result<String> {
        Ok(serde_json::to_string(&self.meta)?)
    }

    /// The dataset as CSV: a `# vservo-plan dataset v1` line and a `# {metadata JSON}` line, the
    /// header, then one row per sample (shortest round-trip decimals). Read it with
    /// `pandas.read_csv(path, comment="#")`.
    pub fn to_csv(&self) -> Result<String> {
        let joints = self.meta.config.joint_columns;
        let mut s = String::with_capacity(self.meta.rows * if joints { 400 } else { 80 });
        let _ = writeln!(s, "# {}", self.meta.format);
        let _ = writeln!(s, "# {}", self.meta_json()?);
        s.push_str(&self.meta.columns.join(","));
        s.push('\n');
        for (id, tr) in self.trajectories.iter().enumerate() {
            for (k, (t, p)) in tr.t.iter().zip(&tr.xyz).enumerate() {
                let _ = write!(s, "{id},{k},{t},{},{},{}", p[0], p[1], p[2]);
                if let Some(j) = tr.joints.get(k) {
                    for v in j.iter().flatten() {
                        let _ = write!(s, ",{v}");
                    }
                }
                s.push('\n');
            }
        }
        Ok(s)
    }

    /// The dataset as a Parquet file (uncompressed, one row group per 65,536 rows): `traj_id`,
    /// `step` as INT32, the rest DOUBLE, all REQUIRED; the metadata JSON under the key-value
    /// metadata key `vservo.dataset`.
    pub fn to_parquet(&self) -> Result<Vec<u8>> {
        use parquet::data_type::{DoubleType, Int32Type};
        use parquet::file::metadata::KeyValue;
        use parquet::file::properties::WriterProperties;
        use parquet::file::writer::SerializedFileWriter;
        use std::sync::Arc;
        let pq = |e: parquet::errors::ParquetError| Error::Parquet(e.to_string());
        let names = &self.meta.columns;
        let mut schema = String::from("message vservo_dataset {\n");
        for (i, n) in names.iter().enumerate() {
            let ty = if i < 2 { "INT32" } else { "DOUBLE" };
            let _ = writeln!(schema, "  REQUIRED {ty} {n};");
        }
        schema.push('}');
        let schema = Arc::new(parquet::schema::parser::parse_message_type(&schema).map_err(pq)?);
        let props = WriterProperties::builder()
            .set_key_value_metadata(Some(vec![KeyValue::new(
                "vservo.dataset".to_owned(),
                self.meta_json()?,
            )]))
            .set_created_by("vservo-plan".to_owned())
            .build();
        let mut w = SerializedFileWriter::new(Vec::new(), schema, Arc::new(props)).map_err(pq)?;
        // Flatten to (trajectory, row) pairs, then write in row groups.
        let index: Vec<(usize, usize)> = self
            .trajectories
            .iter()
            .enumerate()
            .flat_map(|(i, t)| (0..t.t.len()).map(move |k| (i, k)))
            .collect();
        for chunk in index.chunks(65_536) {
            let mut rg = w.next_row_group().map_err(pq)?;
            let mut col = 0usize;
            while let Some(mut c) = rg.next_column().map_err(pq)? {
                if col < 2 {
                    let v: Vec<i32> = chunk
                        .iter()
                        .map(|&(i, k)| if col == 0 { i as i32 } else { k as i32 })
                        .collect();
                    c.typed::<Int32Type>()
                        .write_batch(&v, None, None)
                        .map_err(pq)?;
                } else {
                    let v: Vec<f64> = chunk
                        .iter()
                        .map(|&(i, k)| {
                            let tr = &self.trajectories[i];
                            match col {
                                2 => tr.t[k],
                                3..=5 => tr.xyz[k][col - 3],
                                _ => {
                                    let m = col - 6;
                                    tr.joints.get(k).map_or(Real::NAN, |j| j[m / DOF][m % DOF])
                                }
                            }
                        })
                        .collect();
                    c.typed::<DoubleType>()
                        .write_batch(&v, None, None)
                        .map_err(pq)?;
                }
                c.close().map_err(pq)?;
                col += 1;
            }
            rg.close().map_err(pq)?;
        }
        w.into_inner().map_err(pq)
    }

    /// Writes the CSV atomically.
    pub fn write_csv(&self, path: &Path) -> Result<()> {
        Ok(vservo_robot::io::write_atomic(
            path,
            self.to_csv()?.as_bytes(),
        )?)
    }

    /// Writes the Parquet file atomically.
    pub fn write_parquet(&self, path: &Path) -> Result<()> {
        Ok(vservo_robot::io::write_atomic(path, &self.to_parquet()?)?)
    }

    /// Writes by extension: `.parquet` (or `.pq`) as Parquet, anything else as CSV.
    pub fn write(&self, path: &Path) -> Result<()> {
        match path.extension().and_then(|e| e.to_str()) {
            Some("parquet" | "pq") => self.write_parquet(path),
            _ => self.write_csv(path),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small(joint_columns: bool) -> DatasetConfig {
        DatasetConfig {
            trajectories: 12,
            seed: 3,
            joint_columns,
            ..DatasetConfig::default()
        }
    }

    #[test]
    fn identical_bytes_for_one_and_two_threads() {
        let chain = Chain::er20_1780(0.104).unwrap();
        let cfg = small(true);
        let run = |threads| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let count = AtomicUsize::new(0);
            let d = pool
                .install(|| {
                    generate(&chain, &cfg, &|_| {
                        count.fetch_add(1, Ordering::Relaxed);
                    })
                })
                .unwrap();
            assert_eq!(count.load(Ordering::Relaxed), cfg.trajectories);
            (d.to_csv().unwrap(), d.to_parquet().unwrap())
        };
        let (c1, p1) = run(1);
        let (c2, p2) = run(2);
        assert!(c1 == c2, "CSV differs between 1 and 2 threads");
        assert!(p1 == p2, "Parquet differs between 1 and 2 threads");
        assert!(p1.starts_with(b"PAR1") && p1.ends_with(b"PAR1"));
        let header = c1.lines().nth(2).unwrap();
        assert!(header.starts_with("traj_id,step,t,x,y,z,q1,"));
        assert!(c1.lines().nth(1).unwrap().contains("\"speed_scale\""));
    }

    #[test]
    fn rows_are_a_control_period_apart_and_limits_hold() {
        let chain = Chain::er20_1780(0.104).unwrap();
        let d = generate(&chain, &small(true), &|_| {}).unwrap();
        for tr in &d.trajectories {
            for w in tr.t.windows(2) {
                assert!((w[1] - w[0] - 0.05).abs() < 1e-12);
            }
            for j in &tr.joints {
                for (k, l) in d.meta.planning_limits.iter().enumerate() {
                    assert!(j[0][k] >= l.min - 1e-9 && j[0][k] <= l.max + 1e-9);
                    assert!(j[1][k].abs() <= l.max_velocity * (1.0 + 1e-9));
                    assert!(j[2][k].abs() <= l.max_acceleration * (1.0 + 1e-9));
                }
            }
        }
        assert_eq!(
            d.meta.rows,
            d.trajectories.iter().map(|t| t.t.len()).sum::<usize>()
        );
        let bad = DatasetConfig {
            speed_scale: 0.0,
            ..DatasetConfig::default()
        };
        assert!(generate(&chain, &bad, &|_| {}).is_err());
    }
}
