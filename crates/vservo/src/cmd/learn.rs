//! `vservo learn …`: motion predictors (LSTM, BiLSTM, TCN, Transformer × MLP/KAN heads) and
//! classical baselines on the planner's dataset.

use crate::out;
use anyhow::Context;
use clap::{Args, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use vservo_learn::bench::{BenchConfig, BenchProgress, bench, markdown};
use vservo_learn::data::{DataConfig, Dataset, InputKind, TargetKind, load_dataset};
use vservo_learn::eval::{EvalReport, eval_on_dataset};
use vservo_learn::folder::train_folder;
use vservo_learn::models::ModelConfig;
use vservo_learn::train::{Progress, TrainConfig, load_model};

/// Prediction target.
#[derive(Copy, Clone, Debug, ValueEnum)]
pub enum TargetArg {
    /// p(t+h) − p(t): what a reviewer can rank (default).
    Displacement,
    /// p(t+h): the paper's reading.
    Absolute,
}

/// Relative input features per history step.
#[derive(Copy, Clone, Debug, ValueEnum)]
pub enum InputsArg {
    /// Offsets from the last sample (3 per step).
    Offsets,
    /// Standardised first, second and third differences: velocity, acceleration, jerk (9).
    Differences,
    /// Both (12).
    Both,
}

/// Protocol and training flags shared by train and bench; unset flags keep the preset's value.
#[derive(Args, Debug, Clone)]
pub struct ProtocolArgs {
    /// History window W (samples, 0.05 s apart).
    #[arg(long, default_value_t = 10)]
    window: usize,
    /// Horizons 1…H control periods predicted at once.
    #[arg(long, default_value_t = 10)]
    horizon: usize,
    /// Target kind.
    #[arg(long, value_enum, default_value = "displacement")]
    target: TargetArg,
    /// Relative input features.
    #[arg(long, value_enum, default_value = "both")]
    inputs: InputsArg,
    /// Leave the standardised absolute position out of the inputs.
    #[arg(long)]
    no_absolute: bool,
    /// Gaussian noise on the observed history (mm), to mimic a measured position.
    #[arg(long, default_value_t = 0.0)]
    noise_mm: f64,
    /// Maximum epochs (early stopping on validation may end sooner; a resumed run may extend it).
    #[arg(long)]
    epochs: Option<usize>,
    /// Optimiser-step budget (the cosine schedule spans it).
    #[arg(long)]
    max_steps: Option<usize>,
    /// Early-stopping patience, epochs.
    #[arg(long)]
    patience: Option<usize>,
    /// Batch size.
    #[arg(long)]
    batch_size: Option<usize>,
    /// Data-parallel replicas: each batch split over N single-threaded workers whose
    /// gradients are summed (the same gradient up to rounding). On 2 cores, 2 replicas train
    /// faster than one run on 2 threads; with `bench --jobs J`, J·N threads run at once.
    #[arg(long)]
    replicas: Option<usize>,
    /// Initial learning rate (cosine schedule, AdamW).
    #[arg(long)]
    lr: Option<f64>,
    /// Training windows per epoch, a fresh random subset each epoch (default all).
    #[arg(long)]
    max_train_windows: Option<usize>,
    /// Use only the first N trajectories of the dataset.
    #[arg(long)]
    trajectories: Option<usize>,
    /// KAN: grid intervals G.
    #[arg(long)]
    kan_grid: Option<usize>,
    /// KAN: spline order k.
    #[arg(long)]
    kan_order: Option<usize>,
    /// KAN: hidden width.
    #[arg(long)]
    kan_hidden: Option<usize>,
    /// KAN: update the grid to the data every N epochs (0 = never).
    #[arg(long)]
    kan_grid_update_every: Option<usize>,
    /// KAN: L1 regularisation weight λ_act.
    #[arg(long)]
    kan_lambda_act: Option<f64>,
    /// KAN: entropy regularisation weight λ_ent.
    #[arg(long)]
    kan_lambda_ent: Option<f64>,
}

impl ProtocolArgs {
    fn data(&self) -> DataConfig {
        DataConfig {
            window: self.window,
            horizon: self.horizon,
            target: match self.target {
                TargetArg::Displacement => TargetKind::Displacement,
                TargetArg::Absolute => TargetKind::Absolute,
            },
            inputs: match self.inputs {
                InputsArg::Offsets => InputKind::Offsets,
                InputsArg::Differences => InputKind::Differences,
                InputsArg::Both => InputKind::Both,
            },
            absolute_inputs: !self.no_absolute,
            noise_mm: self.noise_mm,
            ..DataConfig::default()
        }
    }
    fn train(&self, base: TrainConfig, seed: u64) -> TrainConfig {
        TrainConfig {
            epochs: self.epochs.unwrap_or(base.epochs),
            max_steps: self.max_steps.or(base.max_steps),
            patience: self.patience.unwrap_or(base.patience),
            batch_size: self.batch_size.unwrap_or(base.batch_size),
            replicas: self.replicas.unwrap_or(base.replicas),
            lr: self.lr.unwrap_or(base.lr),
            max_train_windows: self.max_train_windows.or(base.max_train_windows),
            grid_update_every: self.kan_grid_update_every.unwrap_or(base.grid_update_every),
            kan_lambda_act: self.kan_lambda_act.unwrap_or(base.kan_lambda_act),
            kan_lambda_ent: self.kan_lambda_ent.unwrap_or(base.kan_lambda_ent),
            seed,
            ..base
        }
    }
    fn model(&self, m: ModelConfig) -> ModelConfig {
        let d = m.clone();
        m.with_kan_grid(self.kan_grid.unwrap_or(d.kan_grid))
            .with_kan_order(self.kan_order.unwrap_or(d.kan_order))
            .with_kan_hidden(self.kan_hidden.unwrap_or(d.kan_hidden))
    }
    fn load(&self, path: &Path) -> anyhow::Result<Dataset> {
        let ds = load_dataset(path)?;
        Ok(match self.trajectories {
            Some(n) => ds.truncated(n)?,
            None => ds,
        })
    }
}

/// `vservo learn` subcommands.
#[derive(Subcommand)]
pub enum LearnCommand {
    /// Trains one predictor, with checkpoints every epoch (rerun the same command to resume,
    /// with a larger --epochs to extend).
    ///
    /// Example: vservo learn train --model bilstm-kan+ridge --data data/traj.parquet --out models/bilstm-kan
    Train {
        /// Model: {lstm,bilstm,tcn,transformer}-{mlp,kan}, `+ridge` to learn ridge's residual.
        #[arg(long)]
        model: String,
        /// Dataset from `vservo plan dataset` (Parquet or CSV).
        #[arg(long)]
        data: PathBuf,
        /// Output folder: model.safetensors, model.json, checkpoint.ckpt, history.json, eval.json, curves.png, prediction.png.
        #[arg(long)]
        out: PathBuf,
        /// Seed of initialisation and batch order.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Start afresh even if a checkpoint exists.
        #[arg(long)]
        no_resume: bool,
        #[command(flatten)]
        protocol: ProtocolArgs,
    },
    /// Evaluates a trained model on a dataset's test trajectories beside the five baselines
    /// fitted on the model's own training trajectories (per-horizon MSE, RMSE, p95, R²).
    ///
    /// Example: vservo learn eval --model models/bilstm-kan --data data/traj.parquet --json
    Eval {
        /// Model folder written by `vservo learn train`.
        #[arg(long)]
        model: PathBuf,
        /// Dataset; it must contain the model's training trajectories (by traj_id).
        #[arg(long)]
        data: PathBuf,
        /// One JSON object {"model", "horizons", "rmse_mm", "baselines"} instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Trains the models over several seeds with the baselines; writes bench.md,
    /// bench.json and PNG curves (the paper's Figs. 38-45).
    ///
    /// Example: vservo learn bench --data data/traj.parquet --out out/bench --quick
    Bench {
        /// Dataset (Parquet or CSV).
        #[arg(long)]
        data: PathBuf,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// The quick preset (150 trajectories, 6 epochs of 4096 windows, eight pure models)
        /// instead of the full one (all trajectories, 10,000 steps, with the +ridge variants).
        #[arg(long)]
        quick: bool,
        /// Comma-separated models (default: the preset's).
        #[arg(long)]
        models: Option<String>,
        /// Comma-separated seeds.
        #[arg(long, default_value = "0,1,2")]
        seeds: String,
        /// Runs trained at once, one thread each: 2 on a 2-core machine nearly halves the
        /// wall time with identical results (the latency column then times a busy machine).
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..))]
        jobs: u16,
        #[command(flatten)]
        protocol: ProtocolArgs,
    },
}

fn bar(len: u64) -> ProgressBar {
    ProgressBar::new(len).with_style(
        ProgressStyle::with_template("{spinner} {msg} [{elapsed_precise}] {wide_bar} {pos}/{len}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    )
}

/// Runs one `vservo learn` command.
pub fn run(cmd: LearnCommand) -> anyhow::Result<()> {
    let device = vservo_learn::default_device();
    match cmd {
        LearnCommand::Train {
            model,
            data,
            out: dir,
            seed,
            no_resume,
            protocol,
        } => {
            let ds = protocol.load(&data)?;
            let mcfg = protocol.model(ModelConfig::from_name(&model)?);
            let mut tcfg = protocol.train(TrainConfig::default(), seed);
            tcfg.resume = !no_resume;
            let pb = bar(tcfg.epochs as u64);
            pb.set_message(format!("training {model}"));
            let (tm, ev) = train_folder(
                &ds,
                &protocol.data(),
                &mcfg,
                &tcfg,
                &dir,
                &device,
                &mut |p| {
                    match p {
                        Progress::Batch {
                            epoch,
                            batch,
                            batches,
                            loss,
                            ..
                        } => {
                            pb.set_message(format!(
                                "{model} epoch {} batch {}/{} loss {loss:.4}",
                                epoch + 1,
                                batch + 1,
                                batches
                            ));
                        }
                        Progress::Epoch(s) => {
                            pb.set_position(s.epoch as u64 + 1);
                            out::say(
                                &pb,
                                format!(
                                    "epoch {:>3}  steps {:>6}  train MSE {:.4}  val MSE {:.4}  val R² disp {:.4}  val RMSE@H {:.2} mm",
                                    s.epoch + 1,
                                    s.steps,
                                    s.train_mse,
                                    s.val_mse,
                                    s.val_r2_disp,
                                    s.val_rmse_last_mm
                                ),
                            );
                        }
                        Progress::Resumed { epochs_done } => {
                            out::say(&pb, format!("resumed after {epochs_done} epochs"))
                        }
                        _ => {}
                    }
                    ControlFlow::Continue(())
                },
            )?;
            pb.finish_and_clear();
            let mut all = vec![&ev.model];
            all.extend(&ev.baselines);
            out::text(&format!(
                "{}stopped: {:?} after {} epochs, best epoch {}\nwrote {}\n",
                table(&all),
                tm.stop,
                tm.history.len(),
                tm.best_epoch + 1,
                dir.display()
            ))
        }
        LearnCommand::Eval { model, data, json } => {
            let tm = load_model(&model, &device)
                .with_context(|| format!("loading {}", model.display()))?;
            let ds = load_dataset(&data)?;
            let ev = eval_on_dataset(&tm, &ds, &device)?;
            if json {
                return out::json(&ev.summary());
            }
            let mut all = vec![&ev.model];
            all.extend(&ev.baselines);
            out::text(&table(&all))
        }
        LearnCommand::Bench {
            data,
            out: dir,
            quick,
            models,
            seeds,
            jobs,
            protocol,
        } => {
            let preset = if quick {
                BenchConfig::quick()
            } else {
                BenchConfig::full()
            };
            let ds = protocol.load(&data)?;
            let seeds: Vec<u64> = seeds
                .split(',')
                .map(|s| {
                    s.trim()
                        .parse::<u64>()
                        .with_context(|| format!("--seeds: `{s}` is not a seed"))
                })
                .collect::<anyhow::Result<_>>()?;
            let models: Vec<ModelConfig> = match models {
                Some(m) => m
                    .split(',')
                    .map(|n| ModelConfig::from_name(n.trim()))
                    .collect::<Result<_, _>>()?,
                None => preset.models.clone(),
            };
            let cfg = BenchConfig {
                data: protocol.data(),
                train: protocol.train(preset.train.clone(), 0),
                models: models.into_iter().map(|m| protocol.model(m)).collect(),
                seeds,
                out_dir: Some(dir.clone()),
                trajectories: protocol.trajectories.or(preset.trajectories),
                jobs: usize::from(jobs),
            };
            let runs = (cfg.models.len() * cfg.seeds.len()) as u64;
            let pb = bar(runs);
            let report = bench(&ds, &cfg, &device, &mut |p| {
                match p {
                    BenchProgress::Run {
                        model,
                        seed,
                        index,
                        total,
                    } => {
                        pb.set_position(*index as u64);
                        pb.set_message(format!("run {}/{total}: {model} seed {seed}", index + 1));
                    }
                    BenchProgress::Train(Progress::Epoch(s)) => pb.set_message(format!(
                        "epoch {} val RMSE@H {:.2} mm",
                        s.epoch + 1,
                        s.val_rmse_last_mm
                    )),
                    _ => {}
                }
                ControlFlow::Continue(())
            })?;
            // `bench` wrote the folder itself (`out_dir`).
            pb.finish_and_clear();
            out::text(&format!(
                "{}\nwrote {}/{{bench.md, bench.json, {}}}\n",
                markdown(&report),
                dir.display(),
                vservo_learn::bench::BENCH_FIGURES.join(", ")
            ))
        }
    }
}

fn table(reports: &[&EvalReport]) -> String {
    let mut s = String::from(
        "model               h   MSE (std)   RMSE (mm)   p95 (mm)   R² pos   R² disp\n",
    );
    for r in reports {
        for m in &r.metrics {
            s += &format!(
                "{:<18} {:>2} {:>11.5} {:>11.3} {:>10.3} {:>8.5} {:>9.5}\n",
                r.name, m.h, m.mse_std, m.rmse_mm, m.p95_mm, m.r2_pos, m.r2_disp
            );
        }
    }
    s
}
