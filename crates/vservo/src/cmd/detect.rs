//! `vservo detect …`: DETR detection and the PASCAL VOC devkit metric.

use crate::out;
use clap::Subcommand;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use vservo_detect::eval::{DetectionSource, EvalConfig, evaluate_voc, table};

/// `vservo detect` subcommands.
#[derive(Subcommand)]
pub enum DetectCommand {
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
        /// The image set: ImageSets/Main/<SPLIT>.txt.
        #[arg(long, default_value = "test")]
        split: String,
        /// IoU a detection needs to match a ground-truth box.
        #[arg(long, default_value_t = 0.5)]
        iou: f64,
        /// Score threshold of the reported precision, recall and F1.
        #[arg(long, default_value_t = 0.5)]
        score_threshold: f64,
        /// Output folder: eval.json, eval.md, pr_curves.png (and results/ for a detector).
        #[arg(long)]
        out: Option<PathBuf>,
        /// One line of JSON: {"classes": {"<name>": {"ap_07", "ap_all", "npos", …}}, "map_07", "map_all", …}.
        #[arg(long)]
        json: bool,
    },
}

/// Runs one `vservo detect` subcommand.
pub fn run(cmd: DetectCommand) -> anyhow::Result<()> {
    match cmd {
        DetectCommand::Eval {
            data,
            weights,
            detections,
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
            let source = match (&weights, &detections) {
                (_, Some(dir)) => DetectionSource::ResultsDir(dir),
                (Some(w), None) => {
                    detector = vservo_detect::Detr::load(vservo_detect::resolve_weights(w))?;
                    DetectionSource::Detector(&detector)
                }
                (None, None) => anyhow::bail!("give --weights DIR or --detections DIR"),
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
