//! Axis-aligned boxes: the two parametrisations DETR uses, area, IoU and generalised IoU, as
//! DETR's `util/box_ops.py` computes them (same operation order, in `f32`).
//!
//! - `xyxy`: `[x0, y0, x1, y1]`, corners in continuous image coordinates (x right, y down,
//!   `x1 ≥ x0`, `y1 ≥ y0`), in pixels or normalised to [0, 1]; width `x1 − x0` (no `+1`: this is
//!   not the VOC devkit's pixel-index convention, see [`crate::eval`]).
//! - `cxcywh`: `[cx, cy, w, h]`, DETR's regression target, normalised by the image size.
//!
//! `IoU(a, b) = |a ∩ b| / |a ∪ b|`; `GIoU(a, b) = IoU − (|C| − |a ∪ b|) / |C|` with `C` the
//! smallest box enclosing both (Rezatofighi et al., CVPR 2019), in [−1, 1]. As in PyTorch,
//! degenerate boxes give NaN (0/0); [`crate::matcher`] rejects them first, as DETR asserts.

/// A box `[x0, y0, x1, y1]`.
pub type Xyxy = [f32; 4];
/// A box `[cx, cy, w, h]`.
pub type Cxcywh = [f32; 4];

/// `[cx, cy, w, h] → [cx − w/2, cy − h/2, cx + w/2, cy + h/2]` (DETR's `box_cxcywh_to_xyxy`).
#[must_use]
pub fn cxcywh_to_xyxy(b: Cxcywh) -> Xyxy {
    let [cx, cy, w, h] = b;
    [cx - 0.5 * w, cy - 0.5 * h, cx + 0.5 * w, cy + 0.5 * h]
}

/// `[x0, y0, x1, y1] → [(x0 + x1)/2, (y0 + y1)/2, x1 − x0, y1 − y0]`.
#[must_use]
pub fn xyxy_to_cxcywh(b: Xyxy) -> Cxcywh {
    let [x0, y0, x1, y1] = b;
    [(x0 + x1) / 2.0, (y0 + y1) / 2.0, x1 - x0, y1 - y0]
}

/// Area `(x1 − x0)(y1 − y0)` (negative for an inverted box, as torchvision's `box_area`).
#[must_use]
pub fn area(b: Xyxy) -> f32 {
    (b[2] - b[0]) * (b[3] - b[1])
}

/// Intersection and union areas of two boxes.
#[must_use]
pub fn inter_union(a: Xyxy, b: Xyxy) -> (f32, f32) {
    let w = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let h = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = w * h;
    (inter, area(a) + area(b) - inter)
}

/// Intersection over union, in [0, 1] (NaN for two empty boxes).
#[must_use]
pub fn iou(a: Xyxy, b: Xyxy) -> f32 {
    let (inter, union) = inter_union(a, b);
    inter / union
}

/// Generalised IoU, in [−1, 1] (NaN for degenerate boxes).
#[must_use]
pub fn giou(a: Xyxy, b: Xyxy) -> f32 {
    let (inter, union) = inter_union(a, b);
    let iou = inter / union;
    let w = (a[2].max(b[2]) - a[0].min(b[0])).max(0.0);
    let h = (a[3].max(b[3]) - a[1].min(b[1])).max(0.0);
    let enclosing = w * h;
    iou - (enclosing - union) / enclosing
}

/// The `[a.len(), b.len()]` row-major matrix of `f(a[i], b[j])`.
#[must_use]
pub fn pairwise(a: &[Xyxy], b: &[Xyxy], f: impl Fn(Xyxy, Xyxy) -> f32) -> Vec<f32> {
    a.iter()
        .flat_map(|&p| b.iter().map(move |&q| (p, q)))
        .map(|(p, q)| f(p, q))
        .collect()
}

/// Scales a normalised box by the image size `(w, h)` in pixels.
#[must_use]
pub fn scale(b: Xyxy, width: f32, height: f32) -> Xyxy {
    [b[0] * width, b[1] * height, b[2] * width, b[3] * height]
}

/// Flips a normalised `xyxy` box horizontally (`x → 1 − x`), for flip augmentation.
#[must_use]
pub fn hflip(b: Xyxy) -> Xyxy {
    [1.0 - b[2], b[1], 1.0 - b[0], b[3]]
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn conversions_round_trip() {
        let b = [0.3, 0.4, 0.2, 0.1];
        let x = cxcywh_to_xyxy(b);
        assert_relative_eq!(
            x.as_slice(),
            [0.2, 0.35, 0.4, 0.45].as_slice(),
            epsilon = 1e-7
        );
        assert_relative_eq!(xyxy_to_cxcywh(x).as_slice(), b.as_slice(), epsilon = 1e-7);
    }

    #[test]
    fn iou_by_hand() {
        // Two 2×2 squares overlapping in a 1×2 strip: 2 / (4 + 4 − 2) = 1/3.
        let a = [0.0, 0.0, 2.0, 2.0];
        let b = [1.0, 0.0, 3.0, 2.0];
        assert_relative_eq!(iou(a, b), 1.0 / 3.0);
        // Enclosing 3×2 = 6, union 6: GIoU = IoU.
        assert_relative_eq!(giou(a, b), 1.0 / 3.0);
        assert_eq!(iou(a, a), 1.0);
        assert_eq!(giou(a, a), 1.0);
    }

    #[test]
    fn giou_disjoint_is_negative() {
        // Unit squares at x ∈ [0,1] and [2,3]: IoU 0, C = 3×1, union 2 → GIoU = −1/3.
        let a = [0.0, 0.0, 1.0, 1.0];
        let b = [2.0, 0.0, 3.0, 1.0];
        assert_eq!(iou(a, b), 0.0);
        assert_relative_eq!(giou(a, b), -1.0 / 3.0);
        // Far apart tends to −1.
        let c = [1000.0, 1000.0, 1001.0, 1001.0];
        assert!(giou(a, c) < -0.99);
    }

    #[test]
    fn pairwise_layout_and_flip() {
        let a = [[0.0, 0.0, 1.0, 1.0], [0.0, 0.0, 2.0, 2.0]];
        let b = [[0.0, 0.0, 1.0, 1.0]];
        assert_eq!(pairwise(&a, &b, iou), vec![1.0, 0.25]);
        assert_eq!(hflip([0.1, 0.2, 0.3, 0.4]), [0.7, 0.2, 0.9, 0.4]);
        assert_eq!(
            scale([0.5, 0.5, 1.0, 1.0], 640.0, 480.0),
            [320.0, 240.0, 640.0, 480.0]
        );
    }
}
