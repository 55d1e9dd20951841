//! The trajectory dataset of the paper's §3.3.2: `N` random 3-5-3 trajectories, each timed by
//! PSO, sampled every `Δt = 0.0125 s` and kept every 4th sample, so rows are one control period
//! (0.05 s) apart, with the flange position from FK.
//!
//! Columns: `traj_id, step, t, x, y, z` (step = row index within the trajectory, `t = step · 4Δt`
//! in s, `x, y, z` the flange position in the base frame in m), optionally
//! `q1..q6, qd1..qd6, qdd1..qdd6` (rad, rad/s, rad/s²).
//!
//! # Files: the one contract between the planner and the predictors
//!
//! This module owns the schema, the writer and the reader ([`read`]), which `vservo-learn`
//! uses; nothing else parses these files.
//! - CSV: plain RFC 4180 CSV, the header row first, one row per sample, so `pandas.read_csv`,
//!   polars, DuckDB and `csv.DictReader` read it as it is. The metadata ([`DatasetMeta`]) sits
//!   beside it in `F.csv.json`. `t` is written from the step index (`0.15`, not
//!   `0.15000000000000002`): stored times are rounded to the nanosecond.
//! - Parquet: the same columns (`traj_id`, `step` INT32, the rest DOUBLE, uncompressed), the
//!   metadata JSON under the key-value key `vservo.dataset`.
//!
//! The reader checks what the predictors rely on and names the file, line (CSV) and column of
//! the first violation: the six position columns present, every value finite, and every
//! trajectory's steps consecutive (no gap, no duplicate).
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

/// Format tag in [`DatasetMeta::format`].
pub const FORMAT: &str = "vservo-plan dataset v1";

/// Key of the metadata JSON in the Parquet key-value metadata.
pub const PARQUET_META_KEY: &str = "vservo.dataset";

/// The position columns every reader needs, in file order.
pub const POSITION_COLUMNS: [&str; 6] = ["traj_id", "step", "t", "x", "y", "z"];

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

/// What the file's metadata records (JSON in Parquet key [`PARQUET_META_KEY`], or the CSV's
/// sidecar `F.csv.json`).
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
                rows.t.push(round_ns(t));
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
        format: FORMAT.into(),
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

/// `t` rounded to the nanosecond, so that `k · 0.05` is stored and printed as the decimal it
/// means (`0.15`, not `0.15000000000000002`).
#[must_use]
pub fn round_ns(t: Real) -> Real {
    (t * 1e9).round() / 1e9
}

/// The CSV's sidecar metadata file: `F.csv` → `F.csv.json`.
#[must_use]
pub fn sidecar_path(csv: &Path) -> std::path::PathBuf {
    let mut s = csv.as_os_str().to_owned();
    s.push(".json");
    s.into()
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

    /// The dataset as plain CSV: the header row, then one row per sample (shortest round-trip
    /// decimals). The metadata goes to the sidecar (see [`Dataset::write_csv`]).
    pub fn to_csv(&self) -> Result<String> {
        let joints = self.meta.config.joint_columns;
        let mut s = String::with_capacity(self.meta.rows * if joints { 400 } else { 80 });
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
                PARQUET_META_KEY.to_owned(),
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

    /// Writes the CSV and its sidecar `F.csv.json` (pretty metadata JSON), each atomically.
    pub fn write_csv(&self, path: &Path) -> Result<()> {
        vservo_io::write_atomic(path, self.to_csv()?.as_bytes())?;
        let meta = serde_json::to_string_pretty(&self.meta)?;
        Ok(vservo_io::write_atomic(
            &sidecar_path(path),
            meta.as_bytes(),
        )?)
    }

    /// Writes the Parquet file atomically.
    pub fn write_parquet(&self, path: &Path) -> Result<()> {
        Ok(vservo_io::write_atomic(path, &self.to_parquet()?)?)
    }

    /// Writes by extension: `.parquet` (or `.pq`) as Parquet, anything else as CSV.
    pub fn write(&self, path: &Path) -> Result<()> {
        match path.extension().and_then(|e| e.to_str()) {
            Some("parquet" | "pq") => self.write_parquet(path),
            _ => self.write_csv(path),
        }
    }
}

/// One trajectory as read back from a file: what the predictors use.
#[derive(Debug, Clone, PartialEq)]
pub struct PositionTrack {
    /// `traj_id` in the file.
    pub id: i64,
    /// Row times (s), in step order.
    pub t: Vec<Real>,
    /// Flange positions (m), in step order.
    pub xyz: Vec<[Real; 3]>,
}

/// A dataset file read back by [`read`].
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetFile {
    /// The metadata (Parquet key-value or CSV sidecar), when the file has it.
    pub meta: Option<DatasetMeta>,
    /// Trajectories in order of first appearance in the file.
    pub tracks: Vec<PositionTrack>,
}

impl DatasetFile {
    /// Total rows.
    #[must_use]
    pub fn rows(&self) -> usize {
        self.tracks.iter().map(|t| t.t.len()).sum()
    }
}

/// Reads a dataset by extension: `.parquet`/`.pq` as Parquet, anything else as CSV (module
/// doc). Extra columns (`q1…qdd6`) are ignored; CSV lines starting with `#` (files of earlier
/// versions) are skipped. A missing sidecar gives `meta: None`; a sidecar or Parquet
/// metadata that is not valid JSON is an error.
pub fn read(path: &Path) -> Result<DatasetFile> {
    match path.extension().and_then(|e| e.to_str()) {
        Some("parquet" | "pq") => read_parquet(path),
        _ => {
            let text = std::fs::read_to_string(path).map_err(|source| Error::ReadFile {
                path: path.to_path_buf(),
                source,
            })?;
            let mut file = parse_csv(&text, path)?;
            let side = sidecar_path(path);
            if let Ok(json) = std::fs::read_to_string(&side) {
                file.meta =
                    Some(serde_json::from_str(&json).map_err(|e| {
                        file_error(&side, None, format!("metadata is not valid: {e}"))
                    })?);
            }
            Ok(file)
        }
    }
}

fn file_error(path: &Path, line: Option<usize>, message: String) -> Error {
    Error::DatasetFile {
        path: path.to_path_buf(),
        line,
        message,
    }
}

/// One row as read: `(step, t, xyz)`.
type Row = (i64, Real, [Real; 3]);

/// Collects rows per trajectory and checks steps once all are in.
struct TrackBuilder {
    rows: Vec<(i64, Vec<Row>)>,
    index: std::collections::HashMap<i64, usize>,
}

impl TrackBuilder {
    fn new() -> Self {
        Self {
            rows: Vec::new(),
            index: std::collections::HashMap::new(),
        }
    }

    fn push(&mut self, id: i64, step: i64, t: Real, p: [Real; 3]) {
        let rows = &mut self.rows;
        let k = *self.index.entry(id).or_insert_with(|| {
            rows.push((id, Vec::new()));
            rows.len() - 1
        });
        self.rows[k].1.push((step, t, p));
    }

    fn finish(self, path: &Path, meta: Option<DatasetMeta>) -> Result<DatasetFile> {
        if self.rows.is_empty() {
            return Err(file_error(path, None, "no rows".into()));
        }
        let mut tracks = Vec::with_capacity(self.rows.len());
        for (id, mut rows) in self.rows {
            rows.sort_by_key(|r| r.0);
            if let Some(w) = rows.windows(2).find(|w| w[1].0 != w[0].0 + 1) {
                let what = if w[1].0 == w[0].0 {
                    "is duplicated"
                } else {
                    "is missing (a gap)"
                };
                let step = if w[1].0 == w[0].0 { w[0].0 } else { w[0].0 + 1 };
                return Err(file_error(
                    path,
                    None,
                    format!("trajectory {id}: step {step} {what}"),
                ));
            }
            tracks.push(PositionTrack {
                id,
                t: rows.iter().map(|r| r.1).collect(),
                xyz: rows.iter().map(|r| r.2).collect(),
            });
        }
        Ok(DatasetFile { meta, tracks })
    }
}

/// Parses dataset CSV text (module doc); `path` is only used in error messages.
pub fn parse_csv(text: &str, path: &Path) -> Result<DatasetFile> {
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim_start().starts_with('#') && !l.trim().is_empty());
    let (hl, header) = lines
        .next()
        .ok_or_else(|| file_error(path, Some(1), "no header row".into()))?;
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    let mut idx = [0usize; 6];
    for (slot, name) in idx.iter_mut().zip(POSITION_COLUMNS) {
        *slot = cols.iter().position(|c| *c == name).ok_or_else(|| {
            file_error(
                path,
                Some(hl + 1),
                format!("missing column `{name}` in header `{header}`"),
            )
        })?;
    }
    let mut b = TrackBuilder::new();
    for (ln, line) in lines {
        let line_no = Some(ln + 1);
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        if f.len() != cols.len() {
            return Err(file_error(
                path,
                line_no,
                format!("expected {} fields, got {}", cols.len(), f.len()),
            ));
        }
        let int = |i: usize| -> Result<i64> {
            let s = f[idx[i]];
            s.parse::<i64>().map_err(|e| {
                file_error(
                    path,
                    line_no,
                    format!("column {}: `{s}`: {e}", cols[idx[i]]),
                )
            })
        };
        let num = |i: usize| -> Result<Real> {
            let s = f[idx[i]];
            let v = s.parse::<Real>().map_err(|e| {
                file_error(
                    path,
                    line_no,
                    format!("column {}: `{s}`: {e}", cols[idx[i]]),
                )
            })?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(file_error(
                    path,
                    line_no,
                    format!("column {}: non-finite {v}", cols[idx[i]]),
                ))
            }
        };
        b.push(int(0)?, int(1)?, num(2)?, [num(3)?, num(4)?, num(5)?]);
    }
    b.finish(path, None)
}

/// Reads the Parquet variant (uncompressed pages only: the `parquet` crate is built without
/// codecs, matching the writer). `traj_id`/`step` may be INT32 or INT64, the rest FLOAT or
/// DOUBLE.
pub fn read_parquet(path: &Path) -> Result<DatasetFile> {
    use parquet::file::reader::{FileReader, SerializedFileReader};
    use parquet::record::Field;
    let perr = |msg: String| file_error(path, None, msg);
    let file = std::fs::File::open(path).map_err(|source| Error::ReadFile {
        path: path.to_path_buf(),
        source,
    })?;
    let reader = SerializedFileReader::new(file).map_err(|e| perr(e.to_string()))?;
    let meta = match reader
        .metadata()
        .file_metadata()
        .key_value_metadata()
        .and_then(|kv| kv.iter().find(|k| k.key == PARQUET_META_KEY))
        .and_then(|k| k.value.as_deref())
    {
        Some(json) => Some(
            serde_json::from_str(json)
                .map_err(|e| perr(format!("metadata `{PARQUET_META_KEY}` is not valid: {e}")))?,
        ),
        None => None,
    };
    let iter = reader.get_row_iter(None).map_err(|e| perr(e.to_string()))?;
    let mut b = TrackBuilder::new();
    for (r, row) in iter.enumerate() {
        let row = row.map_err(|e| perr(format!("row {r}: {e}")))?;
        let mut v = [Real::NAN; 6];
        let mut seen = [false; 6];
        for (name, field) in row.get_column_iter() {
            let Some(k) = POSITION_COLUMNS.iter().position(|c| c == name) else {
                continue;
            };
            v[k] = match (k, field) {
                (0 | 1, Field::Int(a)) => Real::from(*a),
                (0 | 1, Field::Long(a)) => *a as Real,
                (2.., Field::Float(a)) => Real::from(*a),
                (2.., Field::Double(a)) => *a,
                (_, other) => {
                    return Err(perr(format!("row {r}: column {name}: unsupported {other}")));
                }
            };
            seen[k] = true;
        }
        if let Some(k) = seen.iter().position(|s| !s) {
            return Err(perr(format!("missing column `{}`", POSITION_COLUMNS[k])));
        }
        if let Some(k) = (2..6).find(|&k| !v[k].is_finite()) {
            return Err(perr(format!(
                "row {r}: column {}: non-finite {}",
                POSITION_COLUMNS[k], v[k]
            )));
        }
        b.push(v[0] as i64, v[1] as i64, v[2], [v[3], v[4], v[5]]);
    }
    b.finish(path, meta)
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
        let header = c1.lines().next().unwrap();
        assert!(header.starts_with("traj_id,step,t,x,y,z,q1,"));
    }

    /// A plain CSV reader (split on commas, the first line is the header) and the `parquet`
    /// crate's own row reader see the columns and the exact row count; times read as the
    /// decimals they mean; our reader gives back the same trajectories and the metadata.
    #[test]
    fn files_open_in_plain_readers_and_read_back() {
        let chain = Chain::er20_1780(0.104).unwrap();
        let d = generate(&chain, &small(false), &|_| {}).unwrap();
        let dir = std::env::temp_dir().join(format!("vservo-plan-ds-{}", std::process::id()));
        let csv = dir.join("d.csv");
        let pq = dir.join("d.parquet");
        d.write(&csv).unwrap();
        d.write(&pq).unwrap();

        let text = std::fs::read_to_string(&csv).unwrap();
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        assert_eq!(header, POSITION_COLUMNS);
        let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
        assert_eq!(rows.len(), d.meta.rows);
        assert!(rows.iter().all(|r| r.len() == 6));
        assert_eq!(rows[3][2], "0.15", "t is written from the step index");
        assert!(
            rows.iter().all(|r| r[2].len() <= 12),
            "no long binary tails"
        );
        let side: DatasetMeta =
            serde_json::from_str(&std::fs::read_to_string(sidecar_path(&csv)).unwrap()).unwrap();
        assert_eq!(side, d.meta);

        use parquet::file::reader::{FileReader, SerializedFileReader};
        let r = SerializedFileReader::new(std::fs::File::open(&pq).unwrap()).unwrap();
        let fields: Vec<String> = r
            .metadata()
            .file_metadata()
            .schema_descr()
            .columns()
            .iter()
            .map(|c| c.name().to_owned())
            .collect();
        assert_eq!(fields, POSITION_COLUMNS);
        assert_eq!(
            r.metadata().file_metadata().num_rows() as usize,
            d.meta.rows
        );
        assert_eq!(r.get_row_iter(None).unwrap().count(), d.meta.rows);

        for f in [read(&csv).unwrap(), read(&pq).unwrap()] {
            assert_eq!(f.meta.as_ref(), Some(&d.meta));
            assert_eq!(f.rows(), d.meta.rows);
            assert_eq!(f.tracks.len(), d.trajectories.len());
            for (a, b) in f.tracks.iter().zip(&d.trajectories) {
                assert_eq!(a.t, b.t);
                assert_eq!(a.xyz, b.xyz);
            }
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn reader_names_gaps_duplicates_and_non_finite_values() {
        let p = Path::new("d.csv");
        let e = parse_csv("traj_id,step,t,x,y\n", p)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("d.csv:1") && e.contains("missing column `z`"),
            "{e}"
        );
        let e = parse_csv("traj_id,step,t,x,y,z\n0,0,0,1,zz,3\n", p)
            .unwrap_err()
            .to_string();
        assert!(e.contains("d.csv:2") && e.contains("column y"), "{e}");
        let e = parse_csv("traj_id,step,t,x,y,z\n0,0,0,1,NaN,3\n", p)
            .unwrap_err()
            .to_string();
        assert!(e.contains("d.csv:2") && e.contains("non-finite"), "{e}");
        let e = parse_csv("traj_id,step,t,x,y,z\n4,0,0,1,1,1\n4,2,0.1,1,1,1\n", p)
            .unwrap_err()
            .to_string();
        assert!(e.contains("trajectory 4: step 1 is missing"), "{e}");
        let e = parse_csv("traj_id,step,t,x,y,z\n4,0,0,1,1,1\n4,0,0.1,1,1,1\n", p)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("step 0 is duplicated") && !e.contains(":0:"),
            "{e}"
        );
        // Rows in any order, extra columns and old `#` lines are fine.
        let f = parse_csv(
            "# old\ntraj_id,step,t,x,y,z,q1\n1,1,0.05,1,2,3,9\n1,0,0,0,0,0,9\n0,0,0,5,5,5,9\n",
            p,
        )
        .unwrap();
        assert_eq!(f.tracks[0].id, 1);
        assert_eq!(f.tracks[0].xyz, vec![[0.0; 3], [1.0, 2.0, 3.0]]);
        assert_eq!(f.rows(), 3);
    }

    /// Parquet with the given (traj_id, step, value) rows; t, x, y, z all equal `value`.
    fn parquet_of(rows: &[(i32, i32, f64)]) -> Vec<u8> {
        use parquet::data_type::{DoubleType, Int32Type};
        use parquet::file::properties::WriterProperties;
        use parquet::file::writer::SerializedFileWriter;
        use std::sync::Arc;
        let schema = "message m { REQUIRED INT32 traj_id; REQUIRED INT32 step; \
                      REQUIRED DOUBLE t; REQUIRED DOUBLE x; REQUIRED DOUBLE y; REQUIRED DOUBLE z; }";
        let schema = Arc::new(parquet::schema::parser::parse_message_type(schema).unwrap());
        let props = Arc::new(WriterProperties::builder().build());
        let mut w = SerializedFileWriter::new(Vec::new(), schema, props).unwrap();
        let mut rg = w.next_row_group().unwrap();
        let mut col = 0;
        while let Some(mut c) = rg.next_column().unwrap() {
            match col {
                0 | 1 => {
                    let v: Vec<i32> = rows
                        .iter()
                        .map(|r| if col == 0 { r.0 } else { r.1 })
                        .collect();
                    c.typed::<Int32Type>().write_batch(&v, None, None)
                }
                _ => {
                    let v: Vec<f64> = rows.iter().map(|r| r.2).collect();
                    c.typed::<DoubleType>().write_batch(&v, None, None)
                }
            }
            .unwrap();
            c.close().unwrap();
            col += 1;
        }
        rg.close().unwrap();
        w.into_inner().unwrap()
    }

    #[test]
    fn parquet_reader_checks_values_and_steps() {
        let dir = std::env::temp_dir().join(format!("vservo-plan-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let pq = dir.join("bad.parquet");
        let check = |rows: &[(i32, i32, f64)], want: &str| {
            std::fs::write(&pq, parquet_of(rows)).unwrap();
            let e = read(&pq).unwrap_err().to_string();
            assert!(e.contains(want) && e.contains("bad.parquet"), "{e}");
        };
        check(
            &[(0, 0, 0.0), (0, 1, f64::NAN)],
            "row 1: column t: non-finite NaN",
        );
        check(
            &[(3, 0, 0.0), (3, 1, 0.1), (3, 3, 0.2)],
            "trajectory 3: step 2 is missing",
        );
        check(
            &[(3, 0, 0.0), (3, 0, 0.1)],
            "trajectory 3: step 0 is duplicated",
        );
        std::fs::write(&pq, parquet_of(&[(1, 1, 0.5), (0, 0, 0.0), (1, 0, 0.25)])).unwrap();
        let f = read(&pq).unwrap();
        assert_eq!(f.meta, None);
        assert_eq!(f.tracks[0].id, 1);
        assert_eq!(f.tracks[0].t, vec![0.25, 0.5]);
        std::fs::remove_dir_all(&dir).unwrap();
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
