//! The comparison table: every model over several seeds plus the five baselines, on one
//! by-trajectory split, reported as mean ± std per horizon (markdown + JSON).
//!
//! Seeds change initialisation and batch order; the split, noise and statistics are those of
//! `data` (fixed), so the spread measures training randomness only. Baselines are
//! deterministic (std 0). With `out_dir`, every run checkpoints to
//! `out_dir/ckpt/{model}-s{seed}.ckpt` and saves the model folder
//! `out_dir/models/{model}-s{seed}/`, so an interrupted bench resumes where it stopped.
//!
//! A run that diverges (non-finite loss) is recorded as diverged and the bench goes on; a run
//! the hook interrupted is listed but never aggregated. Two presets: [`BenchConfig::quick`]
//! (minutes) and [`BenchConfig::full`] (the README table).

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use crate::baselines::fit_baselines;
use crate::data::{DataConfig, Dataset, prepare};
use crate::error::{Error, Result};
use crate::eval::{EvalReport, evaluate_baseline, evaluate_model};
use crate::metrics::HorizonMetrics;
use crate::models::ModelConfig;
use vservo_plot::{Panel, Series, figure};

use crate::train::{EpochStats, Progress, StopReason, TrainConfig, save_model, train};

/// What to compare.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BenchConfig {
    /// Data protocol.
    pub data: DataConfig,
    /// Training options shared by all models (`seed` and `checkpoint` are set per run).
    pub train: TrainConfig,
    /// Models (default: all eight; window, horizon and input width are taken from `data`).
    pub models: Vec<ModelConfig>,
    /// Seeds (default 0, 1, 2).
    pub seeds: Vec<u64>,
    /// Output folder for checkpoints, models and the tables (default none).
    pub out_dir: Option<PathBuf>,
    /// Use only the first N trajectories of the dataset (default all).
    #[serde(default)]
    pub trajectories: Option<usize>,
    /// Runs trained at once, each on its own thread (default 1). burn's small per-step
    /// operations use one core, so on a 2-core machine two runs at once nearly halve the wall
    /// time; results are identical (every run is seeded and initialised under one lock), but
    /// the latency column then measures a shared machine.
    #[serde(default = "one")]
    pub jobs: usize,
}

fn one() -> usize {
    1
}

impl Default for BenchConfig {
    fn default() -> Self {
        Self::full()
    }
}

impl BenchConfig {
    /// The full bench: all eight models and their ridge-residual variants, seeds 0-2, every
    /// trajectory, a budget of 10,000 optimiser steps per run (fresh random 32,768 training
    /// windows per epoch), early stopping with patience 15.
    #[must_use]
    pub fn full() -> Self {
        let mut models = ModelConfig::all();
        models.extend(
            ModelConfig::all()
                .into_iter()
                .map(|m| m.with_ridge_residual(true)),
        );
        Self {
            data: DataConfig::default(),
            train: TrainConfig {
                epochs: 400,
                max_steps: Some(10_000),
                max_train_windows: Some(32_768),
                ..TrainConfig::default()
            },
            models,
            seeds: vec![0, 1, 2],
            out_dir: None,
            trajectories: None,
            jobs: 1,
        }
    }

    /// A short run for a first look (minutes on 2 cores): the first 150 trajectories, 6 epochs
    /// of 4,096 windows, the eight pure models, seeds 0-2.
    #[must_use]
    pub fn quick() -> Self {
        Self {
            data: DataConfig::default(),
            train: TrainConfig {
                epochs: 6,
                max_train_windows: Some(4096),
                ..TrainConfig::default()
            },
            models: ModelConfig::all(),
            seeds: vec![0, 1, 2],
            out_dir: None,
            trajectories: Some(150),
            jobs: 1,
        }
    }
}

/// Mean and sample standard deviation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MeanStd {
    /// Mean.
    pub mean: f64,
    /// Sample std (0 for one value).
    pub std: f64,
}

impl MeanStd {
    /// Of the values.
    #[must_use]
    pub fn of(v: &[f64]) -> Self {
        let n = v.len().max(1) as f64;
        let mean = v.iter().sum::<f64>() / n;
        let std = if v.len() > 1 {
            (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
        } else {
            0.0
        };
        Self { mean, std }
    }
}

/// Aggregated per-horizon metrics of one predictor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HorizonRow {
    /// Horizon (1-based).
    pub h: usize,
    /// MSE, standardised units.
    pub mse_std: MeanStd,
    /// MSE, mm².
    pub mse_mm2: MeanStd,
    /// RMSE, mm.
    pub rmse_mm: MeanStd,
    /// p95 error, mm.
    pub p95_mm: MeanStd,
    /// R² on positions.
    pub r2_pos: MeanStd,
    /// R² on displacements.
    pub r2_disp: MeanStd,
    /// RMSE near vias, mm.
    pub rmse_via_mm: MeanStd,
    /// RMSE inside segments, mm.
    pub rmse_segment_mm: MeanStd,
}

/// One line of the table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BenchRow {
    /// Predictor name.
    pub name: String,
    /// Baseline or network.
    pub baseline: bool,
    /// Parameters.
    pub params: usize,
    /// Runs aggregated.
    pub runs: usize,
    /// Training time, s.
    pub train_seconds: MeanStd,
    /// Batch-1 latency per window, µs.
    pub latency_us: MeanStd,
    /// Per-horizon metrics.
    pub horizons: Vec<HorizonRow>,
}

/// How a run of the bench ended.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RunOutcome {
    /// Trained and evaluated; why training stopped.
    Finished(StopReason),
    /// The loss became non-finite; the message says where.
    Diverged(String),
}

/// One training run of the bench, with what the CLI needs for curves.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BenchRun {
    /// Model name.
    pub model: String,
    /// Seed.
    pub seed: u64,
    /// How it ended.
    pub outcome: RunOutcome,
    /// Per-epoch train/val MSE and R² (empty for a diverged run).
    pub history: Vec<EpochStats>,
    /// Epoch kept.
    pub best_epoch: usize,
    /// Optimiser steps this bench took for the run: 0 when it resumed a finished checkpoint
    /// (and for a diverged run, whose steps are lost).
    #[serde(default)]
    pub steps_trained: usize,
    /// Test evaluation (includes the predicted-vs-true series); none for a diverged run.
    pub report: Option<EvalReport>,
}

impl BenchRun {
    /// Whether the run counts in the table: finished and not interrupted.
    #[must_use]
    pub fn aggregated(&self) -> bool {
        matches!(self.outcome, RunOutcome::Finished(s) if s != StopReason::Interrupted)
            && self.report.is_some()
    }
}

/// Everything [`bench()`] produced.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BenchReport {
    /// The configuration.
    pub config: BenchConfig,
    /// Trajectories per split part (train, val, test) and windows per part.
    pub sizes: [usize; 6],
    /// The trajectory split (indices into the dataset).
    pub split: crate::data::Split,
    /// Aggregated rows, baselines first.
    pub rows: Vec<BenchRow>,
    /// Baseline evaluations.
    pub baselines: Vec<EvalReport>,
    /// Every model run.
    pub runs: Vec<BenchRun>,
    /// The hook stopped the bench early (rows cover the finished runs).
    pub interrupted: bool,
    /// Wall time of the whole bench, s.
    #[serde(default)]
    pub wall_seconds: f64,
}

/// Progress of a bench.
#[derive(Clone, Debug)]
#[non_exhaustive]
pub enum BenchProgress<'a> {
    /// Starting run `index` of `total`.
    Run {
        /// Model name.
        model: &'a str,
        /// Seed.
        seed: u64,
        /// 0-based run index.
        index: usize,
        /// Number of runs.
        total: usize,
    },
    /// Training progress of the current run.
    Train(&'a Progress),
}

fn aggregate(name: &str, reports: &[&EvalReport]) -> BenchRow {
    let hz = reports.first().map_or(0, |r| r.metrics.len());
    let col = |k: usize, f: &dyn Fn(&HorizonMetrics) -> f64| {
        MeanStd::of(&reports.iter().map(|r| f(&r.metrics[k])).collect::<Vec<_>>())
    };
    BenchRow {
        name: name.to_owned(),
        baseline: reports.first().is_some_and(|r| r.baseline),
        params: reports.first().map_or(0, |r| r.params),
        runs: reports.len(),
        train_seconds: MeanStd::of(&reports.iter().map(|r| r.train_seconds).collect::<Vec<_>>()),
        latency_us: MeanStd::of(&reports.iter().map(|r| r.latency_us).collect::<Vec<_>>()),
        horizons: (0..hz)
            .map(|k| HorizonRow {
                h: k + 1,
                mse_std: col(k, &|m| m.mse_std),
                mse_mm2: col(k, &|m| m.mse_mm2),
                rmse_mm: col(k, &|m| m.rmse_mm),
                p95_mm: col(k, &|m| m.p95_mm),
                r2_pos: col(k, &|m| m.r2_pos),
                r2_disp: col(k, &|m| m.r2_disp),
                rmse_via_mm: col(k, &|m| m.rmse_via_mm),
                rmse_segment_mm: col(k, &|m| m.rmse_segment_mm),
            })
            .collect(),
    }
}

/// Train and evaluate every model for every seed, plus the baselines.
pub fn bench(
    ds: &Dataset,
    cfg: &BenchConfig,
    device: &Device,
    hook: &mut (dyn FnMut(&BenchProgress<'_>) -> ControlFlow<()> + Send),
) -> Result<BenchReport> {
    let t0 = std::time::Instant::now();
    let mut head;
    let ds = match cfg.trajectories {
        Some(n) if n < ds.trajectories.len() => {
            head = ds.clone();
            head.trajectories.truncate(n);
            &head
        }
        _ => ds,
    };
    let prep = prepare(ds, &cfg.data)?;
    let ids = |i: usize| ds.trajectories.get(i).map_or(-1, |t| t.id);
    let baselines: Vec<EvalReport> = fit_baselines(&prep.train, &prep.val, prep.dt)?
        .iter()
        .map(|b| evaluate_baseline(b, &prep, &ids))
        .collect();
    let total = cfg.models.len() * cfg.seeds.len();
    let tasks: Vec<(ModelConfig, u64)> = cfg
        .models
        .iter()
        .flat_map(|m| cfg.seeds.iter().map(move |&s| (m.for_data(&cfg.data), s)))
        .collect();
    let stop = AtomicBool::new(false);
    let next = AtomicUsize::new(0);
    let hook = Mutex::new(hook);
    let call = |p: &BenchProgress<'_>| -> ControlFlow<()> {
        let r = hook.lock().map_or(ControlFlow::Break(()), |mut h| (*h)(p));
        if r.is_break() {
            stop.store(true, Ordering::SeqCst);
        }
        r
    };
    // one run: Ok(None) when the bench was stopped before it started
    let run_one = |index: usize| -> Result<Option<BenchRun>> {
        let (m, seed) = &tasks[index];
        let (name, seed) = (m.name(), *seed);
        if stop.load(Ordering::SeqCst)
            || call(&BenchProgress::Run {
                model: &name,
                seed,
                index,
                total,
            })
            .is_break()
        {
            return Ok(None);
        }
        let mut tc = cfg.train.clone();
        tc.seed = seed;
        tc.checkpoint = cfg
            .out_dir
            .as_ref()
            .map(|d| d.join("ckpt").join(format!("{name}-s{seed}.ckpt")));
        let trained = train(&prep, m, &tc, device, &mut |p| {
            if stop.load(Ordering::SeqCst) {
                return ControlFlow::Break(());
            }
            call(&BenchProgress::Train(p))
        });
        let tm = match trained {
            Ok(tm) => tm,
            Err(e @ Error::Diverged { .. }) => {
                return Ok(Some(BenchRun {
                    model: name,
                    seed,
                    outcome: RunOutcome::Diverged(e.to_string()),
                    history: Vec::new(),
                    best_epoch: 0,
                    steps_trained: 0,
                    report: None,
                }));
            }
            Err(e) => return Err(e),
        };
        if let Some(d) = &cfg.out_dir
            && tm.stop != StopReason::Interrupted
        {
            save_model(&tm, &d.join("models").join(format!("{name}-s{seed}")))?;
        }
        let report = evaluate_model(&tm, &prep, &ids, device)?;
        Ok(Some(BenchRun {
            model: name,
            seed,
            outcome: RunOutcome::Finished(tm.stop),
            history: tm.history,
            best_epoch: tm.best_epoch,
            steps_trained: tm.steps_trained,
            report: Some(report),
        }))
    };
    let worker = || -> Result<Vec<(usize, BenchRun)>> {
        let mut done = Vec::new();
        loop {
            let i = next.fetch_add(1, Ordering::SeqCst);
            if i >= total || stop.load(Ordering::SeqCst) {
                return Ok(done);
            }
            match run_one(i) {
                Ok(Some(r)) => done.push((i, r)),
                Ok(None) => return Ok(done),
                Err(e) => {
                    stop.store(true, Ordering::SeqCst);
                    return Err(e);
                }
            }
        }
    };
    let jobs = cfg.jobs.clamp(1, total.max(1));
    let results: Vec<Result<Vec<(usize, BenchRun)>>> = if jobs == 1 {
        vec![worker()]
    } else {
        std::thread::scope(|sc| {
            let hs: Vec<_> = (0..jobs).map(|_| sc.spawn(worker)).collect();
            hs.into_iter()
                // a worker's panic is a bug, not a bench result: raise it again here
                .map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
                .collect()
        })
    };
    let mut indexed = Vec::with_capacity(total);
    for r in results {
        indexed.extend(r?);
    }
    // in task order, whatever order the workers finished in
    indexed.sort_by_key(|(i, _)| *i);
    let stopped = stop.load(Ordering::SeqCst);
    let runs: Vec<BenchRun> = indexed.into_iter().map(|(_, r)| r).collect();
    let mut rows: Vec<BenchRow> = baselines.iter().map(|b| aggregate(&b.name, &[b])).collect();
    for m in &cfg.models {
        let name = m.name();
        let reps: Vec<&EvalReport> = runs
            .iter()
            .filter(|r| r.model == name && r.aggregated())
            .filter_map(|r| r.report.as_ref())
            .collect();
        if !reps.is_empty() {
            rows.push(aggregate(&name, &reps));
        }
    }
    let report = BenchReport {
        config: cfg.clone(),
        sizes: [
            prep.split.train.len(),
            prep.split.val.len(),
            prep.split.test.len(),
            prep.train.len(),
            prep.val.len(),
            prep.test.len(),
        ],
        split: prep.split.clone(),
        rows,
        baselines,
        runs,
        interrupted: stopped,
        wall_seconds: t0.elapsed().as_secs_f64(),
    };
    if let Some(d) = &cfg.out_dir {
        write_bench(&report, d)?;
    }
    Ok(report)
}

fn ms(v: MeanStd, prec: usize) -> String {
    if v.std == 0.0 {
        format!("{:.prec$}", v.mean)
    } else {
        format!("{:.prec$} ± {:.prec$}", v.mean, v.std)
    }
}

/// The markdown tables.
#[must_use]
pub fn markdown(r: &BenchReport) -> String {
    use std::fmt::Write as _;
    let d = &r.config.data;
    let h = d.horizon;
    let mid = h.div_ceil(2);
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# Motion prediction benchmark\n\nSplit by trajectory: {} / {} / {} trajectories \
         ({} / {} / {} windows). W = {}, H = {}, target = {:?}, inputs = {}{}, input noise \
         σ = {} mm, seeds = {:?}; budget {} epochs, {} steps, {} windows per epoch, batch {}, \
         patience {}. Test-set numbers, mean ± std over seeds. Wall time {:.0} s.\n",
        r.sizes[0],
        r.sizes[1],
        r.sizes[2],
        r.sizes[3],
        r.sizes[4],
        r.sizes[5],
        d.window,
        h,
        d.target,
        d.inputs.name(),
        if d.absolute_inputs { " + absolute" } else { "" },
        d.noise_mm,
        r.config.seeds,
        r.config.train.epochs,
        r.config
            .train
            .max_steps
            .map_or_else(|| "unlimited".to_owned(), |v| v.to_string()),
        r.config
            .train
            .max_train_windows
            .map_or_else(|| "all".to_owned(), |v| v.to_string()),
        r.config.train.batch_size,
        r.config.train.patience,
        r.wall_seconds
    );
    let _ = writeln!(
        s,
        "| predictor | params | train s | latency µs | MSE_std (mean h) | RMSE mm h=1 | RMSE mm h={mid} | RMSE mm h={h} | p95 mm h={h} | R²_pos h={h} | R²_disp h={h} | via / segment RMSE mm h={h} |"
    );
    let _ = writeln!(
        s,
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
    );
    for row in &r.rows {
        let Some(last) = row.horizons.last() else {
            continue;
        };
        let mean_mse = MeanStd {
            mean: row.horizons.iter().map(|x| x.mse_std.mean).sum::<f64>() / h.max(1) as f64,
            std: row.horizons.iter().map(|x| x.mse_std.std).sum::<f64>() / h.max(1) as f64,
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} / {} |",
            row.name,
            row.params,
            ms(row.train_seconds, 1),
            ms(row.latency_us, 1),
            ms(mean_mse, 4),
            ms(row.horizons[0].rmse_mm, 3),
            ms(row.horizons[mid - 1].rmse_mm, 3),
            ms(last.rmse_mm, 3),
            ms(last.p95_mm, 3),
            ms(last.r2_pos, 5),
            ms(last.r2_disp, 4),
            ms(last.rmse_via_mm, 3),
            ms(last.rmse_segment_mm, 3),
        );
    }
    let _ = writeln!(s, "\n## RMSE (mm) per horizon\n");
    let _ = write!(s, "| predictor |");
    for k in 1..=h {
        let _ = write!(s, " h={k} |");
    }
    let _ = writeln!(s, "\n|---|{}", "---:|".repeat(h));
    for row in &r.rows {
        let _ = write!(s, "| {} |", row.name);
        for x in &row.horizons {
            let _ = write!(s, " {} |", ms(x.rmse_mm, 3));
        }
        let _ = writeln!(s);
    }
    let odd: Vec<String> = r
        .runs
        .iter()
        .filter(|x| !x.aggregated())
        .map(|x| match &x.outcome {
            RunOutcome::Diverged(m) => format!("- {} seed {}: diverged ({m})", x.model, x.seed),
            RunOutcome::Finished(_) => format!("- {} seed {}: interrupted", x.model, x.seed),
        })
        .collect();
    if !odd.is_empty() {
        let _ = writeln!(s, "\nRuns not in the table:\n\n{}", odd.join("\n"));
    }
    let _ = writeln!(
        s,
        "\n## Training\n\n| run | stop | best epoch | steps | val RMSE mm h={h} at best |\n|---|---|---:|---:|---:|"
    );
    for x in r.runs.iter().filter(|x| x.aggregated()) {
        let best = x.history.iter().find(|e| e.epoch == x.best_epoch);
        let _ = writeln!(
            s,
            "| {} s{} | {:?} | {} | {} | {:.3} |",
            x.model,
            x.seed,
            x.outcome,
            x.best_epoch + 1,
            x.history.last().map_or(0, |e| e.steps),
            best.map_or(f64::NAN, |e| e.val_rmse_last_mm)
        );
    }
    let _ = writeln!(
        s,
        "\nMSE_std: squared error in per-horizon, per-axis standardised target units (the \
         scale of the paper's 0.019). R²_pos is what the paper reports; R²_disp is R² of \
         the displacement p(t+h) − p(t) and is ≤ 0 for \"hold\"."
    );
    s
}

/// Write `bench.md`, `bench.json` and the figures ([`BENCH_FIGURES`]) into
/// `dir`, each atomically.
pub fn write_bench(r: &BenchReport, dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(crate::error::io_err(dir))?;
    vservo_io::write_atomic(&dir.join("bench.md"), markdown(r).as_bytes())?;
    vservo_io::write_atomic(&dir.join("bench.json"), &serde_json::to_vec_pretty(r)?)?;
    write_bench_figures(dir, r)
}

/// The files [`write_bench_figures`] writes.
pub const BENCH_FIGURES: [&str; 3] = ["mse_curves.png", "r2_curves.png", "prediction.png"];

/// The bench's figures in `dir`: [`BENCH_FIGURES`] — validation MSE and R² per model (one
/// line per seed) and the prediction plot of the first bilstm-kan run with a report (or of
/// the first run with one).
pub fn write_bench_figures(dir: &Path, r: &BenchReport) -> Result<()> {
    let mut mse = Vec::new();
    let mut r2 = Vec::new();
    let mut names: Vec<&str> = r.runs.iter().map(|x| x.model.as_str()).collect();
    names.dedup();
    for name in &names {
        let mut m = Panel::new(format!("{name}: val MSE"), "epoch", "MSE (std)").log_y();
        let mut q = Panel::new(format!("{name}: val R² (displacement)"), "epoch", "R²");
        for run in r.runs.iter().filter(|x| x.model == *name) {
            m = m.with(Series::line(
                format!("seed {}", run.seed),
                run.history
                    .iter()
                    .map(|s| (s.epoch as f64 + 1.0, s.val_mse))
                    .collect(),
            ));
            q = q.with(Series::line(
                format!("seed {}", run.seed),
                run.history
                    .iter()
                    .map(|s| (s.epoch as f64 + 1.0, s.val_r2_disp))
                    .collect(),
            ));
        }
        mse.push(m);
        r2.push(q);
    }
    if !mse.is_empty() {
        figure(
            &dir.join("mse_curves.png"),
            "Validation MSE over epochs (Figs. 38-44)",
            &mse,
            4,
            (420, 320),
        )?;
        figure(
            &dir.join("r2_curves.png"),
            "Validation R² over epochs (Figs. 38-44)",
            &r2,
            4,
            (420, 320),
        )?;
    }
    let pick = r
        .runs
        .iter()
        .filter(|x| x.report.is_some())
        .find(|x| x.model == "bilstm-kan")
        .or_else(|| r.runs.iter().find(|x| x.report.is_some()));
    if let Some(report) = pick.and_then(|x| x.report.as_ref()) {
        crate::figures::prediction_plot(&dir.join("prediction.png"), report)?;
    }
    Ok(())
}
