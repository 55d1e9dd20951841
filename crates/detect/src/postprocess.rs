//! DETR post-processing (`DetrImageProcessor.post_process_object_detection`): per query,
//! `p = softmax(logits)`; score and label are the max and arg-max of `p` over the real
//! classes (the last, "no object", dropped); the box `(cx, cy, w, h)` becomes
//! `(cx − w/2, cy − h/2, cx + w/2, cy + h/2)` scaled by the original `(W, H, W, H)` in pixels;
//! queries with `score > threshold` are kept, in query order. No NMS, no clamping to the
//! image. Arithmetic in f32, as torch.

/// One detection in an image.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Detection {
    /// The query that produced it.
    pub query: usize,
    /// Class id (index into `id2label`).
    pub label: usize,
    /// Class name (`"class"` in JSON).
    #[serde(rename = "class")]
    pub class_name: String,
    /// Softmax probability of `label`.
    pub score: f32,
    /// `[x0, y0, x1, y1]` in pixels of the original image (not clamped; `"box"` in JSON).
    #[serde(rename = "box")]
    pub box_xyxy: [f32; 4],
}

/// Post-process one image's `logits` `[Q, C+1]` and `boxes` `[Q, 4]` (row-major).
/// `(width, height)`: the original image size in pixels.
#[must_use]
pub fn post_process(
    logits: &[f32],
    boxes: &[f32],
    num_classes_plus_one: usize,
    width: usize,
    height: usize,
    threshold: f32,
    id2label: &[String],
) -> Vec<Detection> {
    let c1 = num_classes_plus_one;
    let q = logits.len() / c1.max(1);
    let (w, h) = (width as f32, height as f32);
    let mut out = Vec::new();
    for i in 0..q {
        let row = &logits[i * c1..(i + 1) * c1];
        let m = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let exps: Vec<f32> = row.iter().map(|&x| (x - m).exp()).collect();
        let sum: f32 = exps.iter().sum();
        let mut best = 0usize;
        let mut score = f32::NEG_INFINITY;
        for (k, &e) in exps[..c1 - 1].iter().enumerate() {
            let p = e / sum;
            if p > score {
                score = p;
                best = k;
            }
        }
        if score > threshold {
            let b = &boxes[i * 4..i * 4 + 4];
            let (cx, cy, bw, bh) = (b[0], b[1], b[2], b[3]);
            out.push(Detection {
                query: i,
                label: best,
                class_name: id2label.get(best).cloned().unwrap_or_default(),
                score,
                box_xyxy: [
                    (cx - 0.5 * bw) * w,
                    (cy - 0.5 * bh) * h,
                    (cx + 0.5 * bw) * w,
                    (cy + 0.5 * bh) * h,
                ],
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn softmax_threshold_and_boxes() {
        // two queries, classes {a, b} + no-object
        let logits = [2.0, 0.0, 0.0, 0.0, 0.0, 5.0];
        let boxes = [0.5, 0.5, 0.2, 0.4, 0.1, 0.1, 0.1, 0.1];
        let names = ["a".to_owned(), "b".to_owned()];
        let d = post_process(&logits, &boxes, 3, 100, 50, 0.5, &names);
        assert_eq!(d.len(), 1);
        assert_eq!(d[0].label, 0);
        let e2 = 2f32.exp();
        assert!((d[0].score - e2 / (e2 + 2.0)).abs() < 1e-6);
        for (a, b) in d[0].box_xyxy.iter().zip([40.0, 15.0, 60.0, 35.0]) {
            assert!((a - b).abs() < 1e-4, "{:?}", d[0].box_xyxy);
        }
        // threshold 0 keeps every query
        assert_eq!(
            post_process(&logits, &boxes, 3, 100, 50, 0.0, &names).len(),
            2
        );
    }
}
