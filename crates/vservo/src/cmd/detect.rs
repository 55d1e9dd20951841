//! `vservo detect …`: DETR detection and the PASCAL VOC devkit metric.

use crate::out;
use clap::Subcommand;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use vservo_detect::eval::{EvalConfig, table};
use vservo_detect::voc::{DetectionSource, evaluate_voc};

/// `vservo detect` subcommands.
#[derive(Subcommand)]
pub enum DetectCommand {
    /// Runs a DETR on one image and prints its detections (score > threshold, query order,
    /// boxes [x0, y0, x1, y1] in pixels of the image).
    ///
    /// Weights are a Hugging Face `DetrForObjectDetection` folder (config.json,
    /// model.safetensors, preprocessor_config.json) as `save_pretrained` writes it, or the
    /// name of a committed model (`small-detr`). `--threshold 0` keeps every query.
    ///
    /// Example: vservo detect infer --weights small-detr --image data/voc/JPEGImages/000001.png --out det.png
    Infer {
        /// DETR folder or committed model name.
        #[arg(long)]
        weights: String,
        /// Image file (PNG or JPEG).
        #[arg(long)]
        image: PathBuf,
        /// Keep detections whose score is above this.
        #[arg(long, default_value_t = 0.5)]
        threshold: f32,
        /// Write a PNG copy with the boxes drawn.
        #[arg(long)]
        out: Option<PathBuf>,
        /// One JSON object: {"width", "height", "detections": [{"query", "label", "class", "score", "box"}]}.
        #[arg(long)]
        json: bool,
    },
    /// Trains a DETR on a VOC folder (from scratch, or fine-tuned `--from` a DETR folder with a
    /// new class head when the classes differ): Hungarian set loss with auxiliary losses,
    /// AdamW (backbone at its own rate), global-norm clipping, flip and scale augmentation.
    /// A checkpoint is written every epoch; rerun the same command to resume.
    ///
    /// The data is a VOC folder (`--data`), or the simulator itself when the config has a
    /// `[stream]` table (seed, images_per_epoch, close_views, domain_randomization): every
    /// epoch then trains on new scenes, rendered on a background thread while the step runs
    /// (vservo_run::detector_data).
    ///
    /// Example: vservo detect train --data data/voc --out models/my-detr --config detr.toml
    Train {
        /// VOC folder (Annotations/, ImageSets/Main/<split>.txt, JPEGImages/); omit it when
        /// the config has a `[stream]` table.
        #[arg(long)]
        data: Option<PathBuf>,
        /// Output folder: the final model (HF layout), history.json, checkpoint/.
        #[arg(long)]
        out: PathBuf,
        /// Start from this DETR folder (fine-tuning) instead of random weights.
        #[arg(long)]
        from: Option<String>,
        /// TOML training settings (every field optional; see `vservo_detect::train::TrainConfig`),
        /// with an optional `[stream]` table (`vservo_run::detector_data::StreamConfig`).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Override the number of epochs.
        #[arg(long)]
        epochs: Option<usize>,
    },
    /// Evaluates detections on a VOC split with the devkit metric: per-class AP (VOC2007
    /// 11-point and all-point), mAP, precision/recall/F1 at a score threshold, max-F1, PR curves.
    ///
    /// `--detections DIR` reads the devkit results format, one file per class
    /// `comp4_det_<split>_<class>.txt` with lines `image_id score xmin ymin xmax ymax`
    /// (1-based inclusive pixels); it needs only Annotations/ and ImageSets/.
    ///
    /// Example: vservo detect eval --data data/voc --detections out/results --out out/eval
    Eval {
        /// VOC folder (Annotations/, ImageSets/Main/, JPEGImages/).
        #[arg(long)]
        data: PathBuf,
        /// A DETR folder (Hugging Face layout) or a committed model name (`small-detr`) to run
        /// on every image of the split, all queries kept.
        #[arg(
            long,
            conflicts_with = "detections",
            required_unless_present = "detections"
        )]
        weights: Option<String>,
        /// A folder of devkit results files to evaluate instead of running a detector.
        #[arg(long)]
        detections: Option<PathBuf>,
        /// Diagnostic: evaluate the training-only dense head of a checkpoint
        /// (`--weights OUT/checkpoint` of a run with `dense_aux`) as a one-stage detector, with
        /// per-class non-maximum suppression at this IoU, instead of the DETR decoder.
        #[arg(long, requires = "weights", value_name = "NMS_IOU")]
        dense: Option<f64>,
        /// The image set: ImageSets/Main/<SPLIT>.txt.
        #[arg(long, default_value = "test")]
        split: String,
        /// IoU a detection needs to match a ground-truth box.
        #[arg(long, default_value_t = 0.5)]
        iou: f64,
        /// Score threshold of the reported precision, recall and F1.
        #[arg(long, default_value_t = 0.5)]
        score_threshold: f64,
        /// Output folder: eval.json, eval.md, pr_curves.png, ap.png (per-class AP), f1.png (F1
        /// against the score threshold), and results/ for a detector.
        #[arg(long)]
        out: Option<PathBuf>,
        /// One line of JSON: {"classes": {"<name>": {"ap_07", "ap_all", "npos", …}}, "map_07", "map_all", …}.
        #[arg(long)]
        json: bool,
    },
    /// Measures single-image detection speed (pre-processing, forward, post-processing) on
    /// the first images of a VOC split: median and p90 per image, images/s, and the model's
    /// multiply-adds at its input size. Threads: RAYON_NUM_THREADS (default: all cores).
    ///
    /// Example: RAYON_NUM_THREADS=2 vservo detect bench --weights small-detr --data data/voc
    Bench {
        /// DETR folder or committed model name.
        #[arg(long)]
        weights: String,
        /// VOC folder whose images are timed.
        #[arg(long)]
        data: PathBuf,
        /// The image set: ImageSets/Main/<SPLIT>.txt.
        #[arg(long, default_value = "test")]
        split: String,
        /// Images to time.
        #[arg(long, default_value_t = 20)]
        images: usize,
        /// Timed rounds over them (after one warm-up round).
        #[arg(long, default_value_t = 5)]
        rounds: usize,
        /// One JSON object: {"images", "runs", "input", "gmacs", "median_ms", "p90_ms", "images_per_s", "threads", "fused"}
        /// (with --train: {"batch", "input", "runs", "median_ms", "p90_ms", "images_per_s", "loss", "first_loss", "threads"}).
        #[arg(long)]
        json: bool,
        /// Time the training step instead (forward with auxiliary outputs, Hungarian set loss,
        /// backward, clipping, AdamW) on a fixed batch of the split's first images, resized
        /// to the first of the config's `scales`; `--rounds` steps after one warm-up.
        /// tools/detect/torch_train_step.py times the same step in PyTorch.
        #[arg(long)]
        train: bool,
        /// With --train: images per step.
        #[arg(long, default_value_t = 4, requires = "train")]
        batch: usize,
        /// With --train: training settings (as `detect train --config`; `[stream]` ignored).
        #[arg(long, requires = "train")]
        config: Option<PathBuf>,
        /// Run the backbone through burn's convolutions and batch-norm (the path training
        /// differentiates) instead of the folded channels-last inference trunk, to compare them.
        #[arg(long, conflicts_with = "train")]
        module_path: bool,
    },
    /// Draws the training curves of one or more runs into one PNG: validation mAP and the last
    /// decoder layer's class, L1 and GIoU losses against training minutes (the epochs' own
    /// clocks). `--chain` puts each run after the one before it (a whole-frame run, then its
    /// fine-tuning: mAP against the total training time).
    ///
    /// A run is a training output folder (its history.json, or checkpoint/state.json while
    /// it trains), or a history.json file. `vservo detect train` draws the same figure as
    /// history.png beside its history.json (and in checkpoint/ after every epoch).
    ///
    /// Example: vservo detect history models/small-detr/history-whole-frames.json models/small-detr/history.json --chain --out curves.png
    History {
        /// Training output folders or history.json files, in order.
        #[arg(required = true, num_args = 1..)]
        runs: Vec<PathBuf>,
        /// Chain the runs in time instead of starting each at 0.
        #[arg(long)]
        chain: bool,
        /// Legend labels, one per run, comma-separated (default: each run's folder name).
        #[arg(long, value_delimiter = ',')]
        names: Vec<String>,
        /// The PNG to write.
        #[arg(long, default_value = "history.png")]
        out: PathBuf,
        /// One JSON object: {"out", "runs": [{"name", "epochs", "minutes", "best_val_map", "best_epoch", "final_val_map", "final_loss_ce"}]}.
        #[arg(long)]
        json: bool,
    },
}

/// Runs one `vservo detect` subcommand.
pub fn run(cmd: DetectCommand) -> anyhow::Result<()> {
    match cmd {
        DetectCommand::Bench {
            weights,
            data,
            split,
            images,
            rounds,
            json,
            train,
            batch,
            config,
            module_path,
        } => {
            if train {
                let mut cfg = match &config {
                    Some(p) => vservo_run::detector_data::Recipe::from_toml_file(p)?.train,
                    None => vservo_detect::train::TrainConfig::default(),
                };
                cfg.split = split;
                cfg.batch_size = batch;
                let from = vservo_detect::resolve_weights(&weights, None)?;
                let s = vservo_detect::step_speed::measure_step(&from, &data, &cfg, rounds)?;
                if json {
                    return out::json(&s);
                }
                return out::text(&format!(
                    "{} training steps of {} images at {}×{} ({} threads): median {:.0} ms, p90 {:.0} ms, {:.2} images/s, loss {:.3}\n",
                    s.runs,
                    s.batch,
                    s.input[1],
                    s.input[0],
                    s.threads,
                    s.median_ms,
                    s.p90_ms,
                    s.images_per_s,
                    s.loss
                ));
            }
            let mut detr =
                vservo_detect::Detr::load(vservo_detect::resolve_weights(&weights, None)?)?;
            if module_path {
                detr = detr.without_fused();
            }
            let s = vservo_detect::speed::measure_split(&detr, &data, &split, images, rounds)?;
            if json {
                out::json(&s)?;
            } else {
                out::text(&format!(
                    "{} runs on {} images at {}×{} ({:.2} GMACs, {} threads): median {:.1} ms, p90 {:.1} ms, {:.1} images/s\n",
                    s.runs,
                    s.images,
                    s.input[1],
                    s.input[0],
                    s.gmacs,
                    s.threads,
                    s.median_ms,
                    s.p90_ms,
                    s.images_per_s
                ))?;
            }
            Ok(())
        }
        DetectCommand::Train {
            data,
            out: dir,
            from,
            config,
            epochs,
        } => {
            let mut recipe = match &config {
                Some(p) => vservo_run::detector_data::Recipe::from_toml_file(p)?,
                None => vservo_run::detector_data::Recipe::default(),
            };
            if let Some(e) = epochs {
                recipe.train.epochs = e;
            }
            let from = from
                .map(|f| vservo_detect::resolve_weights(&f, None))
                .transpose()?;
            let bar = ProgressBar::new(0).with_style(
                ProgressStyle::with_template(
                    "epoch {msg} {pos}/{len} images [{elapsed_precise}, eta {eta}] {wide_bar}",
                )
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
            );
            let mut hook = |p: &vservo_detect::train::Progress| {
                use vservo_detect::train::Progress;
                match p {
                    Progress::Resumed { epochs_done } => {
                        out::say(&bar, format!("resumed after {epochs_done} epochs"));
                    }
                    Progress::Batch {
                        epoch,
                        images,
                        total,
                        loss,
                    } => {
                        bar.set_length(*total as u64);
                        bar.set_position(*images as u64);
                        bar.set_message(format!("{epoch} loss {loss:.3}"));
                    }
                    Progress::Epoch(s) => out::say(
                        &bar,
                        format!(
                            "epoch {:>3}  loss {:.4}  ce {:.4}  l1 {:.4}  giou {:.4}  {:.0} s{}",
                            s.epoch,
                            s.loss,
                            s.loss_ce,
                            s.loss_bbox,
                            s.loss_giou,
                            s.seconds,
                            s.val_map
                                .map_or(String::new(), |m| format!("  val mAP {m:.4}"))
                        ),
                    ),
                }
                std::ops::ControlFlow::Continue(())
            };
            let rep = vservo_run::detector_data::train_detector(
                data.as_deref(),
                &recipe,
                &dir,
                from.as_deref(),
                &mut hook,
            )?;
            bar.finish_and_clear();
            out::text(&format!(
                "trained {} epochs in {:.0} s; model in {}\n",
                rep.history.len(),
                rep.seconds,
                rep.out.display()
            ))
        }
        DetectCommand::History {
            runs,
            chain,
            names,
            out: png,
            json,
        } => {
            let runs = vservo_detect::train::history_figure(&runs, &names, chain, &png)?;
            let rows: Vec<_> = runs.iter().map(|r| r.summary()).collect();
            if json {
                return out::json(&serde_json::json!({"out": png, "runs": rows}));
            }
            let f = |v: Option<f64>| v.map_or("—".into(), |v| format!("{v:.3}"));
            let mut s = String::new();
            for r in &rows {
                s += &format!(
                    "{}: {} epochs, {:.1} min, validation mAP best {} (epoch {}), final {}; final class loss {}\n",
                    r.name,
                    r.epochs,
                    r.minutes,
                    f(r.best_val_map),
                    r.best_epoch.map_or("—".into(), |e| e.to_string()),
                    f(r.final_val_map),
                    f(r.final_loss_ce),
                );
            }
            s += &format!("wrote {}\n", png.display());
            out::text(&s)
        }
        DetectCommand::Infer {
            weights,
            image,
            threshold,
            out: annotated,
            json,
        } => {
            let detr = vservo_detect::Detr::load(vservo_detect::resolve_weights(&weights, None)?)?;
            let rep =
                vservo_detect::infer::infer_file(&detr, &image, threshold, annotated.as_deref())?;
            if json {
                return out::json(&rep);
            }
            let mut s = format!(
                "{}: {}×{}, {} detections above {threshold}\n",
                image.display(),
                rep.width,
                rep.height,
                rep.detections.len()
            );
            for d in &rep.detections {
                let [x0, y0, x1, y1] = d.box_xyxy;
                s += &format!(
                    "  query {:>3}  {:<14} {:.3}  [{x0:.1}, {y0:.1}, {x1:.1}, {y1:.1}]\n",
                    d.query, d.class_name, d.score
                );
            }
            if let Some(p) = &annotated {
                s += &format!("wrote {}\n", p.display());
            }
            out::text(&s)
        }
        DetectCommand::Eval {
            data,
            weights,
            detections,
            dense,
            split,
            iou,
            score_threshold,
            out: out_dir,
            json,
        } => {
            let cfg = EvalConfig {
                iou_threshold: iou,
                score_threshold,
            };
            let bar = ProgressBar::new(0).with_style(
                ProgressStyle::with_template(
                    "{spinner} detecting {pos}/{len} images [{elapsed_precise}, eta {eta}] {wide_bar}",
                )
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
            );
            let mut progress = |done: usize, total: usize| {
                bar.set_length(total as u64);
                bar.set_position(done as u64);
            };
            let detector;
            let dense_detector;
            let source = match (&weights, &detections, dense) {
                (_, Some(dir), _) => DetectionSource::ResultsDir(dir),
                (Some(w), None, Some(nms_iou)) => {
                    dense_detector = vservo_detect::dense::DenseDetector::load(
                        &vservo_detect::resolve_weights(w, None)?,
                        nms_iou,
                    )?;
                    DetectionSource::Detector(&dense_detector)
                }
                (Some(w), None, None) => {
                    detector = vservo_detect::Detr::load(vservo_detect::resolve_weights(w, None)?)?;
                    DetectionSource::Detector(&detector)
                }
                (None, None, _) => anyhow::bail!("give --weights DIR or --detections DIR"),
            };
            let ev = evaluate_voc(
                &data,
                &split,
                &source,
                &cfg,
                out_dir.as_deref(),
                &mut progress,
            )?;
            bar.finish_and_clear();
            for c in &ev.missing_results {
                eprintln!("note: no results file for class {c} (evaluated as no detections)");
            }
            if json {
                return out::json(&ev.report.summary_json());
            }
            let mut s = format!(
                "VOC devkit evaluation of {} ({} images, split {split}):\n\n",
                data.display(),
                ev.report.images
            );
            s += &table(&ev.report);
            for p in &ev.written {
                s += &format!("wrote {}\n", p.display());
            }
            out::text(&s)
        }
    }
}
