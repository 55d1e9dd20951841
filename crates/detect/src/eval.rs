//! The PASCAL VOC detection metric, exactly as the devkit computes it (Everingham et al.,
//! "The PASCAL Visual Object Classes (VOC) Challenge", IJCV 88, 2010; `VOCevaldet.m` of the
//! VOC2007 devkit and its Python port `voc_eval.py`, as in py-faster-rcnn, detectron2 and
//! mmdetection), plus F1 and PR curves (the paper's Table 6 and Figs. 21-33).
//!
//! Boxes here are in the devkit's own numbers: `[xmin, ymin, xmax, ymax]` inclusive pixel
//! indices as in the annotation XML and the results files, so a box's width is
//! `xmax − xmin + 1` (the "+1 pixel" convention). Per class `c`:
//!
//! 1. `npos` = number of ground-truth boxes of `c` not marked `difficult`.
//! 2. Detections of `c` are sorted by score, descending (a stable sort: equal scores keep
//!    their input order, as MATLAB's `sort`).
//! 3. Each detection, in that order, takes the ground truth of `c` in its image with the
//!    highest IoU (the first such box on ties), `IoU = |∩| / |∪|` with `+1` widths. If
//!    `IoU ≥ 0.5`: a difficult box makes the detection ignored (neither TP nor FP); a box not
//!    yet matched makes it a TP and marks the box; an already matched box makes it an FP
//!    (duplicate). Otherwise it is an FP.
//! 4. Cumulative sums give `recall = TP / npos` and `precision = TP / max(TP + FP, ε)` (ε the
//!    `f64` machine epsilon: an ignored detection before the first TP/FP gives 0/0 → 0).
//! 5. AP, VOC2007 11-point rule: `AP = Σ_{i=0}^{10} p(t_i) / 11`, `t_i = i · 0.1` in `f64`,
//!    `p(t) = max{precision_k : recall_k ≥ t}` (0 when empty).
//!    AP, all-point rule (VOC2010+): area under the precision envelope
//!    `Σ (r_{k+1} − r_k) · p̂_{k+1}` over the points where recall changes, with the curve
//!    padded by (0, 0) and (1, 0) and `p̂` the running maximum from the right.
//! 6. mAP = the mean AP over classes with `npos > 0`; a class without ground truth has no
//!    AP (`None`) and is left out.
//!
//! Where the MATLAB devkit differs: (a) its thresholds come from MATLAB's `0:0.1:1`, which
//! computes the upper half from the end (`1 − k·0.1`), so `t_6 = 0.6` and `t_7 = 0.7` are the
//! doubles nearest 0.6 and 0.7 while `6 · 0.1 = 0.6000000000000001` and
//! `7 · 0.1 = 0.7000000000000001` here (as detectron2 and mmdetection, via `np.arange`); a
//! recall of exactly 3/5 then counts at `t = 0.6` in MATLAB and not here (see the test
//! `matlab_thresholds_differ_at_recall_three_fifths`: 9.125/11 here, 9.5/11 in MATLAB).
//! (b) MATLAB only scans boxes that overlap (`iw > 0` and `ih > 0`); with a threshold > 0 this
//! changes nothing. (c) The Python port compares `IoU > 0.5` where MATLAB (and this module)
//! uses `IoU ≥ 0.5`. (d) numpy's `argsort` is not stable and its `sum` is pairwise, so tied
//! scores may be ordered differently and the last bits of an AP may differ.
//!
//! F1 (beyond the devkit): at a score threshold `s`, the detections with `score ≥ s` give
//! `P`, `R` and `F1 = 2PR / (P + R)` (0 when `P + R = 0`); max-F1 is the best F1 over the
//! achievable thresholds (the last detection of each run of equal scores).

use crate::error::{Error, Result};
use std::collections::{BTreeSet, HashMap};
use std::fmt::Write as _;
use std::path::Path;
use vservo_plot::{Panel, Series, figure};

/// A ground-truth box in devkit coordinates.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct GroundTruth {
    /// Image id.
    pub image: String,
    /// Class name.
    pub class: String,
    /// `[xmin, ymin, xmax, ymax]`, inclusive pixel indices (as in the XML).
    pub bbox: [f64; 4],
    /// Marked difficult: never counted, detections on it ignored.
    pub difficult: bool,
}

/// A detection in devkit coordinates.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Detection {
    /// Image id.
    pub image: String,
    /// Class name.
    pub class: String,
    /// Confidence; higher first.
    pub score: f64,
    /// `[xmin, ymin, xmax, ymax]`, inclusive pixel indices (as in a results file).
    pub bbox: [f64; 4],
}

/// Settings of the evaluation.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalConfig {
    /// IoU a detection needs to match a ground-truth box, in (0, 1] (default 0.5, VOC).
    pub iou_threshold: f64,
    /// Score threshold of the reported precision, recall and F1 (default 0.5).
    pub score_threshold: f64,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            iou_threshold: 0.5,
            score_threshold: 0.5,
        }
    }
}

impl EvalConfig {
    /// Checks the ranges.
    ///
    /// # Errors
    /// [`Error::Invalid`] naming the field.
    pub fn validate(&self) -> Result<()> {
        if !(self.iou_threshold > 0.0 && self.iou_threshold <= 1.0) {
            return Err(Error::Invalid {
                what: "IoU threshold".into(),
                value: self.iou_threshold.to_string(),
                expected: "in (0, 1]".into(),
            });
        }
        if !self.score_threshold.is_finite() {
            return Err(Error::Invalid {
                what: "score threshold".into(),
                value: self.score_threshold.to_string(),
                expected: "finite".into(),
            });
        }
        Ok(())
    }
}

/// Precision, recall and F1 at one score threshold.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct F1Point {
    /// Score threshold (detections with `score ≥` it are kept).
    pub score: f64,
    /// Precision `TP / (TP + FP)` (0 with no detection kept).
    pub precision: f64,
    /// Recall `TP / npos`.
    pub recall: f64,
    /// `2PR / (P + R)`, 0 when `P + R = 0`.
    pub f1: f64,
}

/// The evaluation of one class.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ClassEval {
    /// Class name.
    pub name: String,
    /// Non-difficult ground-truth boxes.
    pub npos: usize,
    /// Difficult ground-truth boxes.
    pub difficult: usize,
    /// Detections of the class.
    pub detections: usize,
    /// True positives over all detections.
    pub tp: usize,
    /// False positives over all detections.
    pub fp: usize,
    /// AP by the VOC2007 11-point rule; `None` when `npos = 0`.
    pub ap_07: Option<f64>,
    /// AP by the all-point rule; `None` when `npos = 0`.
    pub ap_all: Option<f64>,
    /// Precision, recall, F1 at the configured score threshold; `None` when `npos = 0`.
    pub at_threshold: Option<F1Point>,
    /// The best F1 over achievable thresholds; `None` when `npos = 0` or no detection.
    pub max_f1: Option<F1Point>,
    /// Scores in evaluation order (descending).
    #[serde(skip)]
    pub scores: Vec<f64>,
    /// Cumulative precision after each detection.
    #[serde(skip)]
    pub precision: Vec<f64>,
    /// Cumulative recall after each detection (empty when `npos = 0`).
    #[serde(skip)]
    pub recall: Vec<f64>,
}

/// The evaluation of a detector on an image set.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct EvalReport {
    /// Images evaluated.
    pub images: usize,
    /// The settings used.
    pub config: EvalConfig,
    /// Per class, sorted by name: every class with ground truth or detections.
    pub classes: Vec<ClassEval>,
    /// Mean 11-point AP over classes with ground truth; `None` when there are none.
    pub map_07: Option<f64>,
    /// Mean all-point AP over classes with ground truth.
    pub map_all: Option<f64>,
}

/// IoU of two boxes in inclusive pixel indices (`+1` widths), as the devkit computes it.
#[must_use]
pub fn devkit_iou(a: [f64; 4], b: [f64; 4]) -> f64 {
    let iw = (a[2].min(b[2]) - a[0].max(b[0]) + 1.0).max(0.0);
    let ih = (a[3].min(b[3]) - a[1].max(b[1]) + 1.0).max(0.0);
    let inter = iw * ih;
    let union = (a[2] - a[0] + 1.0) * (a[3] - a[1] + 1.0)
        + (b[2] - b[0] + 1.0) * (b[3] - b[1] + 1.0)
        - inter;
    inter / union
}

/// VOC2007 11-point AP of a PR curve (`recall`, `precision` after each detection).
#[must_use]
pub fn average_precision_07(recall: &[f64], precision: &[f64]) -> f64 {
    let mut ap = 0.0;
    for i in 0..=10 {
        let t = f64::from(i) * 0.1;
        let p = recall
            .iter()
            .zip(precision)
            .filter(|(r, _)| **r >= t)
            .map(|(_, p)| *p)
            .fold(None, |m: Option<f64>, p| Some(m.map_or(p, |m| m.max(p))))
            .unwrap_or(0.0);
        ap += p / 11.0;
    }
    ap
}

/// All-point AP (area under the precision envelope) of a PR curve.
#[must_use]
pub fn average_precision_all(recall: &[f64], precision: &[f64]) -> f64 {
    let n = recall.len().min(precision.len());
    let mut mrec = Vec::with_capacity(n + 2);
    mrec.push(0.0);
    mrec.extend_from_slice(&recall[..n]);
    mrec.push(1.0);
    let mut mpre = Vec::with_capacity(n + 2);
    mpre.push(0.0);
    mpre.extend_from_slice(&precision[..n]);
    mpre.push(0.0);
    for i in (1..mpre.len()).rev() {
        mpre[i - 1] = mpre[i - 1].max(mpre[i]);
    }
    let mut ap = 0.0;
    for i in 0..mrec.len() - 1 {
        if mrec[i + 1] != mrec[i] {
            ap += (mrec[i + 1] - mrec[i]) * mpre[i + 1];
        }
    }
    ap
}

/// Precision `TP / (TP + FP)` of the kept detections, as the PR curve has it: a detection on a
/// difficult box is neither (the devkit ignores it), so it does not lower the precision.
fn f1_point(score: f64, tp: f64, fp: f64, npos: usize) -> F1Point {
    let precision = if tp + fp > 0.0 { tp / (tp + fp) } else { 0.0 };
    let recall = tp / npos as f64;
    F1Point {
        score,
        precision,
        recall,
        f1: f1(precision, recall),
    }
}

/// `2PR / (P + R)`, 0 when `P + R = 0`.
fn f1(precision: f64, recall: f64) -> f64 {
    if precision + recall > 0.0 {
        2.0 * precision * recall / (precision + recall)
    } else {
        0.0
    }
}

fn check_box(what: &str, image: &str, b: [f64; 4]) -> Result<()> {
    if !(b.iter().all(|x| x.is_finite()) && b[2] - b[0] + 1.0 >= 0.0 && b[3] - b[1] + 1.0 >= 0.0) {
        return Err(Error::Invalid {
            what: format!("{what} box in image {image}"),
            value: format!("{b:?}"),
            expected: "finite [xmin, ymin, xmax, ymax] with xmax ≥ xmin − 1, ymax ≥ ymin − 1"
                .into(),
        });
    }
    Ok(())
}

/// Evaluates `detections` against the ground truth `gt` of the image set `images`.
///
/// # Errors
/// [`Error::UnknownImage`] for a detection (or ground truth) whose image is not in `images`;
/// [`Error::Invalid`] for a bad config, a non-finite score or an inverted or non-finite box.
pub fn evaluate(
    images: &[String],
    gt: &[GroundTruth],
    detections: &[Detection],
    cfg: &EvalConfig,
) -> Result<EvalReport> {
    cfg.validate()?;
    let index: HashMap<&str, usize> = images
        .iter()
        .enumerate()
        .map(|(k, id)| (id.as_str(), k))
        .collect();
    for g in gt {
        if !index.contains_key(g.image.as_str()) {
            return Err(Error::UnknownImage {
                image: g.image.clone(),
                class: g.class.clone(),
            });
        }
        check_box("ground-truth", &g.image, g.bbox)?;
    }
    for d in detections {
        if !index.contains_key(d.image.as_str()) {
            return Err(Error::UnknownImage {
                image: d.image.clone(),
                class: d.class.clone(),
            });
        }
        if !d.score.is_finite() {
            return Err(Error::Invalid {
                what: format!("score of a {} detection in image {}", d.class, d.image),
                value: d.score.to_string(),
                expected: "finite".into(),
            });
        }
        check_box("detection", &d.image, d.bbox)?;
    }
    let names: BTreeSet<&str> = gt
        .iter()
        .map(|g| g.class.as_str())
        .chain(detections.iter().map(|d| d.class.as_str()))
        .collect();
    let classes: Vec<ClassEval> = names
        .into_iter()
        .map(|c| evaluate_class(c, &index, gt, detections, cfg))
        .collect();
    let with_gt: Vec<&ClassEval> = classes.iter().filter(|c| c.npos > 0).collect();
    let mean = |f: fn(&ClassEval) -> Option<f64>| {
        (!with_gt.is_empty()).then(|| {
            with_gt.iter().map(|c| f(c).unwrap_or(0.0)).sum::<f64>() / with_gt.len() as f64
        })
    };
    Ok(EvalReport {
        images: images.len(),
        config: *cfg,
        map_07: mean(|c| c.ap_07),
        map_all: mean(|c| c.ap_all),
        classes,
    })
}

/// One class: steps 1-5 of the module doc.
fn evaluate_class(
    class: &str,
    index: &HashMap<&str, usize>,
    gt: &[GroundTruth],
    detections: &[Detection],
    cfg: &EvalConfig,
) -> ClassEval {
    // Ground truth of the class, per image: (box, difficult, already matched).
    let mut per_image: Vec<Vec<([f64; 4], bool, bool)>> = vec![Vec::new(); index.len()];
    let (mut npos, mut difficult) = (0, 0);
    for g in gt.iter().filter(|g| g.class == class) {
        per_image[index[g.image.as_str()]].push((g.bbox, g.difficult, false));
        if g.difficult {
            difficult += 1;
        } else {
            npos += 1;
        }
    }
    let mut dets: Vec<&Detection> = detections.iter().filter(|d| d.class == class).collect();
    dets.sort_by(|a, b| b.score.total_cmp(&a.score));

    let (mut tp, mut fp) = (0usize, 0usize);
    let mut cum_tp = Vec::with_capacity(dets.len());
    let mut cum_fp = Vec::with_capacity(dets.len());
    for d in &dets {
        let boxes = &mut per_image[index[d.image.as_str()]];
        let mut best: Option<(usize, f64)> = None;
        for (j, (b, _, _)) in boxes.iter().enumerate() {
            let ov = devkit_iou(d.bbox, *b);
            if best.is_none_or(|(_, m)| ov > m) {
                best = Some((j, ov));
            }
        }
        match best {
            Some((j, ov)) if ov >= cfg.iou_threshold => {
                let (_, is_difficult, matched) = &mut boxes[j];
                if !*is_difficult {
                    if *matched {
                        fp += 1;
                    } else {
                        tp += 1;
                        *matched = true;
                    }
                }
            }
            _ => fp += 1,
        }
        cum_tp.push(tp as f64);
        cum_fp.push(fp as f64);
    }
    let precision: Vec<f64> = cum_tp
        .iter()
        .zip(&cum_fp)
        .map(|(t, f)| t / (t + f).max(f64::EPSILON))
        .collect();
    let scores: Vec<f64> = dets.iter().map(|d| d.score).collect();
    let mut out = ClassEval {
        name: class.to_string(),
        npos,
        difficult,
        detections: dets.len(),
        tp,
        fp,
        ap_07: None,
        ap_all: None,
        at_threshold: None,
        max_f1: None,
        scores,
        precision,
        recall: Vec::new(),
    };
    if npos == 0 {
        return out;
    }
    out.recall = cum_tp.iter().map(|t| t / npos as f64).collect();
    out.ap_07 = Some(average_precision_07(&out.recall, &out.precision));
    out.ap_all = Some(average_precision_all(&out.recall, &out.precision));
    // Detections kept at a threshold s: those with score ≥ s, a prefix of the sorted list.
    let kept = out
        .scores
        .iter()
        .take_while(|&&s| s >= cfg.score_threshold)
        .count();
    let (tp_kept, fp_kept) = match kept {
        0 => (0.0, 0.0),
        k => (cum_tp[k - 1], cum_fp[k - 1]),
    };
    out.at_threshold = Some(f1_point(cfg.score_threshold, tp_kept, fp_kept, npos));
    for (k, &score) in out.scores.iter().enumerate() {
        // Only the end of a run of equal scores is an achievable threshold.
        if out.scores.get(k + 1) == Some(&score) {
            continue;
        }
        let p = f1_point(score, cum_tp[k], cum_fp[k], npos);
        if out.max_f1.is_none_or(|m| p.f1 > m.f1) {
            out.max_f1 = Some(p);
        }
    }
    out
}

fn fmt_opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "—".to_string(), |x| format!("{x:.digits$}"))
}

/// The per-class table (Markdown): npos, detections, AP (11-point and all-point), P/R/F1 at
/// the score threshold, max-F1 and its score, and the mAP line.
#[must_use]
pub fn table(report: &EvalReport) -> String {
    let mut s = String::new();
    let t = report.config.score_threshold;
    let _ = writeln!(
        s,
        "| class | npos | diff. | dets | AP07 | AP all | P@{t} | R@{t} | F1@{t} | max F1 | at score |"
    );
    let _ = writeln!(s, "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for c in &report.classes {
        let a = c.at_threshold;
        let m = c.max_f1;
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            c.name,
            c.npos,
            c.difficult,
            c.detections,
            fmt_opt(c.ap_07, 4),
            fmt_opt(c.ap_all, 4),
            fmt_opt(a.map(|a| a.precision), 3),
            fmt_opt(a.map(|a| a.recall), 3),
            fmt_opt(a.map(|a| a.f1), 3),
            fmt_opt(m.map(|m| m.f1), 3),
            fmt_opt(m.map(|m| m.score), 3),
        );
    }
    let _ = writeln!(
        s,
        "| **mAP** ({} classes with ground truth, {} images, IoU ≥ {}) | | | | **{}** | **{}** | | | | | |",
        report.classes.iter().filter(|c| c.npos > 0).count(),
        report.images,
        report.config.iou_threshold,
        fmt_opt(report.map_07, 4),
        fmt_opt(report.map_all, 4),
    );
    s
}

/// Draws the PR curves (one panel per class with ground truth: the raw curve and the
/// all-point envelope whose area is AP) and writes the PNG to `path` atomically.
///
/// # Errors
/// [`Error::Plot`] when drawing or writing fails, or when no class has ground truth.
pub fn plot_pr_curves(report: &EvalReport, path: &Path) -> Result<()> {
    let mut panels = Vec::new();
    for c in report.classes.iter().filter(|c| c.npos > 0) {
        let raw: Vec<(f64, f64)> = c
            .recall
            .iter()
            .copied()
            .zip(c.precision.iter().copied())
            .collect();
        let mut env = c.precision.clone();
        for i in (1..env.len()).rev() {
            env[i - 1] = env[i - 1].max(env[i]);
        }
        let mut step = Vec::with_capacity(2 * env.len() + 2);
        let mut prev_r = 0.0;
        for (r, p) in c.recall.iter().zip(&env) {
            step.push((prev_r, *p));
            step.push((*r, *p));
            prev_r = *r;
        }
        let title = format!(
            "{}: AP {} (11-pt {})",
            c.name,
            fmt_opt(c.ap_all, 3),
            fmt_opt(c.ap_07, 3)
        );
        panels.push(
            Panel::new(title, "recall", "precision")
                .with(Series::line("precision", raw))
                .with(Series::line("envelope", step)),
        );
    }
    let title = format!(
        "PR curves, IoU ≥ {}: mAP {} (11-point {})",
        report.config.iou_threshold,
        fmt_opt(report.map_all, 3),
        fmt_opt(report.map_07, 3)
    );
    if panels.is_empty() {
        return Err(Error::Plot(vservo_plot::Error::Empty(format!(
            "{}: no class has ground truth",
            path.display()
        ))));
    }
    figure(path, &title, &panels, 3, (420, 340))?;
    Ok(())
}

/// Draws the per-class AP as grouped bars (VOC07 11-point and all-point; the paper's Fig. 22)
/// and writes the PNG to `path` atomically.
///
/// # Errors
/// [`Error::Plot`] when drawing or writing fails, or when no class has ground truth.
pub fn plot_ap(report: &EvalReport, path: &Path) -> Result<()> {
    let classes: Vec<&ClassEval> = report.classes.iter().filter(|c| c.npos > 0).collect();
    if classes.is_empty() {
        return Err(Error::Plot(vservo_plot::Error::Empty(format!(
            "{}: no class has ground truth",
            path.display()
        ))));
    }
    let bars = |ap: fn(&ClassEval) -> Option<f64>| -> Vec<(f64, f64)> {
        classes
            .iter()
            .enumerate()
            .map(|(i, c)| (i as f64, ap(c).unwrap_or(0.0)))
            .collect()
    };
    let panel = Panel::new(
        format!(
            "per-class AP, IoU ≥ {}, {} images",
            report.config.iou_threshold, report.images
        ),
        "class",
        "AP",
    )
    .with(Series::bars(
        format!("11-point (mAP {})", fmt_opt(report.map_07, 3)),
        bars(|c| c.ap_07),
    ))
    .with(Series::bars(
        format!("all-point (mAP {})", fmt_opt(report.map_all, 3)),
        bars(|c| c.ap_all),
    ))
    .categories(classes.iter().map(|c| c.name.clone()).collect());
    let title = format!("AP per class: mAP {}", fmt_opt(report.map_07, 3));
    figure(
        path,
        &title,
        &[panel],
        1,
        (140 + 90 * classes.len() as u32, 420),
    )?;
    Ok(())
}

/// `(score threshold, F1)` of a class at each distinct score (the last detection of a run of
/// equal scores, where that threshold keeps all of them), in ascending score.
#[must_use]
pub fn f1_curve(c: &ClassEval) -> Vec<(f64, f64)> {
    let n = c.scores.len().min(c.precision.len()).min(c.recall.len());
    let mut pts: Vec<(f64, f64)> = (0..n)
        .filter(|&i| i + 1 == n || c.scores[i + 1] != c.scores[i])
        .map(|i| (c.scores[i], f1(c.precision[i], c.recall[i])))
        .collect();
    pts.reverse();
    pts
}

/// Draws each class's F1 against the score threshold (the paper's Fig. 23) and writes the PNG
/// to `path` atomically.
///
/// # Errors
/// [`Error::Plot`] when drawing or writing fails, or when no class has ground truth and
/// detections.
pub fn plot_f1(report: &EvalReport, path: &Path) -> Result<()> {
    let mut panel = Panel::new("F1 against the score threshold", "score threshold", "F1");
    for c in report.classes.iter().filter(|c| c.npos > 0) {
        let pts = f1_curve(c);
        if pts.is_empty() {
            continue;
        }
        let best = c.max_f1.map_or(String::new(), |m| {
            format!(" (max {:.2} at {:.2})", m.f1, m.score)
        });
        panel = panel.with(Series::line(format!("{}{best}", c.name), pts));
    }
    if panel.series.is_empty() {
        return Err(Error::Plot(vservo_plot::Error::Empty(format!(
            "{}: no class has ground truth and detections",
            path.display()
        ))));
    }
    figure(path, "F1 per class", &[panel], 1, (760, 480))?;
    Ok(())
}

impl EvalReport {
    /// The machine summary: `{"classes": {"<name>": {"ap_07", "ap_all", "npos", …}, …},
    /// "map_07", "map_all", …}` (`null` for a class without ground truth).
    #[must_use]
    pub fn summary_json(&self) -> serde_json::Value {
        let classes: serde_json::Map<String, serde_json::Value> = self
            .classes
            .iter()
            .map(|c| {
                (
                    c.name.clone(),
                    serde_json::json!({
                        "ap_07": c.ap_07,
                        "ap_all": c.ap_all,
                        "npos": c.npos,
                        "difficult": c.difficult,
                        "detections": c.detections,
                        "tp": c.tp,
                        "fp": c.fp,
                        "at_threshold": c.at_threshold,
                        "max_f1": c.max_f1,
                    }),
                )
            })
            .collect();
        serde_json::json!({
            "classes": classes,
            "map_07": self.map_07,
            "map_all": self.map_all,
            "images": self.images,
            "iou_threshold": self.config.iou_threshold,
            "score_threshold": self.config.score_threshold,
        })
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    fn gt(image: &str, b: [f64; 4]) -> GroundTruth {
        GroundTruth {
            image: image.into(),
            class: "a".into(),
            bbox: b,
            difficult: false,
        }
    }
    fn det(image: &str, score: f64, b: [f64; 4]) -> Detection {
        Detection {
            image: image.into(),
            class: "a".into(),
            score,
            bbox: b,
        }
    }
    fn ids(n: usize) -> Vec<String> {
        (1..=n).map(|i| i.to_string()).collect()
    }
    fn close(a: f64, b: f64) {
        assert!((a - b).abs() < 1e-12, "{a} vs {b}");
    }

    /// The issue's hand-checkable vectors.
    #[test]
    fn issue_vectors() {
        let g = vec![
            gt("1", [0.0, 0.0, 9.0, 9.0]),
            gt("1", [20.0, 20.0, 29.0, 29.0]),
            gt("2", [0.0, 0.0, 9.0, 9.0]),
        ];
        let d = vec![
            det("1", 0.9, [0.0, 0.0, 9.0, 9.0]),
            det("1", 0.8, [0.0, 0.0, 9.0, 9.0]),
            det("2", 0.7, [50.0, 50.0, 59.0, 59.0]),
            det("1", 0.6, [20.0, 20.0, 29.0, 29.0]),
            det("2", 0.5, [0.0, 0.0, 9.0, 9.0]),
        ];
        let r = evaluate(&ids(2), &g, &d, &EvalConfig::default()).unwrap();
        let c = &r.classes[0];
        assert_eq!((c.npos, c.tp, c.fp), (3, 3, 2));
        close(c.ap_all.unwrap(), 11.0 / 15.0);
        close(c.ap_07.unwrap(), 8.2 / 11.0);
        close(r.map_all.unwrap(), 11.0 / 15.0);
        // Same input in another order: the sort makes it the same.
        let mut rev = d.clone();
        rev.reverse();
        let r2 = evaluate(&ids(2), &g, &rev, &EvalConfig::default()).unwrap();
        assert_eq!(r2.classes[0].ap_all, c.ap_all);
        // At score ≥ 0.5 all five are kept: P = 3/5, R = 1, F1 = 0.75.
        let a = c.at_threshold.unwrap();
        close(a.precision, 0.6);
        close(a.f1, 0.75);
        // max F1 over thresholds: 0.9 → P 1, R 1/3, F1 0.5; 0.5 → 0.75.
        close(c.max_f1.unwrap().f1, 0.75);
        close(c.max_f1.unwrap().score, 0.5);
    }

    /// A difficult box: the detection on it is ignored (no TP, no FP), npos counts only the
    /// other box, and the 0/0 precision of the first (ignored) point is 0, not NaN.
    #[test]
    fn difficult_is_ignored() {
        let mut hard = gt("1", [0.0, 0.0, 9.0, 9.0]);
        hard.difficult = true;
        let g = vec![hard, gt("1", [20.0, 20.0, 29.0, 29.0])];
        let d = vec![
            det("1", 0.9, [0.0, 0.0, 9.0, 9.0]),
            det("1", 0.8, [20.0, 20.0, 29.0, 29.0]),
            det("1", 0.7, [100.0, 100.0, 109.0, 109.0]),
        ];
        let r = evaluate(&ids(1), &g, &d, &EvalConfig::default()).unwrap();
        let c = &r.classes[0];
        assert_eq!((c.npos, c.difficult, c.tp, c.fp), (1, 1, 1, 1));
        assert_eq!(c.precision, vec![0.0, 1.0, 0.5]);
        assert_eq!(c.recall, vec![0.0, 1.0, 1.0]);
        close(c.ap_all.unwrap(), 1.0);
        close(c.ap_07.unwrap(), 1.0);
        // F1 as the PR curve counts: the ignored detection is no FP. All three kept (≥ 0.5):
        // P ½, R 1, F1 2/3; the best threshold 0.8: P 1, R 1, F1 1 (and the F1 curve agrees).
        let a = c.at_threshold.unwrap();
        close(a.precision, 0.5);
        close(a.f1, 2.0 / 3.0);
        let m = c.max_f1.unwrap();
        assert_eq!(m.score, 0.8);
        close(m.f1, 1.0);
        let best = f1_curve(c).into_iter().fold(0.0, |b: f64, (_, f)| b.max(f));
        close(best, m.f1);
        // Without the flag the same detections give TP, TP, FP over npos 2: AP 1 too, but
        // recall counts both boxes.
        let plain = vec![
            gt("1", [0.0, 0.0, 9.0, 9.0]),
            gt("1", [20.0, 20.0, 29.0, 29.0]),
        ];
        let r1 = evaluate(&ids(1), &plain, &d, &EvalConfig::default()).unwrap();
        let c1 = &r1.classes[0];
        assert_eq!((c1.npos, c1.difficult, c1.tp, c1.fp), (2, 0, 2, 1));
        assert_eq!(c1.recall, vec![0.5, 1.0, 1.0]);
        close(c1.ap_all.unwrap(), 1.0);
        // A miss costs recall on a plain box (npos 2, recall 1/2) but not on a difficult one.
        let r1 = evaluate(&ids(1), &plain, &d[1..], &EvalConfig::default()).unwrap();
        assert_eq!(r1.classes[0].npos, 2);
        assert_eq!(r1.classes[0].recall, vec![0.5, 0.5]);
        let r1 = evaluate(&ids(1), &g, &d[1..], &EvalConfig::default()).unwrap();
        assert_eq!(r1.classes[0].npos, 1);
        assert_eq!(r1.classes[0].recall, vec![1.0, 1.0]);
        let g2 = vec![gt("1", [0.0, 0.0, 9.0, 9.0])];
        let r2 = evaluate(&ids(1), &g2, &d[1..], &EvalConfig::default()).unwrap();
        // One box, two detections on nothing of it: both FP, AP 0.
        assert_eq!(r2.classes[0].ap_all, Some(0.0));
    }

    /// `IoU = 0.5` exactly counts (MATLAB's `≥`; the Python port's `>` would not).
    #[test]
    fn iou_of_exactly_one_half_is_a_match() {
        // 10×10 box against its top half 10×5 (+1 widths): 50 / 100.
        assert_eq!(devkit_iou([0.0, 0.0, 9.0, 9.0], [0.0, 0.0, 9.0, 4.0]), 0.5);
        let g = vec![gt("1", [0.0, 0.0, 9.0, 9.0])];
        let d = vec![det("1", 0.9, [0.0, 0.0, 9.0, 4.0])];
        let r = evaluate(&ids(1), &g, &d, &EvalConfig::default()).unwrap();
        assert_eq!(r.classes[0].tp, 1);
        // Just below: 10×4 = 40 / 100.
        let d = vec![det("1", 0.9, [0.0, 0.0, 9.0, 3.0])];
        let r = evaluate(&ids(1), &g, &d, &EvalConfig::default()).unwrap();
        assert_eq!(r.classes[0].fp, 1);
    }

    /// The highest-IoU box is taken even when it is already matched (then FP), not the next
    /// free one: a duplicate is penalised even if another box is nearby.
    #[test]
    fn best_match_already_taken_is_fp() {
        let g = vec![
            gt("1", [0.0, 0.0, 9.0, 9.0]),
            gt("1", [2.0, 0.0, 11.0, 9.0]),
        ];
        // IoU with the first box 1, with the second 80/120.
        let d = vec![
            det("1", 0.9, [0.0, 0.0, 9.0, 9.0]),
            det("1", 0.8, [0.0, 0.0, 9.0, 9.0]),
        ];
        let r = evaluate(&ids(1), &g, &d, &EvalConfig::default()).unwrap();
        let c = &r.classes[0];
        assert_eq!((c.tp, c.fp), (1, 1));
        // P = 1, 1/2; R = 1/2, 1/2 → all-point AP 0.5; 11-point: t ≤ 0.5 → 1 (6 of 11).
        close(c.ap_all.unwrap(), 0.5);
        close(c.ap_07.unwrap(), 6.0 / 11.0);
    }

    /// npos = 5 and a recall of exactly 3/5: `0.6 ≥ 6 · 0.1` is false in f64, so the
    /// 11-point AP is (6 · 1 + 5 · 5/8) / 11 = 9.125/11 here; MATLAB's `0:0.1:1` holds the
    /// double nearest 0.6 and gives (7 · 1 + 4 · 5/8) / 11 = 9.5/11.
    #[test]
    fn matlab_thresholds_differ_at_recall_three_fifths() {
        assert!(std::hint::black_box(3.0_f64) / 5.0 < 6.0 * 0.1);
        let g: Vec<GroundTruth> = (0..5)
            .map(|k| {
                let x = 20.0 * f64::from(k);
                gt("1", [x, 0.0, x + 9.0, 9.0])
            })
            .collect();
        let b = |k: u32| {
            let x = 20.0 * f64::from(k);
            [x, 0.0, x + 9.0, 9.0]
        };
        let miss = [500.0, 500.0, 509.0, 509.0];
        let d = vec![
            det("1", 0.99, b(0)),
            det("1", 0.98, b(1)),
            det("1", 0.97, b(2)),
            det("1", 0.96, miss),
            det("1", 0.95, miss),
            det("1", 0.94, miss),
            det("1", 0.93, b(3)),
            det("1", 0.92, b(4)),
        ];
        let r = evaluate(&ids(1), &g, &d, &EvalConfig::default()).unwrap();
        let c = &r.classes[0];
        close(c.ap_07.unwrap(), 9.125 / 11.0);
        // All-point: 0.6 · 1 + 0.4 · 5/8 = 0.85.
        close(c.ap_all.unwrap(), 0.85);
    }

    /// Two classes and one without ground truth: mAP is over the two; the third has no AP.
    #[test]
    fn map_over_classes_with_ground_truth() {
        let mut g = vec![gt("1", [0.0, 0.0, 9.0, 9.0]), gt("2", [0.0, 0.0, 9.0, 9.0])];
        g[1].class = "b".into();
        let mut d = vec![
            det("1", 0.9, [0.0, 0.0, 9.0, 9.0]),
            det("2", 0.9, [30.0, 30.0, 39.0, 39.0]),
            det("2", 0.3, [0.0, 0.0, 9.0, 9.0]),
        ];
        d[1].class = "b".into();
        d[2].class = "b".into();
        let mut cat = det("1", 0.8, [0.0, 0.0, 9.0, 9.0]);
        cat.class = "cat".into();
        d.push(cat);
        let r = evaluate(&ids(2), &g, &d, &EvalConfig::default()).unwrap();
        let names: Vec<_> = r.classes.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names, ["a", "b", "cat"]);
        // b: FP then TP: P = 0, 1/2; R = 0, 1 → all-point 0.5, 11-point 0.5 · 11/11.
        close(r.classes[1].ap_all.unwrap(), 0.5);
        close(r.classes[1].ap_07.unwrap(), 0.5);
        assert_eq!(r.classes[2].ap_all, None);
        close(r.map_all.unwrap(), 0.75);
        // b at score ≥ 0.5: one FP kept → P 0, R 0, F1 0; max F1 at 0.3: P ½, R 1 → 2/3.
        assert_eq!(r.classes[1].at_threshold.unwrap().f1, 0.0);
        close(r.classes[1].max_f1.unwrap().f1, 2.0 / 3.0);
        let t = table(&r);
        assert!(t.contains("| cat | 0 | 0 | 1 | — |"), "{t}");
    }

    /// No detection at all: AP 0 for every class with ground truth.
    #[test]
    fn no_detections() {
        let g = vec![gt("1", [0.0, 0.0, 9.0, 9.0])];
        let r = evaluate(&ids(1), &g, &[], &EvalConfig::default()).unwrap();
        assert_eq!(r.map_07, Some(0.0));
        assert_eq!(r.map_all, Some(0.0));
        assert_eq!(r.classes[0].max_f1, None);
        let r = evaluate(&ids(1), &[], &[], &EvalConfig::default()).unwrap();
        assert_eq!(r.map_all, None);
    }

    /// Tied scores keep input order (stable sort) and max-F1 only looks at the end of a tie.
    #[test]
    fn ties_are_stable() {
        let g = vec![gt("1", [0.0, 0.0, 9.0, 9.0])];
        let miss = [50.0, 50.0, 59.0, 59.0];
        let hit = [0.0, 0.0, 9.0, 9.0];
        let first_hit = evaluate(
            &ids(1),
            &g,
            &[det("1", 0.5, hit), det("1", 0.5, miss)],
            &EvalConfig::default(),
        )
        .unwrap();
        let first_miss = evaluate(
            &ids(1),
            &g,
            &[det("1", 0.5, miss), det("1", 0.5, hit)],
            &EvalConfig::default(),
        )
        .unwrap();
        close(first_hit.classes[0].ap_all.unwrap(), 1.0);
        close(first_miss.classes[0].ap_all.unwrap(), 0.5);
        // max F1 at 0.5 keeps both: P ½, R 1.
        close(first_hit.classes[0].max_f1.unwrap().f1, 2.0 / 3.0);
        // The F1 curve has one point per distinct score, at the end of its tie, whatever the
        // order inside the tie.
        for r in [&first_hit, &first_miss] {
            let f = f1_curve(&r.classes[0]);
            assert_eq!(f.len(), 1);
            assert_eq!(f[0].0, 0.5);
            close(f[0].1, 2.0 / 3.0);
        }
    }

    /// The F1 curve of b in `map_over_classes_with_ground_truth`: ascending score, one point
    /// per detection kept, its maximum the report's max-F1.
    #[test]
    fn f1_curve_is_the_f1_at_each_threshold() {
        let g = vec![gt("1", [0.0, 0.0, 9.0, 9.0]), gt("2", [0.0, 0.0, 9.0, 9.0])];
        let d = vec![
            det("1", 0.9, [0.0, 0.0, 9.0, 9.0]),
            det("2", 0.7, [30.0, 30.0, 39.0, 39.0]),
            det("2", 0.3, [0.0, 0.0, 9.0, 9.0]),
        ];
        let r = evaluate(&ids(2), &g, &d, &EvalConfig::default()).unwrap();
        let f = f1_curve(&r.classes[0]);
        // ≥ 0.9: TP → P 1, R ½, F1 2/3; ≥ 0.7: P ½, R ½ → ½; ≥ 0.3: P 2/3, R 1 → 4/5.
        let want = [(0.3, 0.8), (0.7, 0.5), (0.9, 2.0 / 3.0)];
        assert_eq!(f.len(), want.len());
        for ((s, v), (ws, wv)) in f.iter().zip(want) {
            assert_eq!(*s, ws);
            close(*v, wv);
        }
        close(r.classes[0].max_f1.unwrap().f1, 0.8);
    }

    #[test]
    fn bad_input_is_an_error() {
        let g = vec![gt("1", [0.0, 0.0, 9.0, 9.0])];
        let e = evaluate(
            &ids(1),
            &g,
            &[det("7", 0.5, [0.0; 4])],
            &EvalConfig::default(),
        )
        .unwrap_err();
        assert!(e.to_string().contains("unknown image \"7\""), "{e}");
        let e = evaluate(
            &ids(1),
            &g,
            &[det("1", f64::NAN, [0.0; 4])],
            &EvalConfig::default(),
        )
        .unwrap_err();
        assert!(e.to_string().contains("score"), "{e}");
        let e = evaluate(
            &ids(1),
            &g,
            &[det("1", 0.5, [5.0, 0.0, 2.0, 9.0])],
            &EvalConfig::default(),
        )
        .unwrap_err();
        assert!(e.to_string().contains("detection box"), "{e}");
        let cfg = EvalConfig {
            iou_threshold: 0.0,
            ..EvalConfig::default()
        };
        assert!(evaluate(&ids(1), &g, &[], &cfg).is_err());
    }
}
