//! DETR's set criterion (Carion et al., ECCV 2020, §3.1, and HF `DetrLoss`): the Hungarian
//! match of predictions to targets ([`crate::matcher`]), then
//! `L = λ_ce · CE + λ_L1 · Σ‖b − b̂‖₁ / N + λ_giou · Σ (1 − GIoU(b, b̂)) / N` over the matched
//! pairs, `N` the number of target boxes (at least 1). The cross-entropy is PyTorch's weighted
//! mean over all queries, class weight 1 and `eos_coef` for the no-object class. Boxes are
//! normalised `(cx, cy, w, h)`.

use burn::tensor::activation::log_softmax;
use burn::tensor::{Device, Int, Tensor, TensorData};

use crate::error::Result;
use crate::matcher::{MatcherConfig, Predictions as MPred, Targets, match_image, softmax_rows};
use crate::model::Predictions;

/// The criterion's weights and matcher (from `TrainConfig::criterion`).
pub(crate) struct SetCriterion<'a> {
    /// Hungarian matcher costs.
    pub matcher: &'a MatcherConfig,
    /// Class weight of no-object.
    pub eos_coef: f64,
    /// Weight of the cross-entropy.
    pub loss_ce: f64,
    /// Weight of the L1 box loss.
    pub loss_bbox: f64,
    /// Weight of the GIoU loss.
    pub loss_giou: f64,
}

/// GIoU of matched box pairs `[N, 4]` cxcywh → `[N]`.
pub(crate) fn giou_pairs(a: Tensor<2>, b: Tensor<2>) -> Tensor<1> {
    let xyxy = |t: Tensor<2>| {
        let c = t.clone().slice([0..t.dims()[0], 0..2]);
        let wh = t.clone().slice([0..t.dims()[0], 2..4]);
        let half = wh.mul_scalar(0.5);
        (c.clone() - half.clone(), c + half)
    };
    let (a0, a1) = xyxy(a);
    let (b0, b1) = xyxy(b);
    let area = |p0: Tensor<2>, p1: Tensor<2>| {
        let d = p1 - p0;
        let n = d.dims()[0];
        d.clone().slice([0..n, 0..1]) * d.slice([0..n, 1..2])
    };
    let area_a = area(a0.clone(), a1.clone());
    let area_b = area(b0.clone(), b1.clone());
    let lt = a0.clone().max_pair(b0.clone());
    let rb = a1.clone().min_pair(b1.clone());
    let inter = area(lt.clone(), lt.max_pair(rb));
    let union = area_a + area_b - inter.clone();
    let iou = inter / union.clone();
    let elt = a0.min_pair(b0);
    let erb = a1.max_pair(b1);
    let enclosing = area(elt, erb);
    let g = iou - (enclosing.clone() - union) / enclosing;
    let n = g.dims()[0];
    g.reshape([n])
}

/// The box terms of matched pairs `src`, `tgt` `[N, 4]` (cxcywh): `Σ ‖b − b̂‖₁ / norm` and
/// `Σ (1 − GIoU(b, b̂)) / norm`.
pub(crate) fn box_terms(src: Tensor<2>, tgt: Tensor<2>, norm: f32) -> (Tensor<1>, Tensor<1>) {
    let l1 = (src.clone() - tgt.clone()).abs().sum().div_scalar(norm);
    let gl = giou_pairs(src, tgt)
        .neg()
        .add_scalar(1.0)
        .sum()
        .div_scalar(norm);
    (l1, gl)
}

/// The set loss of one decoder output against `targets` (labels, boxes per image): the
/// weighted total (with its graph) and the plain `[ce, l1, giou]` terms.
pub(crate) fn set_loss(
    p: &Predictions,
    targets: &[(Vec<usize>, Vec<[f32; 4]>)],
    crit: &SetCriterion<'_>,
    num_boxes: f32,
    device: &Device,
) -> Result<(Tensor<1>, [f64; 3])> {
    let [b, q, c1] = p.logits.dims();
    let probs = crate::host_f32(p.logits.clone().detach(), "training logits")?;
    let boxes = crate::host_f32(p.boxes.clone().detach(), "training boxes")?;
    let mut target_class = vec![(c1 - 1) as i64; b * q];
    let mut weights = vec![crit.eos_coef as f32; b * q];
    let mut idx = Vec::new();
    let mut tboxes = Vec::new();
    for (i, (labels, tb)) in targets.iter().enumerate() {
        if labels.is_empty() {
            continue;
        }
        let pr = softmax_rows(&probs[i * q * c1..(i + 1) * q * c1], c1);
        let pb: Vec<[f32; 4]> = (0..q)
            .map(|k| {
                let s = &boxes[(i * q + k) * 4..(i * q + k) * 4 + 4];
                [s[0], s[1], s[2], s[3]]
            })
            .collect();
        let m = match_image(
            &MPred {
                prob: &pr,
                boxes: &pb,
            },
            &Targets { labels, boxes: tb },
            crit.matcher,
        )?;
        for (&qi, &ti) in m.queries.iter().zip(&m.targets) {
            target_class[i * q + qi] = labels[ti] as i64;
            weights[i * q + qi] = 1.0;
            idx.push((i * q + qi) as i64);
            tboxes.extend_from_slice(&tb[ti]);
        }
    }
    let logp = log_softmax(p.logits.clone().reshape([b * q, c1]), 1);
    let tc: Tensor<2, Int> = Tensor::from_data(TensorData::new(target_class, [b * q, 1]), device);
    let nll = logp.gather(1, tc).reshape([b * q]).neg();
    let wsum: f32 = weights.iter().sum();
    let w: Tensor<1> = Tensor::from_data(TensorData::new(weights, [b * q]), device);
    let ce = (nll * w).sum().div_scalar(wsum);
    let mut total = ce.clone().mul_scalar(crit.loss_ce as f32);
    let mut parts = [
        f64::from(ce.clone().detach().into_scalar::<f32>()),
        0.0,
        0.0,
    ];
    if !idx.is_empty() {
        let n = idx.len();
        let it: Tensor<1, Int> = Tensor::from_data(TensorData::new(idx, [n]), device);
        let src = p.boxes.clone().reshape([b * q, 4]).select(0, it);
        let tgt: Tensor<2> = Tensor::from_data(TensorData::new(tboxes, [n, 4]), device);
        let (l1, gl) = box_terms(src, tgt, num_boxes);
        parts[1] = f64::from(l1.clone().detach().into_scalar::<f32>());
        parts[2] = f64::from(gl.clone().detach().into_scalar::<f32>());
        total = total + l1.mul_scalar(crit.loss_bbox as f32) + gl.mul_scalar(crit.loss_giou as f32);
    }
    Ok((total, parts))
}
