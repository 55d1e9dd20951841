//! Trajectory datasets, split by trajectory, windowing and standardisation.
//!
//! Input files are the plan crate's dataset: CSV with header `traj_id,step,t,x,y,z` (extra
//! columns such as `q1…qdd6` are ignored; lines starting with `#` are metadata) or Parquet
//! with the same columns (uncompressed; `traj_id`/`step` INT32 or INT64, the rest DOUBLE).
//! Positions are in metres; metrics report millimetres.
//!
//! Protocol (the paper gives none):
//! - split by trajectory, 70/10/20 by default, seeded ([`split_by_trajectory`]); never by row;
//! - a sample is anchored at step `t`: the history `p(t−W+1) … p(t)` (optionally with Gaussian
//!   measurement noise of σ mm) and the clean future `p(t+1) … p(t+H)`;
//! - network inputs per history step are the standardised offset from the anchor
//!   `(p − p(t))/σ_rel` (3 features) preceded, when `absolute_inputs` is on (default), by the
//!   standardised absolute position `(p − μ_p)/σ_p` (6 features in all);
//! - targets are `d_h = p(t+h) − p(t)` (default) or `p(t+h)` ([`TargetKind`]), standardised
//!   per horizon and axis: `(d_h − μ_h)/σ_h`. All statistics are fitted on train windows only
//!   and stored with the model ([`Standardizer`]).

use std::path::Path;

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result, io_err};

/// One trajectory: sample times (s) and end-effector positions (m).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    /// `traj_id` in the file.
    pub id: i64,
    /// Sample times, s.
    pub t: Vec<f64>,
    /// Positions `[x, y, z]`, m.
    pub p: Vec<[f64; 3]>,
}

/// A set of trajectories.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Dataset {
    /// Trajectories in file order of first appearance.
    pub trajectories: Vec<Trajectory>,
}

impl Dataset {
    /// Control period estimated as the median sample spacing, s (0.05 for the plan crate).
    #[must_use]
    pub fn median_dt(&self) -> Option<f64> {
        let mut d: Vec<f64> = self
            .trajectories
            .iter()
            .flat_map(|tr| tr.t.windows(2).map(|w| w[1] - w[0]))
            .filter(|v| v.is_finite() && *v > 0.0)
            .collect();
        if d.is_empty() {
            return None;
        }
        d.sort_by(f64::total_cmp);
        Some(d[d.len() / 2])
    }

    /// Total number of rows.
    #[must_use]
    pub fn rows(&self) -> usize {
        self.trajectories.iter().map(|t| t.p.len()).sum()
    }
}

/// Load a dataset by extension: `.parquet`/`.pq` as Parquet, anything else as CSV.
pub fn load_dataset(path: &Path) -> Result<Dataset> {
    match path.extension().and_then(|e| e.to_str()) {
        Some("parquet" | "pq") => load_parquet(path),
        _ => {
            let text = std::fs::read_to_string(path).map_err(io_err(path))?;
            parse_csv(&text, path)
        }
    }
}

struct Builder {
    trajectories: Vec<Trajectory>,
    rows: Vec<Vec<(i64, f64, [f64; 3])>>,
    index: std::collections::HashMap<i64, usize>,
}

impl Builder {
    fn new() -> Self {
        Self {
            trajectories: Vec::new(),
            rows: Vec::new(),
            index: std::collections::HashMap::new(),
        }
    }
    fn push(&mut self, id: i64, step: i64, t: f64, p: [f64; 3]) {
        let k = *self.index.entry(id).or_insert_with(|| {
            self.rows.push(Vec::new());
            self.rows.len() - 1
        });
        self.rows[k].push((step, t, p));
        if self.trajectories.len() < self.rows.len() {
            self.trajectories.push(Trajectory {
                id,
                t: Vec::new(),
                p: Vec::new(),
            });
        }
    }
    fn finish(mut self, path: &Path) -> Result<Dataset> {
        for (tr, mut rows) in self.trajectories.iter_mut().zip(self.rows) {
            rows.sort_by_key(|r| r.0);
            if rows.windows(2).any(|w| w[0].0 == w[1].0) {
                return Err(Error::Parse {
                    path: path.to_path_buf(),
                    line: 0,
                    msg: format!("trajectory {} has a duplicated step", tr.id),
                });
            }
            tr.t = rows.iter().map(|r| r.1).collect();
            tr.p = rows.iter().map(|r| r.2).collect();
        }
        if self.trajectories.is_empty() {
            return Err(Error::Dataset(format!("{}: no rows", path.display())));
        }
        Ok(Dataset {
            trajectories: self.trajectories,
        })
    }
}

/// Parse CSV text (see the module doc); `path` is only used in error messages.
pub fn parse_csv(text: &str, path: &Path) -> Result<Dataset> {
    let perr = |line: usize, msg: String| Error::Parse {
        path: path.to_path_buf(),
        line,
        msg,
    };
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim_start().starts_with('#') && !l.trim().is_empty());
    let (hl, header) = lines.next().ok_or_else(|| perr(1, "no header".into()))?;
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    let find = |name: &str| {
        cols.iter().position(|c| *c == name).ok_or_else(|| {
            perr(
                hl + 1,
                format!("missing column `{name}` in header `{header}`"),
            )
        })
    };
    let idx = [
        find("traj_id")?,
        find("step")?,
        find("t")?,
        find("x")?,
        find("y")?,
        find("z")?,
    ];
    let mut b = Builder::new();
    for (ln, line) in lines {
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let get = |i: usize| {
            f.get(idx[i]).copied().ok_or_else(|| {
                perr(
                    ln + 1,
                    format!("expected {} fields, got {}", cols.len(), f.len()),
                )
            })
        };
        let int = |i: usize| -> Result<i64> {
            let s = get(i)?;
            s.parse::<i64>()
                .map_err(|e| perr(ln + 1, format!("column {}: `{s}`: {e}", cols[idx[i]])))
        };
        let num = |i: usize| -> Result<f64> {
            let s = get(i)?;
            let v = s
                .parse::<f64>()
                .map_err(|e| perr(ln + 1, format!("column {}: `{s}`: {e}", cols[idx[i]])))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(perr(
                    ln + 1,
                    format!("column {}: non-finite {v}", cols[idx[i]]),
                ))
            }
        };
        b.push(int(0)?, int(1)?, num(2)?, [num(3)?, num(4)?, num(5)?]);
    }
    b.finish(path)
}

/// Load the Parquet variant (uncompressed pages only: the `parquet` crate is built without
/// codecs, matching the plan crate's writer).
pub fn load_parquet(path: &Path) -> Result<Dataset> {
    use parquet::file::reader::{FileReader, SerializedFileReader};
    use parquet::record::Field;
    let perr = |msg: String| Error::Parse {
        path: path.to_path_buf(),
        line: 0,
        msg,
    };
    let file = std::fs::File::open(path).map_err(io_err(path))?;
    let reader = SerializedFileReader::new(file).map_err(|e| perr(e.to_string()))?;
    let iter = reader.get_row_iter(None).map_err(|e| perr(e.to_string()))?;
    let mut b = Builder::new();
    for (r, row) in iter.enumerate() {
        let row = row.map_err(|e| perr(format!("row {r}: {e}")))?;
        let mut v = [f64::NAN; 6];
        let mut seen = [false; 6];
        for (name, field) in row.get_column_iter() {
            let k = match name.as_str() {
                "traj_id" => 0,
                "step" => 1,
                "t" => 2,
                "x" => 3,
                "y" => 4,
                "z" => 5,
                _ => continue,
            };
            v[k] = match field {
                Field::Int(a) => f64::from(*a),
                Field::Long(a) => *a as f64,
                Field::Float(a) => f64::from(*a),
                Field::Double(a) => *a,
                other => return Err(perr(format!("row {r}: column {name}: unsupported {other}"))),
            };
            seen[k] = true;
        }
        if let Some(k) = seen.iter().position(|s| !s) {
            let names = ["traj_id", "step", "t", "x", "y", "z"];
            return Err(perr(format!("missing column `{}`", names[k])));
        }
        b.push(v[0] as i64, v[1] as i64, v[2], [v[3], v[4], v[5]]);
    }
    b.finish(path)
}

/// Fractions of a by-trajectory split; the rest is test.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SplitConfig {
    /// Train fraction (default 0.7).
    pub train: f64,
    /// Validation fraction (default 0.1).
    pub val: f64,
    /// Shuffle seed (default 0).
    pub seed: u64,
}

impl Default for SplitConfig {
    fn default() -> Self {
        Self {
            train: 0.7,
            val: 0.1,
            seed: 0,
        }
    }
}

/// Trajectory indices (into [`Dataset::trajectories`]) of each part; saved with every model.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Split {
    /// Training trajectories.
    pub train: Vec<usize>,
    /// Validation trajectories (early stopping, baseline tuning).
    pub val: Vec<usize>,
    /// Test trajectories (reported numbers only).
    pub test: Vec<usize>,
}

/// Seeded by-trajectory split of `n` trajectories; each part gets at least one.
pub fn split_by_trajectory(n: usize, cfg: &SplitConfig) -> Result<Split> {
    let ok = |f: f64| (0.0..1.0).contains(&f) && f.is_finite();
    if !ok(cfg.train) || !ok(cfg.val) || cfg.train + cfg.val >= 1.0 || cfg.train <= 0.0 {
        return Err(Error::InvalidConfig {
            field: "split",
            value: format!("{}/{}", cfg.train, cfg.val),
            expected: "train > 0, val >= 0, train + val < 1",
        });
    }
    if n < 3 {
        return Err(Error::Dataset(format!(
            "{n} trajectories; a split needs >= 3"
        )));
    }
    let mut idx: Vec<usize> = (0..n).collect();
    idx.shuffle(&mut ChaCha8Rng::seed_from_u64(cfg.seed));
    let n_train = ((cfg.train * n as f64).round() as usize).clamp(1, n - 2);
    let n_val = ((cfg.val * n as f64).round() as usize).clamp(1, n - 1 - n_train);
    let mut train = idx[..n_train].to_vec();
    let mut val = idx[n_train..n_train + n_val].to_vec();
    let mut test = idx[n_train + n_val..].to_vec();
    train.sort_unstable();
    val.sort_unstable();
    test.sort_unstable();
    Ok(Split { train, val, test })
}

/// What the network predicts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TargetKind {
    /// `p(t+h) − p(t)` (default).
    #[default]
    Displacement,
    /// `p(t+h)` (paper-faithful).
    Absolute,
}

/// How "near a via point" is decided for the via/segment error split. The dataset has no
/// via flag, so the default is a kinematic rule.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ViaRule {
    /// A step is near a via if it lies within `radius` steps of an interior local minimum of
    /// the Cartesian speed `|p(k+1) − p(k−1)|/(2Δt)` that is below `rel_speed` × the
    /// trajectory's peak speed (3-5-3 segments slow down at the via points).
    SpeedMinimum {
        /// Half-width of the "near" zone, steps (default 3 = 0.15 s).
        radius: usize,
        /// Speed threshold relative to the peak, in (0, 1] (default 0.6).
        rel_speed: f64,
    },
    /// Known via steps per trajectory id (e.g. recorded by the planner), with a radius.
    Steps {
        /// `(traj_id, via step indices)`.
        vias: Vec<(i64, Vec<usize>)>,
        /// Half-width, steps.
        radius: usize,
    },
}

impl Default for ViaRule {
    fn default() -> Self {
        Self::SpeedMinimum {
            radius: 3,
            rel_speed: 0.6,
        }
    }
}

impl ViaRule {
    /// Per-step "near via" flags of one trajectory.
    #[must_use]
    pub fn flags(&self, tr: &Trajectory) -> Vec<bool> {
        let n = tr.p.len();
        let mut near = vec![false; n];
        let mark = |near: &mut Vec<bool>, k: usize, r: usize| {
            for f in near
                .iter_mut()
                .take((k + r + 1).min(n))
                .skip(k.saturating_sub(r))
            {
                *f = true;
            }
        };
        match self {
            Self::SpeedMinimum { radius, rel_speed } => {
                if n < 3 {
                    return near;
                }
                let speed: Vec<f64> = (1..n - 1).map(|k| dist(tr.p[k + 1], tr.p[k - 1])).collect();
                let peak = speed.iter().copied().fold(0.0, f64::max);
                for j in 1..speed.len().saturating_sub(1) {
                    if speed[j] <= speed[j - 1]
                        && speed[j] < speed[j + 1]
                        && speed[j] < rel_speed * peak
                    {
                        mark(&mut near, j + 1, *radius);
                    }
                }
            }
            Self::Steps { vias, radius } => {
                if let Some((_, steps)) = vias.iter().find(|(id, _)| *id == tr.id) {
                    for &k in steps {
                        mark(&mut near, k, *radius);
                    }
                }
            }
        }
        near
    }
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Windowing and target options.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DataConfig {
    /// History length `W`, samples (default 10).
    pub window: usize,
    /// Horizons `1…H` control periods (default 10 = 0.5 s at 0.05 s).
    pub horizon: usize,
    /// Target kind (default displacement).
    pub target: TargetKind,
    /// Std of Gaussian noise added to observed history positions, mm (default 0).
    pub noise_mm: f64,
    /// Anchor stride for training windows, samples (default 1; val/test always use 1).
    pub train_stride: usize,
    /// Split fractions and seed.
    pub split: SplitConfig,
    /// Near-via rule for the error split.
    pub via: ViaRule,
    /// Seed of the measurement noise (default 7).
    pub noise_seed: u64,
    /// Feed absolute positions besides anchor offsets (default true).
    pub absolute_inputs: bool,
}

impl Default for DataConfig {
    fn default() -> Self {
        Self {
            window: 10,
            horizon: 10,
            target: TargetKind::Displacement,
            noise_mm: 0.0,
            train_stride: 1,
            split: SplitConfig::default(),
            via: ViaRule::default(),
            noise_seed: 7,
            absolute_inputs: true,
        }
    }
}

impl DataConfig {
    /// Input features per history step: 6, or 3 without absolute inputs.
    #[must_use]
    pub fn d_input(&self) -> usize {
        if self.absolute_inputs { 6 } else { 3 }
    }

    /// Range checks: `W ≥ 3` (the constant-acceleration baseline needs 3), `H ≥ 1`,
    /// stride ≥ 1, noise ≥ 0.
    pub fn validate(&self) -> Result<()> {
        let bad = |field, value: String, expected| Error::InvalidConfig {
            field,
            value,
            expected,
        };
        if self.window < 3 {
            return Err(bad("window", self.window.to_string(), ">= 3"));
        }
        if self.horizon == 0 {
            return Err(bad("horizon", "0".into(), ">= 1"));
        }
        if self.train_stride == 0 {
            return Err(bad("train_stride", "0".into(), ">= 1"));
        }
        if !(self.noise_mm >= 0.0 && self.noise_mm.is_finite()) {
            return Err(bad("noise_mm", self.noise_mm.to_string(), ">= 0"));
        }
        Ok(())
    }
}

/// Per-axis standardisation fitted on training windows.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Standardizer {
    /// Position mean μ_p, m.
    pub pos_mean: [f64; 3],
    /// Position std σ_p, m.
    pub pos_std: [f64; 3],
    /// Std of history offsets from the anchor σ_rel, m.
    pub rel_std: [f64; 3],
    /// Target mean per horizon μ_h, m (`[H][3]`).
    pub target_mean: Vec<[f64; 3]>,
    /// Target std per horizon σ_h, m (`[H][3]`).
    pub target_std: Vec<[f64; 3]>,
    /// Target kind the target statistics refer to.
    pub target: TargetKind,
    /// Whether inputs include absolute positions.
    pub absolute_inputs: bool,
}

/// Windows of one split part. Flat row-major arrays; `N` windows.
#[derive(Clone, Debug, Default)]
pub struct WindowSet {
    /// `W`.
    pub window: usize,
    /// `H`.
    pub horizon: usize,
    /// Observed (possibly noisy) history, `[N][W]` positions, m; the last one is the anchor.
    pub hist: Vec<[f64; 3]>,
    /// Clean future positions, `[N][H]`, m.
    pub future: Vec<[f64; 3]>,
    /// Near-via flag of each future step, `[N][H]`.
    pub near_via: Vec<bool>,
    /// Trajectory index (into the dataset) of each window, `[N]`.
    pub traj: Vec<usize>,
    /// Anchor step `t` of each window, `[N]`.
    pub step: Vec<usize>,
}

/// At most `max` indices of `0..n`, evenly spaced (all of them when `max` is `None` or ≥ `n`).
#[must_use]
pub fn evenly_spaced(n: usize, max: Option<usize>) -> Vec<usize> {
    match max {
        Some(m) if m < n => (0..m).map(|i| i * n / m.max(1)).collect(),
        _ => (0..n).collect(),
    }
}

impl WindowSet {
    /// The windows at `idx`, in that order.
    #[must_use]
    pub fn subset(&self, idx: &[usize]) -> WindowSet {
        let mut out = WindowSet {
            window: self.window,
            horizon: self.horizon,
            ..WindowSet::default()
        };
        for &i in idx {
            out.hist.extend_from_slice(self.history(i));
            out.future.extend_from_slice(self.future_of(i));
            out.near_via
                .extend_from_slice(&self.near_via[i * self.horizon..(i + 1) * self.horizon]);
            out.traj.push(self.traj[i]);
            out.step.push(self.step[i]);
        }
        out
    }

    /// Number of windows `N`.
    #[must_use]
    pub fn len(&self) -> usize {
        self.traj.len()
    }

    /// Whether there are no windows.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.traj.is_empty()
    }

    /// History of window `i`, `[W]`.
    #[must_use]
    pub fn history(&self, i: usize) -> &[[f64; 3]] {
        &self.hist[i * self.window..(i + 1) * self.window]
    }

    /// Anchor `p(t)` of window `i` (observed).
    #[must_use]
    pub fn anchor(&self, i: usize) -> [f64; 3] {
        self.hist[(i + 1) * self.window - 1]
    }

    /// Clean future of window `i`, `[H]`.
    #[must_use]
    pub fn future_of(&self, i: usize) -> &[[f64; 3]] {
        &self.future[i * self.horizon..(i + 1) * self.horizon]
    }

    /// Cut windows from the listed trajectories with anchor stride `stride`.
    pub fn build(
        ds: &Dataset,
        trajs: &[usize],
        cfg: &DataConfig,
        stride: usize,
        noise_seed: u64,
    ) -> Result<Self> {
        let (w, h) = (cfg.window, cfg.horizon);
        let mut out = Self {
            window: w,
            horizon: h,
            ..Self::default()
        };
        let sigma = cfg.noise_mm * 1e-3;
        for &ti in trajs {
            let tr = ds.trajectories.get(ti).ok_or_else(|| {
                Error::Dataset(format!(
                    "trajectory index {ti} out of range {}",
                    ds.trajectories.len()
                ))
            })?;
            let n = tr.p.len();
            if n < w + h {
                continue;
            }
            let mut rng = ChaCha8Rng::seed_from_u64(
                noise_seed ^ (ti as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
            );
            let observed: Vec<[f64; 3]> = if sigma > 0.0 {
                tr.p.iter()
                    .map(|p| p.map(|v| v + sigma * gaussian(&mut rng)))
                    .collect()
            } else {
                tr.p.clone()
            };
            let flags = cfg.via.flags(tr);
            let mut t = w - 1;
            while t + h < n {
                out.hist.extend_from_slice(&observed[t + 1 - w..=t]);
                out.future.extend_from_slice(&tr.p[t + 1..=t + h]);
                out.near_via.extend_from_slice(&flags[t + 1..=t + h]);
                out.traj.push(ti);
                out.step.push(t);
                t += stride;
            }
        }
        Ok(out)
    }

    /// Target of window `i`, horizon `k` (0-based), in metres.
    #[must_use]
    pub fn raw_target(&self, i: usize, k: usize, kind: TargetKind) -> [f64; 3] {
        let f = self.future[i * self.horizon + k];
        match kind {
            TargetKind::Absolute => f,
            TargetKind::Displacement => {
                let a = self.anchor(i);
                [f[0] - a[0], f[1] - a[1], f[2] - a[2]]
            }
        }
    }
}

fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    // Box–Muller.
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn mean_std(vals: impl Iterator<Item = [f64; 3]>) -> ([f64; 3], [f64; 3]) {
    let mut n = 0.0;
    let mut s = [0.0; 3];
    let mut s2 = [0.0; 3];
    for v in vals {
        n += 1.0;
        for a in 0..3 {
            s[a] += v[a];
            s2[a] += v[a] * v[a];
        }
    }
    let n = f64::max(n, 1.0);
    let mean = s.map(|v| v / n);
    let std = [0, 1, 2].map(|a| {
        let var = (s2[a] / n - mean[a] * mean[a]).max(0.0);
        // Floor keeps a constant axis from dividing by zero (1 µm).
        var.sqrt().max(1e-6)
    });
    (mean, std)
}

impl Standardizer {
    /// Fit on training windows.
    pub fn fit(train: &WindowSet, kind: TargetKind, absolute_inputs: bool) -> Result<Self> {
        if train.is_empty() {
            return Err(Error::Dataset(
                "no training windows (trajectories shorter than W + H?)".into(),
            ));
        }
        let (pos_mean, pos_std) = mean_std(train.hist.iter().copied());
        let (_, rel_std) = mean_std((0..train.len()).flat_map(|i| {
            let a = train.anchor(i);
            train
                .history(i)
                .iter()
                .map(move |p| [p[0] - a[0], p[1] - a[1], p[2] - a[2]])
        }));
        let mut target_mean = Vec::with_capacity(train.horizon);
        let mut target_std = Vec::with_capacity(train.horizon);
        for k in 0..train.horizon {
            let (m, s) = mean_std((0..train.len()).map(|i| train.raw_target(i, k, kind)));
            target_mean.push(m);
            target_std.push(s);
        }
        Ok(Self {
            pos_mean,
            pos_std,
            rel_std,
            target_mean,
            target_std,
            target: kind,
            absolute_inputs,
        })
    }

    /// Input features per step (6 or 3).
    #[must_use]
    pub fn d_input(&self) -> usize {
        if self.absolute_inputs { 6 } else { 3 }
    }

    /// Network inputs for all windows: `[N, W, d_input]` flattened.
    #[must_use]
    pub fn inputs(&self, ws: &WindowSet) -> Vec<f32> {
        let mut out = Vec::with_capacity(ws.len() * ws.window * self.d_input());
        for i in 0..ws.len() {
            let a = ws.anchor(i);
            for p in ws.history(i) {
                let z = [0, 1, 2].map(|ax| (p[ax] - self.pos_mean[ax]) / self.pos_std[ax]);
                let r = [0, 1, 2].map(|ax| (p[ax] - a[ax]) / self.rel_std[ax]);
                if self.absolute_inputs {
                    out.extend(z.map(|v| v as f32));
                }
                out.extend(r.map(|v| v as f32));
            }
        }
        out
    }

    /// Standardised targets: `[N, H, 3]` flattened.
    #[must_use]
    pub fn targets(&self, ws: &WindowSet) -> Vec<f32> {
        let mut out = Vec::with_capacity(ws.len() * ws.horizon * 3);
        for i in 0..ws.len() {
            for k in 0..ws.horizon {
                let r = ws.raw_target(i, k, self.target);
                let z =
                    [0, 1, 2].map(|ax| (r[ax] - self.target_mean[k][ax]) / self.target_std[k][ax]);
                out.extend(z.map(|v| v as f32));
            }
        }
        out
    }

    /// Standardised target value → absolute position (m) for window anchor `anchor`.
    #[must_use]
    pub fn to_position(&self, z: [f64; 3], k: usize, anchor: [f64; 3]) -> [f64; 3] {
        let v = [0, 1, 2].map(|a| z[a] * self.target_std[k][a] + self.target_mean[k][a]);
        match self.target {
            TargetKind::Absolute => v,
            TargetKind::Displacement => [anchor[0] + v[0], anchor[1] + v[1], anchor[2] + v[2]],
        }
    }

    /// Absolute position (m) → standardised target units.
    #[must_use]
    pub fn to_standard(&self, p: [f64; 3], k: usize, anchor: [f64; 3]) -> [f64; 3] {
        let r = match self.target {
            TargetKind::Absolute => p,
            TargetKind::Displacement => [p[0] - anchor[0], p[1] - anchor[1], p[2] - anchor[2]],
        };
        [0, 1, 2].map(|a| (r[a] - self.target_mean[k][a]) / self.target_std[k][a])
    }
}

/// A dataset prepared for one experiment: split, fitted statistics and windows.
#[derive(Clone, Debug)]
pub struct Prepared {
    /// The options used.
    pub config: DataConfig,
    /// Control period, s.
    pub dt: f64,
    /// Trajectory split.
    pub split: Split,
    /// Statistics fitted on `train`.
    pub standardizer: Standardizer,
    /// Training windows (stride `train_stride`).
    pub train: WindowSet,
    /// Validation windows (stride 1).
    pub val: WindowSet,
    /// Test windows (stride 1).
    pub test: WindowSet,
}

/// Split, window and standardise `ds`.
pub fn prepare(ds: &Dataset, cfg: &DataConfig) -> Result<Prepared> {
    cfg.validate()?;
    let split = split_by_trajectory(ds.trajectories.len(), &cfg.split)?;
    let dt = ds
        .median_dt()
        .ok_or_else(|| Error::Dataset("cannot estimate the sample period".into()))?;
    let train = WindowSet::build(ds, &split.train, cfg, cfg.train_stride, cfg.noise_seed)?;
    let val = WindowSet::build(ds, &split.val, cfg, 1, cfg.noise_seed.wrapping_add(1))?;
    let test = WindowSet::build(ds, &split.test, cfg, 1, cfg.noise_seed.wrapping_add(2))?;
    if val.is_empty() || test.is_empty() {
        return Err(Error::Dataset(
            "validation or test part has no windows".into(),
        ));
    }
    let standardizer = Standardizer::fit(&train, cfg.target, cfg.absolute_inputs)?;
    Ok(Prepared {
        config: cfg.clone(),
        dt,
        split,
        standardizer,
        train,
        val,
        test,
    })
}

/// Synthetic smooth trajectories for tests and demos: `n` trajectories of `len` samples at
/// `dt`, each 3 cubic Hermite segments through random vias in a 0.5 m cube, at rest at both
/// ends and with random non-zero via velocities; seeded.
#[must_use]
pub fn synthetic(n: usize, len: usize, dt: f64, seed: u64) -> Dataset {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut trajectories = Vec::with_capacity(n);
    for id in 0..n {
        let segs = 3usize;
        let pts: Vec<[f64; 3]> = (0..=segs)
            .map(|_| [0, 1, 2].map(|_| rng.random_range(-0.25..0.25) + 0.8))
            .collect();
        // Via velocities: small, zero at the ends.
        let vel: Vec<[f64; 3]> = (0..=segs)
            .map(|k| {
                if k == 0 || k == segs {
                    [0.0; 3]
                } else {
                    [0, 1, 2].map(|_| rng.random_range(-0.1..0.1))
                }
            })
            .collect();
        let total = (len - 1) as f64 * dt;
        let seg_t = total / segs as f64;
        let mut t = Vec::with_capacity(len);
        let mut p = Vec::with_capacity(len);
        for k in 0..len {
            let tk = k as f64 * dt;
            let s = ((tk / seg_t).floor() as usize).min(segs - 1);
            let tau = (tk - s as f64 * seg_t) / seg_t;
            let q = [0, 1, 2].map(|a| {
                // Cubic Hermite on the segment (C¹ across vias).
                let (p0, p1) = (pts[s][a], pts[s + 1][a]);
                let (m0, m1) = (vel[s][a] * seg_t, vel[s + 1][a] * seg_t);
                let (t2, t3) = (tau * tau, tau * tau * tau);
                (2.0 * t3 - 3.0 * t2 + 1.0) * p0
                    + (t3 - 2.0 * t2 + tau) * m0
                    + (-2.0 * t3 + 3.0 * t2) * p1
                    + (t3 - t2) * m1
            });
            t.push(tk);
            p.push(q);
        }
        trajectories.push(Trajectory {
            id: id as i64,
            t,
            p,
        });
    }
    Dataset { trajectories }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_roundtrip_with_comments_and_extra_columns() {
        let text = "# vservo-plan dataset v1\n# {\"a\":1}\ntraj_id,step,t,x,y,z,q1\n\
                    1,1,0.05,1,2,3,9\n1,0,0,0,0,0,9\n0,0,0,5,5,5,9\n";
        let ds = parse_csv(text, Path::new("x.csv")).unwrap();
        assert_eq!(ds.trajectories.len(), 2);
        assert_eq!(ds.trajectories[0].id, 1);
        assert_eq!(ds.trajectories[0].p, vec![[0.0; 3], [1.0, 2.0, 3.0]]);
        assert_eq!(ds.rows(), 3);
    }

    #[test]
    fn csv_errors_name_line_and_column() {
        let e = parse_csv("traj_id,step,t,x,y\n", Path::new("d.csv")).unwrap_err();
        assert!(e.to_string().contains("missing column `z`"), "{e}");
        let e = parse_csv("traj_id,step,t,x,y,z\n0,0,0,1,zz,3\n", Path::new("d.csv")).unwrap_err();
        assert!(
            e.to_string().contains("d.csv:2") && e.to_string().contains("column y"),
            "{e}"
        );
    }

    #[test]
    fn parquet_reads_the_plan_crate_layout() {
        use parquet::data_type::{DoubleType, Int32Type};
        use parquet::file::properties::WriterProperties;
        use parquet::file::writer::SerializedFileWriter;
        use std::sync::Arc;
        let schema = "message vservo_dataset { REQUIRED INT32 traj_id; REQUIRED INT32 step; \
                      REQUIRED DOUBLE t; REQUIRED DOUBLE x; REQUIRED DOUBLE y; REQUIRED DOUBLE z; \
                      REQUIRED DOUBLE q1; }";
        let schema = Arc::new(parquet::schema::parser::parse_message_type(schema).unwrap());
        let props = Arc::new(WriterProperties::builder().build());
        let mut w = SerializedFileWriter::new(Vec::new(), schema, props).unwrap();
        let mut rg = w.next_row_group().unwrap();
        let mut col = 0;
        while let Some(mut c) = rg.next_column().unwrap() {
            match col {
                0 => c.typed::<Int32Type>().write_batch(&[0, 0, 1], None, None),
                1 => c.typed::<Int32Type>().write_batch(&[0, 1, 0], None, None),
                _ => c.typed::<DoubleType>().write_batch(
                    &[0.0, 0.05 * f64::from(col), 1.0],
                    None,
                    None,
                ),
            }
            .unwrap();
            c.close().unwrap();
            col += 1;
        }
        rg.close().unwrap();
        let bytes = w.into_inner().unwrap();
        let path =
            std::env::temp_dir().join(format!("vservo-learn-{}.parquet", std::process::id()));
        std::fs::write(&path, bytes).unwrap();
        let ds = load_dataset(&path).unwrap();
        let _ = std::fs::remove_file(&path);
        assert_eq!(ds.trajectories.len(), 2);
        assert_eq!(
            ds.trajectories[0].p[1],
            [0.05 * 3.0, 0.05 * 4.0, 0.05 * 5.0]
        );
        assert_eq!(ds.trajectories[1].t, vec![1.0]);
    }

    #[test]
    fn split_is_by_trajectory_disjoint_and_seeded() {
        let s = split_by_trajectory(100, &SplitConfig::default()).unwrap();
        assert_eq!((s.train.len(), s.val.len(), s.test.len()), (70, 10, 20));
        let mut all: Vec<usize> = [s.train.clone(), s.val.clone(), s.test.clone()].concat();
        all.sort_unstable();
        assert_eq!(all, (0..100).collect::<Vec<_>>());
        assert_eq!(
            s,
            split_by_trajectory(100, &SplitConfig::default()).unwrap()
        );
        let other = SplitConfig {
            seed: 1,
            ..SplitConfig::default()
        };
        assert_ne!(s, split_by_trajectory(100, &other).unwrap());
    }

    #[test]
    fn windows_never_cross_split_and_standardise_on_train() {
        let ds = synthetic(10, 60, 0.05, 3);
        let cfg = DataConfig::default();
        let p = prepare(&ds, &cfg).unwrap();
        for (set, part) in [(&p.train, &p.split.train), (&p.test, &p.split.test)] {
            assert!(set.traj.iter().all(|t| part.contains(t)));
        }
        // 60 samples, W=10, H=10 → 41 windows per trajectory.
        assert_eq!(p.test.len(), 41 * p.split.test.len());
        let z = p.standardizer.targets(&p.train);
        let n = z.len() as f64;
        let mean: f64 = z.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
        let var: f64 = z.iter().map(|&v| f64::from(v).powi(2)).sum::<f64>() / n;
        assert!(
            mean.abs() < 1e-4 && (var - 1.0).abs() < 1e-3,
            "{mean} {var}"
        );
        // Round trip standardised ↔ position.
        let i = 5;
        let a = p.test.anchor(i);
        let f = p.test.future_of(i)[3];
        let back = p
            .standardizer
            .to_position(p.standardizer.to_standard(f, 3, a), 3, a);
        for ax in 0..3 {
            assert!((back[ax] - f[ax]).abs() < 1e-12);
        }
    }

    #[test]
    fn noise_touches_history_only() {
        let ds = synthetic(5, 40, 0.05, 1);
        let cfg = DataConfig {
            noise_mm: 1.0,
            ..DataConfig::default()
        };
        let w = WindowSet::build(&ds, &[0], &cfg, 1, 3).unwrap();
        let clean = &ds.trajectories[0].p;
        assert_eq!(w.future_of(0), &clean[10..20]);
        let d = w.anchor(0)[0] - clean[9][0];
        assert!(d != 0.0 && d.abs() < 0.006);
    }

    #[test]
    fn via_rule_finds_speed_minima() {
        let ds = synthetic(1, 121, 0.05, 2);
        let flags = ViaRule::default().flags(&ds.trajectories[0]);
        assert_eq!(flags.len(), 121);
        // Vias of the synthetic trajectory are at steps 40 and 80 (slow, non-zero velocity).
        assert!(flags.iter().any(|&f| f));
        let steps = ViaRule::Steps {
            vias: vec![(0, vec![40])],
            radius: 2,
        }
        .flags(&ds.trajectories[0]);
        assert_eq!(steps.iter().filter(|&&f| f).count(), 5);
    }
}
