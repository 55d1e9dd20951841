//! DETR's Hungarian matcher (Carion et al., "End-to-End Object Detection with Transformers",
//! ECCV 2020, §3.1; `models/matcher.py` of facebookresearch/detr and transformers'
//! `DetrHungarianMatcher`): the one-to-one assignment of predictions to ground-truth objects
//! that the set loss is computed on.
//!
//! For image predictions `(p̂_q, b̂_q)`, `q = 0 … N−1` (class probabilities after softmax, the
//! last class being "no object"; boxes `cxcywh` normalised) and targets `(c_t, b_t)`, the cost
//! of pairing query `q` with target `t` is
//!
//! `C[q, t] = λ_L1 ‖b̂_q − b_t‖₁ − λ_class p̂_q[c_t] − λ_GIoU GIoU(b̂_q, b_t)`
//!
//! with DETR's weights `λ_class = 1`, `λ_L1 = 5`, `λ_GIoU = 2`, evaluated in `f32` in that order
//! as PyTorch does, then solved exactly in `f64` by [`crate::lsap`] (scipy's algorithm, so ties
//! go the same way). The result lists matched `(query, target)` pairs by ascending query.

use crate::boxes::{Cxcywh, cxcywh_to_xyxy, giou};
use crate::error::{Error, Result};
use crate::lsap::linear_sum_assignment;

/// Weights of the matching cost (DETR's defaults: class 1, L1 5, GIoU 2).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MatcherConfig {
    /// Weight of `−p̂[c]`, ≥ 0 (default 1).
    pub class: f32,
    /// Weight of the L1 distance between `cxcywh` boxes, ≥ 0 (default 5).
    pub bbox: f32,
    /// Weight of `−GIoU`, ≥ 0 (default 2).
    pub giou: f32,
}

impl Default for MatcherConfig {
    fn default() -> Self {
        Self {
            class: 1.0,
            bbox: 5.0,
            giou: 2.0,
        }
    }
}

impl MatcherConfig {
    /// Checks that the weights are finite, non-negative and not all zero.
    ///
    /// # Errors
    /// [`Error::Invalid`] naming the offending weight.
    pub fn validate(&self) -> Result<()> {
        for (name, w) in [
            ("class", self.class),
            ("bbox", self.bbox),
            ("giou", self.giou),
        ] {
            if !(w.is_finite() && w >= 0.0) {
                return Err(Error::Invalid {
                    what: format!("matcher weight {name}"),
                    value: w.to_string(),
                    expected: "finite and ≥ 0".into(),
                });
            }
        }
        if self.class == 0.0 && self.bbox == 0.0 && self.giou == 0.0 {
            return Err(Error::Invalid {
                what: "matcher weights".into(),
                value: "0, 0, 0".into(),
                expected: "at least one weight > 0".into(),
            });
        }
        Ok(())
    }
}

/// One image's predictions: `queries` rows of class probabilities and boxes.
#[derive(Debug, Clone, Copy)]
pub struct Predictions<'a> {
    /// Row-major `[queries, classes + 1]` softmax probabilities (last column: no object).
    pub prob: &'a [f32],
    /// `[queries]` predicted boxes, `cxcywh` normalised.
    pub boxes: &'a [Cxcywh],
}

/// One image's ground truth.
#[derive(Debug, Clone, Copy)]
pub struct Targets<'a> {
    /// Class index of each object, in `0 … classes − 1`.
    pub labels: &'a [usize],
    /// `cxcywh` normalised box of each object.
    pub boxes: &'a [Cxcywh],
}

/// Matched pairs: `queries[k]` predicts `targets[k]`; `queries` ascending, one pair per target
/// (when there are at least as many queries as targets).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Matching {
    /// Query indices, ascending.
    pub queries: Vec<usize>,
    /// The target matched to each query.
    pub targets: Vec<usize>,
}

fn check_box(what: &str, k: usize, b: Cxcywh) -> Result<()> {
    if !(b.iter().all(|x| x.is_finite()) && b[2] >= 0.0 && b[3] >= 0.0) {
        return Err(Error::Invalid {
            what: format!("{what} box {k}"),
            value: format!("{b:?}"),
            expected: "finite cxcywh with w, h ≥ 0".into(),
        });
    }
    Ok(())
}

/// The row-major `[queries, targets]` cost matrix `C` of one image (see the module doc).
///
/// # Errors
/// [`Error::Shape`] when the probability rows do not match the boxes, [`Error::Invalid`] for a
/// label outside the class range or a box that is not finite with `w, h ≥ 0`.
pub fn cost_matrix(
    pred: &Predictions<'_>,
    tgt: &Targets<'_>,
    cfg: &MatcherConfig,
) -> Result<Vec<f32>> {
    let nq = pred.boxes.len();
    if nq == 0 || !pred.prob.len().is_multiple_of(nq) || pred.prob.len() / nq < 2 {
        return Err(Error::Shape {
            what: "matcher probabilities".into(),
            expected: format!("[{nq} queries, classes + 1 ≥ 2]"),
            got: format!("{} values", pred.prob.len()),
        });
    }
    let width = pred.prob.len() / nq;
    if tgt.labels.len() != tgt.boxes.len() {
        return Err(Error::Shape {
            what: "matcher targets".into(),
            expected: format!("{} labels (one per box)", tgt.boxes.len()),
            got: format!("{} labels", tgt.labels.len()),
        });
    }
    for (k, &l) in tgt.labels.iter().enumerate() {
        if l + 1 >= width {
            return Err(Error::Invalid {
                what: format!("target label {k}"),
                value: l.to_string(),
                expected: format!(
                    "a class in 0…{} (column {} is no-object)",
                    width - 2,
                    width - 1
                ),
            });
        }
    }
    for (k, &b) in pred.boxes.iter().enumerate() {
        check_box("predicted", k, b)?;
    }
    for (k, &b) in tgt.boxes.iter().enumerate() {
        check_box("target", k, b)?;
    }
    let pred_xyxy: Vec<_> = pred.boxes.iter().map(|&b| cxcywh_to_xyxy(b)).collect();
    let tgt_xyxy: Vec<_> = tgt.boxes.iter().map(|&b| cxcywh_to_xyxy(b)).collect();
    let mut c = Vec::with_capacity(nq * tgt.boxes.len());
    for (q, (&p, &p_xyxy)) in pred.boxes.iter().zip(&pred_xyxy).enumerate() {
        for (t, (&label, &b)) in tgt.labels.iter().zip(tgt.boxes).enumerate() {
            let l1 = (p[0] - b[0]).abs()
                + (p[1] - b[1]).abs()
                + (p[2] - b[2]).abs()
                + (p[3] - b[3]).abs();
            let cost_class = -pred.prob[q * width + label];
            let cost_giou = -giou(p_xyxy, tgt_xyxy[t]);
            c.push(cfg.bbox * l1 + cfg.class * cost_class + cfg.giou * cost_giou);
        }
    }
    Ok(c)
}

/// Matches one image's predictions to its targets (DETR's `HungarianMatcher.forward` for one
/// batch element).
///
/// # Errors
/// As [`cost_matrix`]; [`Error::InvalidCost`] if a cost is NaN (zero-area boxes on both sides).
pub fn match_image(
    pred: &Predictions<'_>,
    tgt: &Targets<'_>,
    cfg: &MatcherConfig,
) -> Result<Matching> {
    cfg.validate()?;
    let c = cost_matrix(pred, tgt, cfg)?;
    let nt = tgt.boxes.len();
    if nt == 0 {
        return Ok(Matching::default());
    }
    let c64: Vec<f64> = c.iter().map(|&x| f64::from(x)).collect();
    let a = linear_sum_assignment(&c64, pred.boxes.len(), nt, false)?;
    Ok(Matching {
        queries: a.rows,
        targets: a.cols,
    })
}

/// Row-wise softmax of a row-major `[rows, width]` logit matrix, in `f32`, with the maximum
/// subtracted first (as PyTorch).
#[must_use]
pub fn softmax_rows(logits: &[f32], width: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(logits.len());
    for row in logits.chunks(width.max(1)) {
        let m = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let e: Vec<f32> = row.iter().map(|&x| (x - m).exp()).collect();
        let s: f32 = e.iter().sum();
        out.extend(e.iter().map(|&x| x / s));
    }
    out
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn exact_copies_are_matched() {
        // Three queries, two targets; queries 2 and 0 are exact copies of targets 0 and 1.
        let prob = [0.1, 0.8, 0.1, 0.3, 0.3, 0.4, 0.7, 0.2, 0.1];
        let boxes = [
            [0.2, 0.2, 0.1, 0.1],
            [0.5, 0.5, 0.3, 0.3],
            [0.7, 0.6, 0.2, 0.1],
        ];
        let tgt_boxes = [[0.7, 0.6, 0.2, 0.1], [0.2, 0.2, 0.1, 0.1]];
        let m = match_image(
            &Predictions {
                prob: &prob,
                boxes: &boxes,
            },
            &Targets {
                labels: &[0, 1],
                boxes: &tgt_boxes,
            },
            &MatcherConfig::default(),
        )
        .unwrap();
        assert_eq!(m.queries, vec![0, 2]);
        assert_eq!(m.targets, vec![1, 0]);
    }

    #[test]
    fn cost_by_hand() {
        // One query, one target: same centre, query twice as wide.
        let prob = [0.25, 0.75];
        let c = cost_matrix(
            &Predictions {
                prob: &prob,
                boxes: &[[0.5, 0.5, 0.4, 0.2]],
            },
            &Targets {
                labels: &[0],
                boxes: &[[0.5, 0.5, 0.2, 0.2]],
            },
            &MatcherConfig::default(),
        )
        .unwrap();
        // L1 = 0.2; IoU = 0.04/0.08 = 0.5 = GIoU (the query encloses the target).
        let expected = 5.0 * 0.2 - 0.25 - 2.0 * 0.5;
        assert!((c[0] - expected).abs() < 1e-6, "{} vs {expected}", c[0]);
    }

    #[test]
    fn bad_inputs_are_errors() {
        let prob = [0.5, 0.5];
        let pred = Predictions {
            prob: &prob,
            boxes: &[[0.5, 0.5, 0.1, 0.1]],
        };
        let e = match_image(
            &pred,
            &Targets {
                labels: &[1],
                boxes: &[[0.5, 0.5, 0.1, 0.1]],
            },
            &MatcherConfig::default(),
        )
        .unwrap_err();
        assert!(e.to_string().contains("target label 0"), "{e}");
        let e = match_image(
            &pred,
            &Targets {
                labels: &[0],
                boxes: &[[0.5, f32::NAN, 0.1, 0.1]],
            },
            &MatcherConfig::default(),
        )
        .unwrap_err();
        assert!(e.to_string().contains("target box 0"), "{e}");
        let none = match_image(
            &pred,
            &Targets {
                labels: &[],
                boxes: &[],
            },
            &MatcherConfig::default(),
        )
        .unwrap();
        assert!(none.queries.is_empty());
    }

    #[test]
    fn softmax_sums_to_one() {
        let p = softmax_rows(&[1.0, 2.0, 3.0, 1000.0, 0.0, 0.0], 3);
        assert!((p[..3].iter().sum::<f32>() - 1.0).abs() < 1e-6);
        assert!((p[3] - 1.0).abs() < 1e-6 && p[4] == 0.0);
    }
}
