//! The benchmark matrix of `vservo run --suite`: scenarios × latencies × predictors × detectors
//! × seeds, in deterministic order, sharded and merged.
//!
//! Every case is one [`crate::closed_loop::run`] without animation. The cases are numbered in the
//! order of [`SuiteConfig::cases`]; shard `K/N` (1-based) runs the cases whose index is
//! `K − 1 mod N`, so a cluster's job array (Slurm `--array=1-N`, Kubernetes indexed jobs) spreads
//! the matrix with no scheduler of ours, and [`merge`] joins the shards' `suite.json` into the same
//! table. Within one process cases run in parallel on rayon. The static scenario with predictor
//! `none` runs `static_seeds` seeds (the convergence goal needs ≥ 20 starts); every other
//! combination runs `seeds`. A *probe* detector ([`SuiteConfig::probe_detectors`]) runs only the
//! static scenario with predictor `none`, `seeds` seeds at each latency: the question a detector
//! answers first is whether the loop converges with it at all.
//!
//! A row of the table aggregates one (scenario, latency, detector, predictor) over its seeds:
//! converged runs, and the mean ± sample standard deviation over seeds of the tracking-phase RMS
//! error, its p95, the time to converge, the prediction RMSE and the real-time factor.

use crate::closed_loop::{DetectorChoice, RunSpec, run};
use crate::error::{Error, Result, invalid};
use crate::predictor::{FittedBaselines, PredictorChoice};
use crate::report::Report;
use crate::scenario::Scenario;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The matrix.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SuiteConfig {
    /// Scenario presets or files.
    pub scenarios: Vec<String>,
    /// Detection latencies (frames).
    pub latencies: Vec<u32>,
    /// Predictors.
    pub predictors: Vec<PredictorChoice>,
    /// Detectors, over the whole matrix.
    pub detectors: Vec<DetectorChoice>,
    /// Detectors on the static convergence row only (module doc).
    #[serde(default)]
    pub probe_detectors: Vec<DetectorChoice>,
    /// Seeds per combination (0…seeds−1).
    pub seeds: u64,
    /// Seeds of the static scenario with predictor `none`.
    pub static_seeds: u64,
}

impl SuiteConfig {
    /// The default matrix: the three presets, latency 0/1/2/4, every predictor, 3 seeds (20 for
    /// the static convergence row), over the oracle detector and, when `models_dir` has it, the
    /// committed `small-detr` (`vservo run`'s default; `bilstm-kan` joins the predictors when
    /// present). Each `small-detr` run costs the whole scenario at a real-time factor near 1,
    /// so it makes the suite about ten times longer than the oracle's rows alone
    /// (`--detectors oracle`).
    #[must_use]
    pub fn standard(models: Option<&Path>) -> Self {
        let mut predictors = vec![
            PredictorChoice::None,
            PredictorChoice::Hold,
            PredictorChoice::ConstVel,
            PredictorChoice::Kalman,
            PredictorChoice::Ridge,
        ];
        if let Ok(p) = PredictorChoice::parse("bilstm-kan", models) {
            predictors.push(p);
        }
        let mut detectors = vec![DetectorChoice::Oracle];
        detectors.extend(DetectorChoice::parse("small-detr", models));
        let probe_detectors = Vec::new();
        Self {
            scenarios: crate::scenario::PRESETS
                .iter()
                .map(|s| (*s).into())
                .collect(),
            latencies: vec![0, 1, 2, 4],
            predictors,
            detectors,
            probe_detectors,
            seeds: 3,
            static_seeds: 20,
        }
    }

    /// Every case, in the suite's order.
    #[must_use]
    pub fn cases(&self) -> Vec<Case> {
        let mut out = Vec::new();
        for s in &self.scenarios {
            for &l in &self.latencies {
                for d in &self.detectors {
                    for p in &self.predictors {
                        let n = if s == "static" && *p == PredictorChoice::None {
                            self.static_seeds.max(self.seeds)
                        } else {
                            self.seeds
                        };
                        for seed in 0..n {
                            out.push(Case {
                                index: out.len(),
                                scenario: s.clone(),
                                latency: l,
                                detector: d.clone(),
                                predictor: p.clone(),
                                seed,
                            });
                        }
                    }
                }
            }
        }
        for d in self
            .probe_detectors
            .iter()
            .filter(|d| !self.detectors.contains(d))
        {
            for &l in &self.latencies {
                for seed in 0..self.seeds {
                    out.push(Case {
                        index: out.len(),
                        scenario: "static".into(),
                        latency: l,
                        detector: d.clone(),
                        predictor: PredictorChoice::None,
                        seed,
                    });
                }
            }
        }
        out
    }
}

/// One case of the matrix.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Case {
    /// Position in [`SuiteConfig::cases`].
    pub index: usize,
    /// Scenario.
    pub scenario: String,
    /// Latency (frames).
    pub latency: u32,
    /// Detector.
    pub detector: DetectorChoice,
    /// Predictor.
    pub predictor: PredictorChoice,
    /// Seed.
    pub seed: u64,
}

/// A case and how it ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaseResult {
    /// The case.
    pub case: Case,
    /// Its report, or the error that ended it.
    pub report: Option<Report>,
    /// The error, when the run failed.
    pub error: Option<String>,
}

/// A shard `K/N` (1-based).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// K, in 1…N.
    pub index: usize,
    /// N ≥ 1.
    pub count: usize,
}

impl Shard {
    /// Parses `K/N`.
    pub fn parse(s: &str) -> Result<Self> {
        let bad = || invalid("shard", format!("{s:?} is not K/N with 1 ≤ K ≤ N"));
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let (k, n): (usize, usize) = (
            k.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if k == 0 || n == 0 || k > n {
            return Err(bad());
        }
        Ok(Self { index: k, count: n })
    }

    /// Whether case `index` of the matrix belongs to this shard: `index ≡ K − 1 (mod N)`.
    #[must_use]
    pub fn contains(&self, index: usize) -> bool {
        index % self.count == self.index - 1
    }
}

/// The output of a suite or of a merge (`suite.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SuiteResult {
    /// The matrix.
    pub config: SuiteConfig,
    /// The shards this result holds (empty: all of it).
    pub shards: Vec<Shard>,
    /// Every case run, by index.
    pub cases: Vec<CaseResult>,
    /// The aggregated table.
    pub rows: Vec<Row>,
}

/// One row of the table (module doc).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// Scenario.
    pub scenario: String,
    /// Latency (frames).
    pub latency: u32,
    /// Detector.
    pub detector: String,
    /// Predictor.
    pub predictor: String,
    /// Runs.
    pub runs: usize,
    /// Runs that failed with an error.
    pub failed: usize,
    /// Runs whose servo phase converged.
    pub converged: usize,
    /// Runs with a final error below 1 px.
    pub final_below_1px: usize,
    /// Runs with a joint-limit hit.
    pub limit_hits: usize,
    /// Mean and standard deviation over seeds of the tracking RMS error (px).
    pub rms_error_px: Stat,
    /// Of the tracking p95 error (px).
    pub p95_error_px: Stat,
    /// Of the time to converge (s).
    pub time_to_converge_s: Stat,
    /// Of the prediction RMSE (mm).
    pub prediction_rmse_mm: Stat,
    /// Of the real-time factor.
    pub real_time_factor: Stat,
    /// Frames lost, summed.
    pub frames_lost: usize,
}

/// Mean ± sample standard deviation of the values present.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Stat {
    /// Values.
    pub n: usize,
    /// Mean.
    pub mean: Option<f64>,
    /// Sample standard deviation (n − 1).
    pub sd: Option<f64>,
}

impl Stat {
    fn of(v: &[f64]) -> Self {
        let n = v.len();
        if n == 0 {
            return Self {
                n,
                mean: None,
                sd: None,
            };
        }
        let m = v.iter().sum::<f64>() / n as f64;
        let sd = (n > 1)
            .then(|| (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt());
        Self {
            n,
            mean: Some(m),
            sd,
        }
    }

    fn show(&self, digits: usize) -> String {
        match (self.mean, self.sd) {
            (Some(m), Some(s)) => format!("{m:.digits$} ± {s:.digits$}"),
            (Some(m), None) => format!("{m:.digits$}"),
            _ => "—".into(),
        }
    }
}

/// Runs the cases of `shard` (all when `None`) in parallel; `progress(done, total)` after each.
pub fn run_suite(
    config: &SuiteConfig,
    shard: Option<Shard>,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<SuiteResult> {
    if config.seeds == 0 || config.scenarios.is_empty() || config.predictors.is_empty() {
        return Err(invalid("suite", "needs ≥ 1 seed, scenario and predictor"));
    }
    let scenarios: Vec<(String, Scenario)> = config
        .scenarios
        .iter()
        .map(|s| Scenario::load(s).map(|sc| (s.clone(), sc)))
        .collect::<Result<_>>()?;
    let needs_fit = config.predictors.iter().any(|p| {
        !matches!(
            p,
            PredictorChoice::None | PredictorChoice::Hold | PredictorChoice::Model(_)
        )
    });
    let baselines = if needs_fit {
        Some(FittedBaselines::fit(60, 10, 10)?)
    } else {
        None
    };
    let cases: Vec<Case> = config
        .cases()
        .into_iter()
        .filter(|c| shard.is_none_or(|s| s.contains(c.index)))
        .collect();
    let total = cases.len();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let results: Vec<CaseResult> = cases
        .into_par_iter()
        .map(|case| {
            let sc = scenarios
                .iter()
                .find(|(n, _)| *n == case.scenario)
                .map(|(_, s)| s.clone());
            let out = sc
                .ok_or_else(|| invalid("scenario", case.scenario.clone()))
                .and_then(|mut sc| {
                    sc.clocks.latency_frames = case.latency;
                    run(
                        &RunSpec {
                            scenario: sc,
                            seed: case.seed,
                            detector: case.detector.clone(),
                            predictor: case.predictor.clone(),
                            animate: false,
                        },
                        baselines.as_ref(),
                        &mut |_, _| {},
                    )
                });
            let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            progress(d, total);
            match out {
                Ok(o) => CaseResult {
                    case,
                    report: Some(Report {
                        events: Vec::new(),
                        ..o.report
                    }),
                    error: None,
                },
                Err(e) => CaseResult {
                    case,
                    report: None,
                    error: Some(e.to_string()),
                },
            }
        })
        .collect();
    Ok(SuiteResult {
        config: config.clone(),
        shards: shard.into_iter().collect(),
        rows: aggregate(&results),
        cases: results,
    })
}

/// Joins shard results of the same matrix; errors if the matrices differ or a case repeats.
pub fn merge(parts: Vec<SuiteResult>) -> Result<SuiteResult> {
    let mut it = parts.into_iter();
    let first = it
        .next()
        .ok_or_else(|| invalid("merge", "no suite.json to merge"))?;
    let mut cases = first.cases;
    let mut shards = first.shards;
    for p in it {
        if p.config != first.config {
            return Err(invalid(
                "merge",
                "the shards were run with different matrices",
            ));
        }
        shards.extend(p.shards);
        cases.extend(p.cases);
    }
    cases.sort_by_key(|c| c.case.index);
    if let Some(w) = cases
        .windows(2)
        .find(|w| w[0].case.index == w[1].case.index)
    {
        return Err(invalid(
            "merge",
            format!(
                "case {} appears twice (the same shard given twice?)",
                w[0].case.index
            ),
        ));
    }
    let expected = first.config.cases().len();
    if cases.len() == expected {
        shards.clear();
    }
    Ok(SuiteResult {
        rows: aggregate(&cases),
        config: first.config,
        shards,
        cases,
    })
}

/// Reads a `suite.json` (a file, or a folder holding one).
pub fn read_result(path: &Path) -> Result<SuiteResult> {
    let p = if path.is_dir() {
        path.join("suite.json")
    } else {
        path.to_path_buf()
    };
    let text = std::fs::read_to_string(&p).map_err(|e| Error::Io {
        path: p.clone(),
        source: e,
    })?;
    serde_json::from_str(&text).map_err(|e| Error::Json {
        what: p.display().to_string(),
        source: e,
    })
}

fn aggregate(results: &[CaseResult]) -> Vec<Row> {
    let mut keys: Vec<(String, u32, String, String)> = Vec::new();
    for r in results {
        let k = (
            r.case.scenario.clone(),
            r.case.latency,
            r.case.detector.label(),
            r.case.predictor.label(),
        );
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    keys.into_iter()
        .map(|k| {
            let rs: Vec<&CaseResult> = results
                .iter()
                .filter(|r| {
                    r.case.scenario == k.0
                        && r.case.latency == k.1
                        && r.case.detector.label() == k.2
                        && r.case.predictor.label() == k.3
                })
                .collect();
            let reps: Vec<&Report> = rs.iter().filter_map(|r| r.report.as_ref()).collect();
            let col = |f: &dyn Fn(&Report) -> Option<f64>| -> Vec<f64> {
                reps.iter().filter_map(|r| f(r)).collect()
            };
            Row {
                scenario: k.0,
                latency: k.1,
                detector: k.2,
                predictor: k.3,
                runs: rs.len(),
                failed: rs.len() - reps.len(),
                converged: reps.iter().filter(|r| r.converged).count(),
                final_below_1px: reps
                    .iter()
                    .filter(|r| r.final_error_px.is_some_and(|e| e < 1.0))
                    .count(),
                limit_hits: reps.iter().filter(|r| r.joint_limit_hits > 0).count(),
                rms_error_px: Stat::of(&col(&|r| r.rms_error_px)),
                p95_error_px: Stat::of(&col(&|r| r.p95_error_px)),
                time_to_converge_s: Stat::of(&col(&|r| r.time_to_converge_s)),
                prediction_rmse_mm: Stat::of(&col(&|r| r.prediction_rmse_mm)),
                real_time_factor: Stat::of(&col(&|r| Some(r.real_time_factor))),
                frames_lost: reps.iter().map(|r| r.frames_lost).sum(),
            }
        })
        .collect()
}

/// `suite.md`: the table, and for each moving scenario the ratio of the best predictor's RMS error
/// to that of `none` at each latency.
#[must_use]
pub fn markdown(res: &SuiteResult) -> String {
    let mut s = String::from("# vservo run --suite\n\n");
    if !res.shards.is_empty() {
        s.push_str(&format!(
            "Partial result: shards {}.\n\n",
            res.shards
                .iter()
                .map(|x| format!("{}/{}", x.index, x.count))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    s.push_str("Errors: RMS over the four corners of the true box against the desired box (px), over the tracking phase; mean ± sd over seeds. RTF: simulated / wall seconds (parallel runs share the cores).\n\n");
    s.push_str("| scenario | latency | detector | predictor | runs | converged | final < 1 px | RMS error (px) | p95 (px) | converge (s) | prediction RMSE (mm) | lost frames | limit hits | RTF |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for r in &res.rows {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            r.scenario,
            r.latency,
            r.detector,
            r.predictor,
            r.runs,
            r.converged,
            r.final_below_1px,
            r.rms_error_px.show(2),
            r.p95_error_px.show(2),
            r.time_to_converge_s.show(2),
            r.prediction_rmse_mm.show(1),
            r.frames_lost,
            r.limit_hits,
            r.real_time_factor.show(1),
        ));
    }
    // Prediction against no prediction (`none`) and against latency compensation of the
    // camera's own motion with the target held still (`hold`), per scenario, latency, detector.
    let mut ratios = String::new();
    let mean_of = |r: &Row, p: &str| {
        res.rows
            .iter()
            .find(|x| {
                x.scenario == r.scenario
                    && x.latency == r.latency
                    && x.detector == r.detector
                    && x.predictor == p
            })
            .and_then(|x| x.rms_error_px.mean)
    };
    for r in res
        .rows
        .iter()
        .filter(|r| r.predictor == "none" && r.scenario != "static")
    {
        let Some(base) = r.rms_error_px.mean else {
            continue;
        };
        let hold = mean_of(r, "hold");
        let best = res
            .rows
            .iter()
            .filter(|x| {
                x.scenario == r.scenario
                    && x.latency == r.latency
                    && x.detector == r.detector
                    && x.predictor != "none"
                    && x.predictor != "hold"
            })
            .filter_map(|x| x.rms_error_px.mean.map(|m| (m, x.predictor.clone())))
            .min_by(|a, b| a.0.total_cmp(&b.0));
        if let Some((m, name)) = best {
            let show = |v: Option<f64>| v.map_or_else(|| "—".to_owned(), |v| format!("{v:.2}"));
            ratios.push_str(&format!(
                "| {} | {} | {} | {:.2} | {} | {} | {:.2} | {:.2} | {} |\n",
                r.scenario,
                r.latency,
                r.detector,
                base,
                show(hold),
                name,
                m,
                m / base,
                show(hold.map(|h| m / h)),
            ));
        }
    }
    if !ratios.is_empty() {
        s.push_str("\n## Does prediction help?\n\nBest motion predictor against `none` (no prediction, no latency compensation) and `hold` (latency compensation of the camera's own motion, target assumed still); tracking RMS error, px, mean over seeds:\n\n| scenario | latency | detector | none | hold | best | its error | best / none | best / hold |\n|---|---|---|---|---|---|---|---|---|\n");
        s.push_str(&ratios);
    }
    s
}

/// Writes `suite.json` and `suite.md` of `res` into `dir`.
pub fn write_result(res: &SuiteResult, dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::Io {
        path: dir.to_path_buf(),
        source: e,
    })?;
    let json = serde_json::to_string_pretty(res).map_err(|e| Error::Json {
        what: "suite.json".into(),
        source: e,
    })?;
    vservo_io::write_atomic(&dir.join("suite.json"), json.as_bytes())?;
    vservo_io::write_atomic(&dir.join("suite.md"), markdown(res).as_bytes())?;
    Ok(())
}

/// Runs the suite (or one shard) and writes it to `dir` (the one call behind `vservo run --suite`).
pub fn suite_to_folder(
    config: &SuiteConfig,
    shard: Option<Shard>,
    dir: &Path,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<SuiteResult> {
    let res = run_suite(config, shard, progress)?;
    write_result(&res, dir)?;
    Ok(res)
}

/// Merges the `suite.json` of `dirs` and writes the joined table to `out`
/// (`vservo run --merge`).
pub fn merge_folders(dirs: &[std::path::PathBuf], out: &Path) -> Result<SuiteResult> {
    let parts = dirs
        .iter()
        .map(|d| read_result(d))
        .collect::<Result<Vec<_>>>()?;
    let res = merge(parts)?;
    write_result(&res, out)?;
    Ok(res)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// The standard matrix without the learned models (the embedded ones are always found).
    fn classical() -> SuiteConfig {
        let mut cfg = SuiteConfig::standard(None);
        cfg.predictors
            .retain(|p| !matches!(p, PredictorChoice::Model(_)));
        cfg.detectors.retain(|d| *d == DetectorChoice::Oracle);
        cfg
    }

    #[test]
    fn the_standard_matrix_has_the_committed_models() {
        if vservo_models::EMBEDDED.is_empty() {
            return; // built without vservo-models' `embedded` feature
        }
        let cfg = SuiteConfig::standard(None);
        assert!(cfg.predictors.iter().any(|p| p.label() == "bilstm-kan"));
        let labels: Vec<String> = cfg.detectors.iter().map(DetectorChoice::label).collect();
        assert_eq!(labels, ["oracle", "small-detr"]);
        assert!(cfg.probe_detectors.is_empty());
    }

    #[test]
    fn shards_partition_the_cases() {
        let cfg = classical();
        let all = cfg.cases();
        assert_eq!(all.len(), 3 * 4 * 5 * 3 + 4 * 17);
        let mut seen = vec![0; all.len()];
        for k in 1..=4 {
            let s = Shard::parse(&format!("{k}/4")).unwrap();
            for c in all.iter().filter(|c| s.contains(c.index)) {
                seen[c.index] += 1;
            }
        }
        assert!(seen.iter().all(|&n| n == 1));
        assert!(
            Shard::parse("0/3").is_err()
                && Shard::parse("4/3").is_err()
                && Shard::parse("x").is_err()
        );
    }

    /// A short static scenario file, 3 latencies × 2 predictors × 1 seed = 6 cases.
    fn small_matrix(dir: &Path) -> SuiteConfig {
        std::fs::create_dir_all(dir).unwrap();
        let sc = dir.join("short.toml");
        std::fs::write(&sc, "name = \"short\"\nseconds = 0.5\n").unwrap();
        SuiteConfig {
            scenarios: vec![sc.display().to_string()],
            latencies: vec![0, 1, 2],
            predictors: vec![PredictorChoice::None, PredictorChoice::Hold],
            detectors: vec![DetectorChoice::Oracle],
            probe_detectors: Vec::new(),
            seeds: 1,
            static_seeds: 1,
        }
    }

    /// `res` with the wall-clock measurements (real-time factor, wall time, stage times) zeroed
    /// and the rows aggregated again: what two runs of the same cases share.
    fn without_timing(mut res: SuiteResult) -> SuiteResult {
        for c in &mut res.cases {
            if let Some(r) = &mut c.report {
                r.real_time_factor = 0.0;
                r.wall_s = 0.0;
                r.stage_ms.clear();
            }
        }
        res.rows = aggregate(&res.cases);
        res
    }

    #[test]
    fn shards_run_the_matrix_once_and_merge_into_the_unsharded_suite() {
        let dir = std::env::temp_dir().join(format!("vservo-suite-shards-{}", std::process::id()));
        let cfg = small_matrix(&dir);
        assert_eq!(cfg.cases().len(), 6);
        let whole = suite_to_folder(&cfg, None, &dir.join("all"), &|_, _| {}).unwrap();
        assert!(whole.shards.is_empty());
        assert!(
            whole
                .cases
                .iter()
                .all(|c| c.error.is_none() && c.report.is_some())
        );
        // Shard K/4 runs the cases K − 1 and K + 3 (module doc), each exactly once.
        let expected: [&[usize]; 4] = [&[0, 4], &[1, 5], &[2], &[3]];
        let mut dirs = Vec::new();
        let mut parts = Vec::new();
        for (k, want) in (1..=4).zip(expected) {
            let s = Shard::parse(&format!("{k}/4")).unwrap();
            let d = dir.join(format!("shard-{k}"));
            let part = suite_to_folder(&cfg, Some(s), &d, &|_, _| {}).unwrap();
            let got: Vec<usize> = part.cases.iter().map(|c| c.case.index).collect();
            assert_eq!(got, want, "shard {k}/4");
            assert_eq!(part.shards, vec![s]);
            let md = std::fs::read_to_string(d.join("suite.md")).unwrap();
            assert!(
                md.contains(&format!("Partial result: shards {k}/4.")),
                "{md}"
            );
            dirs.push(d);
            parts.push(part);
        }
        // The same shard twice, or shards of another matrix, are refused.
        assert!(merge(vec![parts[0].clone(), parts[0].clone()]).is_err());
        let mut other = parts[1].clone();
        other.config.seeds = 2;
        assert!(merge(vec![parts[0].clone(), other]).is_err());
        // Three of four shards stay partial.
        let partial = merge(parts[..3].to_vec()).unwrap();
        assert_eq!(partial.shards.len(), 3);
        assert_eq!(partial.cases.len(), 5);
        // All four, in any order, are the unsharded suite.json.
        dirs.reverse();
        let merged = merge_folders(&dirs, &dir.join("merged")).unwrap();
        assert!(merged.shards.is_empty());
        let back = read_result(&dir.join("merged")).unwrap();
        assert_eq!(back, merged);
        let whole = without_timing(read_result(&dir.join("all")).unwrap());
        let merged = without_timing(back);
        assert_eq!(merged, whole);
        // One row per (latency, predictor), and suite.md shows each.
        assert_eq!(whole.rows.len(), 6);
        assert!(whole.rows.iter().all(|r| r.runs == 1 && r.failed == 0));
        let md = markdown(&merged);
        assert_eq!(md, markdown(&whole));
        assert!(!md.contains("Partial result"));
        let table: Vec<&str> = md.lines().filter(|l| l.contains("| oracle |")).collect();
        assert_eq!(table.len(), 6, "{md}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_probe_detector_runs_the_static_row_only() {
        let mut cfg = classical();
        let n = cfg.cases().len();
        let probe = DetectorChoice::Detr("models/small-detr".into());
        cfg.probe_detectors = vec![probe.clone()];
        let all = cfg.cases();
        let extra: Vec<_> = all[n..].iter().collect();
        assert_eq!(extra.len(), 4 * 3);
        assert!(extra.iter().all(|c| c.detector == probe
            && c.scenario == "static"
            && c.predictor == PredictorChoice::None));
        assert!(all.iter().enumerate().all(|(i, c)| c.index == i));
        // A detector of the whole matrix is not probed again.
        cfg.detectors.push(probe);
        assert_eq!(cfg.cases().len(), 2 * n);
    }

    #[test]
    fn stats_are_mean_and_sample_sd() {
        let s = Stat::of(&[1.0, 2.0, 3.0]);
        assert_eq!(s.mean, Some(2.0));
        assert!((s.sd.unwrap() - 1.0).abs() < 1e-12);
        assert_eq!(Stat::of(&[]).mean, None);
    }
}
