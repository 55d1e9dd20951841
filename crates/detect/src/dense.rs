//! A dense auxiliary head for training DETR from scratch: every encoder token classifies and
//! boxes the object it sits on, one-stage style, as an extra loss during training only.
//!
//! DETR's set loss gives the backbone and encoder a few matched queries per image to learn
//! from, which is why it converges slowly, and slower still without a pretrained backbone.
//! Co-DETR (Zong et al., *DETRs with Collaborative Hybrid Assignments Training*, ICCV 2023)
//! adds one-to-many auxiliary heads on the encoder's output for that reason; this is the
//! smallest such head. It is *not* part of the detector: inference, the saved Hugging Face
//! folder and parity with transformers are unchanged, and the head's weights live only in the
//! training checkpoint (`extras.safetensors`).
//!
//! Assignment, per image, on the backbone's feature grid `h × w` of stride `S` (32 for a
//! 4-stage ResNet, 16 for 3 stages; cell `(i, j)` centred at pixel `((j + ½)·S, (i + ½)·S)` of
//! the resized, unpadded image): a cell is positive for
//! the smallest box that contains its centre or whose centre lies in the cell; other cells
//! are background, cells whose centre lies in the padding are ignored.
//!
//! Head: `Linear(d, d) → ReLU → Linear(d, C + 1 + 4)` on the encoder output `[B, h·w, d]`.
//! Boxes relative to the cell: `cx = (j + ½ + oₓ)·S / W`, `cy = (i + ½ + o_y)·S / H`,
//! `w = σ(o_w)`, `h = σ(o_h)` (normalised by the image size `W × H`, as DETR's boxes); or,
//! with `absolute`, `(cx, cy) = σ(oₓ, o_y)` as DETR's own head predicts them.
//! Loss: DETR's, `λ_ce·CE + λ_L1·L1 + λ_giou·(1 − GIoU)`, cross-entropy weighted 1 for
//! positives and `eos_coef` for background, box terms averaged over the positive cells.

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::activation::{log_softmax, relu, sigmoid, softmax};
use burn::tensor::{Device, Int, Tensor, TensorData};

use crate::boxes::{cxcywh_to_xyxy, scale};

/// The training-only dense head (see the module doc).
#[derive(Module, Debug)]
pub struct DenseHead {
    /// `d → d`.
    pub hidden: Linear,
    /// `d → C + 1 + 4`: class logits (last = background), then the box offsets.
    pub out: Linear,
    /// Real classes `C`.
    pub classes: usize,
}

impl DenseHead {
    /// A fresh head for `d`-wide tokens and `classes` real classes.
    #[must_use]
    pub fn new(d: usize, classes: usize, device: &Device) -> Self {
        Self {
            hidden: LinearConfig::new(d, d).init(device),
            out: LinearConfig::new(d, classes + 5).init(device),
            classes,
        }
    }
}

/// The positives of one image: `(cell index, label, normalised cxcywh)`, and the cells to
/// ignore.
#[derive(Debug, Clone, PartialEq)]
pub struct Assignment {
    /// Positive cells `(i·w + j, label, box)`.
    pub positives: Vec<(usize, usize, [f32; 4])>,
    /// Cells whose centre lies in the padding.
    pub ignored: Vec<usize>,
}

/// Assign the boxes of one image (size `width × height` px, boxes normalised cxcywh) to the
/// cells of an `h × w` grid of stride `stride` px (see the module doc).
#[must_use]
pub fn assign(
    grid: [usize; 2],
    stride: usize,
    width: usize,
    height: usize,
    labels: &[usize],
    boxes: &[[f32; 4]],
) -> Assignment {
    let [gh, gw] = grid;
    let st = stride as f32;
    let (fw, fh) = (width as f32, height as f32);
    let mut positives = Vec::new();
    let mut ignored = Vec::new();
    for i in 0..gh {
        for j in 0..gw {
            let px = (j as f32 + 0.5) * st;
            let py = (i as f32 + 0.5) * st;
            if px >= fw || py >= fh {
                ignored.push(i * gw + j);
                continue;
            }
            let (x0, x1) = (j as f32 * st, (j as f32 + 1.0) * st);
            let (y0, y1) = (i as f32 * st, (i as f32 + 1.0) * st);
            let mut best: Option<(f32, usize)> = None;
            for (k, b) in boxes.iter().enumerate() {
                let (cx, cy) = (b[0] * fw, b[1] * fh);
                let (hw, hh) = (b[2] * fw / 2.0, b[3] * fh / 2.0);
                let contains = (px - cx).abs() <= hw && (py - cy).abs() <= hh;
                let centre_in = cx >= x0 && cx < x1 && cy >= y0 && cy < y1;
                if contains || centre_in {
                    let area = b[2] * b[3];
                    if best.is_none_or(|(a, _)| area < a) {
                        best = Some((area, k));
                    }
                }
            }
            if let Some((_, k)) = best {
                positives.push((i * gw + j, labels[k], boxes[k]));
            }
        }
    }
    Assignment { positives, ignored }
}

/// Loss weights of the dense head.
#[derive(Debug, Clone, Copy)]
pub struct DenseWeights {
    /// Background weight in the cross-entropy.
    pub eos_coef: f32,
    /// Cross-entropy weight.
    pub ce: f32,
    /// L1 weight.
    pub l1: f32,
    /// GIoU weight.
    pub giou: f32,
    /// Box centres absolute, `σ(o)` as DETR's, instead of relative to the cell: the token must
    /// then know where it is, which is what DETR's decoder needs of the encoder's memory (its
    /// values carry no position).
    pub absolute: bool,
}

/// One image of a batch as the dense loss sees it.
#[derive(Debug, Clone, Copy)]
pub struct DenseImage<'a> {
    /// Resized, unpadded size `(width, height)`, px.
    pub size: (usize, usize),
    /// Class of each box.
    pub labels: &'a [usize],
    /// Normalised `(cx, cy, w, h)`.
    pub boxes: &'a [[f32; 4]],
}

/// The dense loss of a batch: `memory` `[B, h·w, d]` on the grid `[h, w]` of stride `stride`
/// px, and its images.
#[allow(clippy::too_many_arguments)]
pub fn dense_loss(
    head: &DenseHead,
    memory: Tensor<3>,
    grid: [usize; 2],
    stride: usize,
    images: &[DenseImage<'_>],
    weights: DenseWeights,
    device: &Device,
) -> Tensor<1> {
    let [b, s, _] = memory.dims();
    let c1 = head.classes + 1;
    let y = head.out.forward(relu(head.hidden.forward(memory)));
    let y = y.reshape([b * s, c1 + 4]);
    let mut target = vec![head.classes as i64; b * s];
    let mut w = vec![weights.eos_coef; b * s];
    let mut idx = Vec::new();
    let mut base = Vec::new();
    let mut scale = Vec::new();
    let mut tboxes = Vec::new();
    for (n, im) in images.iter().enumerate() {
        let (iw, ih) = im.size;
        let a = assign(grid, stride, iw, ih, im.labels, im.boxes);
        for &cell in &a.ignored {
            w[n * s + cell] = 0.0;
        }
        let (sx, sy) = (stride as f32 / iw as f32, stride as f32 / ih as f32);
        for &(cell, label, bx) in &a.positives {
            let k = n * s + cell;
            target[k] = label as i64;
            w[k] = 1.0;
            idx.push(k as i64);
            let (i, j) = (cell / grid[1], cell % grid[1]);
            base.extend_from_slice(&[(j as f32 + 0.5) * sx, (i as f32 + 0.5) * sy]);
            scale.extend_from_slice(&[sx, sy]);
            tboxes.extend_from_slice(&bx);
        }
    }
    let logits = y.clone().slice([0..b * s, 0..c1]);
    let logp = log_softmax(logits, 1);
    let tc: Tensor<2, Int> = Tensor::from_data(TensorData::new(target, [b * s, 1]), device);
    let nll = logp.gather(1, tc).reshape([b * s]).neg();
    let wsum: f32 = w.iter().sum::<f32>().max(1e-6);
    let wt: Tensor<1> = Tensor::from_data(TensorData::new(w, [b * s]), device);
    let mut total = (nll * wt).sum().div_scalar(wsum).mul_scalar(weights.ce);
    let n = idx.len();
    if n > 0 {
        let it: Tensor<1, Int> = Tensor::from_data(TensorData::new(idx, [n]), device);
        let o = y.slice([0..b * s, c1..c1 + 4]).select(0, it);
        let base: Tensor<2> = Tensor::from_data(TensorData::new(base, [n, 2]), device);
        let scale: Tensor<2> = Tensor::from_data(TensorData::new(scale, [n, 2]), device);
        let oc = o.clone().slice([0..n, 0..2]);
        let centre = if weights.absolute {
            sigmoid(oc)
        } else {
            base + oc * scale
        };
        let size = sigmoid(o.slice([0..n, 2..4]));
        let pred = Tensor::cat(vec![centre, size], 1);
        let tgt: Tensor<2> = Tensor::from_data(TensorData::new(tboxes, [n, 4]), device);
        let (l1, gl) = crate::loss::box_terms(pred, tgt, n as f32);
        total = total + l1.mul_scalar(weights.l1) + gl.mul_scalar(weights.giou);
    }
    total
}

/// A trained DETR's dense head read as a one-stage detector: a diagnostic of what the
/// backbone and encoder have learned, apart from the decoder.
///
/// Per encoder token, the most probable real class and its probability, the box decoded as in
/// the loss (relative to the cell, or absolute); then greedy non-maximum suppression per class
/// at IoU `nms_iou` (cells of one object all predict it; DETR itself needs none).
#[derive(Debug, Clone)]
pub struct DenseDetector {
    detr: crate::Detr,
    head: DenseHead,
    absolute: bool,
    nms_iou: f64,
}

impl DenseDetector {
    /// The DETR folder `dir` (a training checkpoint, `OUT/checkpoint`) with the dense head from
    /// its `extras.safetensors`; the box parametrisation (`dense_absolute`) is the run's own,
    /// read from the checkpoint's `state.json`. `nms_iou` in `[0, 1]`.
    ///
    /// # Errors
    /// A folder, extras or state file that does not load, one without a dense head, or an
    /// `nms_iou` outside `[0, 1]`.
    pub fn load(dir: &std::path::Path, nms_iou: f64) -> crate::Result<Self> {
        if !(0.0..=1.0).contains(&nms_iou) {
            return Err(crate::Error::Invalid {
                what: "NMS IoU".into(),
                value: nms_iou.to_string(),
                expected: "in [0, 1]".into(),
            });
        }
        let detr = crate::Detr::load(dir)?;
        let device = crate::default_device();
        let mut head = DenseHead::new(detr.config.d_model, detr.config.num_labels, &device);
        load_dense_head(&mut head, &dir.join("extras.safetensors"), &device)?;
        let spath = dir.join("state.json");
        let text = std::fs::read_to_string(&spath).map_err(crate::Error::io(&spath))?;
        let state: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| crate::Error::Checkpoint {
                path: spath.clone(),
                msg: e.to_string(),
            })?;
        // absent in a run from before the option: its default, relative boxes
        let absolute = state["fingerprint"]["config"]["dense_absolute"]
            .as_bool()
            .unwrap_or(false);
        Ok(Self {
            detr,
            head,
            absolute,
            nms_iou,
        })
    }

    /// Detections in one RGB8 image, one per encoder token (its most probable real class),
    /// boxes in the image's pixels, before suppression.
    fn raw(
        &self,
        rgb: &[u8],
        width: usize,
        height: usize,
    ) -> crate::Result<Vec<(usize, f32, [f32; 4])>> {
        let p = crate::preprocess::preprocess(rgb, width, height, &self.detr.processor)?;
        let device = crate::default_device();
        let x: Tensor<4> = Tensor::from_data(
            TensorData::new(p.pixel_values, [1, 3, p.height, p.width]),
            &device,
        );
        let enc = self.detr.model.encode(x, None)?;
        let [_, s, _] = enc.memory.dims();
        let (c, c1) = (self.head.classes, self.head.classes + 1);
        let y = self
            .head
            .out
            .forward(relu(self.head.hidden.forward(enc.memory)))
            .reshape([s, c1 + 4]);
        let o = y.clone().slice([0..s, c1..c1 + 4]);
        let probs = crate::host_f32(
            softmax(y.slice([0..s, 0..c1]), 1),
            "dense class probabilities",
        )?;
        let sizes = crate::host_f32(sigmoid(o.clone().slice([0..s, 2..4])), "dense box sizes")?;
        let centres = o.slice([0..s, 0..2]);
        let centres = crate::host_f32(
            if self.absolute {
                sigmoid(centres)
            } else {
                centres
            },
            "dense box centres",
        )?;
        let gw = enc.grid[1];
        let (sx, sy) = {
            let st = self.detr.model.backbone.stride() as f32;
            (st / p.width as f32, st / p.height as f32)
        };
        Ok((0..s)
            .map(|cell| {
                let (label, score) = probs[cell * c1..cell * c1 + c]
                    .iter()
                    .copied()
                    .enumerate()
                    .fold((0, f32::NEG_INFINITY), |a, b| if b.1 > a.1 { b } else { a });
                let [ox, oy] = [centres[2 * cell], centres[2 * cell + 1]];
                // as the loss decodes them: `(j + ½ + oₓ)·S / W`, or absolute
                let (cx, cy) = if self.absolute {
                    (ox, oy)
                } else {
                    let (i, j) = ((cell / gw) as f32, (cell % gw) as f32);
                    ((j + 0.5 + ox) * sx, (i + 0.5 + oy) * sy)
                };
                let b = cxcywh_to_xyxy([cx, cy, sizes[2 * cell], sizes[2 * cell + 1]]);
                (label, score, scale(b, width as f32, height as f32))
            })
            .collect())
    }
}

impl crate::voc::Detector for DenseDetector {
    fn detect_file(
        &self,
        path: &std::path::Path,
    ) -> crate::Result<Vec<crate::voc::ImageDetection>> {
        let (rgb, w, h) = crate::infer::read_rgb(path)?;
        let mut raw = self.raw(&rgb, w, h)?;
        raw.sort_by(|a, b| b.1.total_cmp(&a.1));
        let mut kept: Vec<(usize, f32, [f32; 4])> = Vec::new();
        for d in raw {
            let suppressed = kept
                .iter()
                .any(|k| k.0 == d.0 && f64::from(crate::boxes::iou(k.2, d.2)) > self.nms_iou);
            if !suppressed {
                kept.push(d);
            }
        }
        let names = &self.detr.config.id2label;
        Ok(kept
            .into_iter()
            .map(|(label, score, b)| crate::voc::ImageDetection {
                image: String::new(),
                class: names
                    .get(label)
                    .cloned()
                    .unwrap_or_else(|| label.to_string()),
                score: f64::from(score),
                bbox: b.map(f64::from),
            })
            .collect())
    }
}

/// Load the dense head alone from a training checkpoint's `extras.safetensors` (other
/// training-only tensors in the file are ignored); every dense tensor must be there and fit.
pub(crate) fn load_dense_head(
    head: &mut DenseHead,
    path: &std::path::Path,
    device: &Device,
) -> crate::Result<()> {
    let mut loader = crate::hf::Loader {
        path,
        map: crate::hf::read_safetensors(path)?,
        device: device.clone(),
    };
    crate::hf::visit_linear(&mut loader, "dense.hidden", &mut head.hidden)?;
    crate::hf::visit_linear(&mut loader, "dense.out", &mut head.out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cell_takes_the_smallest_box_over_its_centre_and_padding_is_ignored() {
        // 80 × 64 px image on a 3 × 3 grid: column 2 and row 2 centre at 80 px, past the image.
        let big = [0.5, 0.5, 1.0, 1.0];
        // 16 × 16 px box centred at (40, 40): inside cell (1, 1) only.
        let small = [0.5, 40.0 / 64.0, 0.2, 0.25];
        let a = assign([3, 3], 32, 80, 64, &[0, 1], &[big, small]);
        assert_eq!(a.ignored, vec![2, 5, 6, 7, 8]);
        // cell (1,1): centre (48, 48) is outside the small box (32..48 edge), but the small
        // box's centre (40, 40) lies in the cell, and it is the smaller one.
        let labels: Vec<(usize, usize)> = a.positives.iter().map(|p| (p.0, p.1)).collect();
        assert_eq!(labels, vec![(0, 0), (1, 0), (3, 0), (4, 1)]);
    }

    #[test]
    fn the_loss_is_finite_positive_and_trains_the_head_in_both_parametrisations() {
        let dev = Device::default().autodiff();
        let head = DenseHead::new(8, 3, &dev);
        let memory: Tensor<3> = Tensor::random(
            [1, 6, 8],
            burn::tensor::Distribution::Normal(0.0, 1.0),
            &dev,
        );
        let boxes = [[0.3, 0.4, 0.2, 0.3]];
        let im = DenseImage {
            size: (96, 64),
            labels: &[2],
            boxes: &boxes,
        };
        for absolute in [false, true] {
            let w = DenseWeights {
                eos_coef: 0.1,
                ce: 1.0,
                l1: 5.0,
                giou: 2.0,
                absolute,
            };
            let l = dense_loss(&head, memory.clone(), [2, 3], 32, &[im], w, &dev);
            let v: f32 = l.clone().into_scalar();
            assert!(v.is_finite() && v > 0.0, "{v}");
            let g = l.backward();
            let gw = head.out.weight.grad(&g).unwrap();
            assert!(gw.abs().sum().into_scalar::<f32>() > 0.0);
        }
    }

    #[test]
    fn no_boxes_means_all_background() {
        let a = assign([2, 2], 32, 64, 64, &[], &[]);
        assert!(a.positives.is_empty() && a.ignored.is_empty());
    }
}
