//! Denoising queries (DN-DETR, Li et al., *DN-DETR: Accelerate DETR Training by Introducing
//! Query DeNoising*, CVPR 2022) as a training-only aid for a plain DETR.
//!
//! DN-DETR traces part of DETR's slow convergence to the instability of the bipartite match
//! early in training (a query's target changes from step to step), and adds, during training
//! only, queries made from noised copies of the ground-truth boxes whose task is to reconstruct
//! their own object: a loss without matching that teaches the decoder to look near a box and
//! refine it. DN-DETR reports DETR's accuracy in half the epochs.
//!
//! DN-DETR's queries are boxes (DAB-DETR's anchor boxes); a plain DETR's query is a learned
//! position vector with a zero input, and the saved detector must stay that. So here a noised
//! object `(l', cx', cy', w', h')` becomes a decoder query of the detector's own decoder with
//! - position `sine(cx', cy')`, the encoder's position code ([`sine_embedding_at`]) at the
//!   noised centre: the code the memory's tokens carry there;
//! - input `E[l'] + W·(w', h')`: a label embedding and a linear code of the noised size, both
//!   training-only ([`DnEmbed`], kept in the checkpoint's `extras.safetensors`).
//!
//! Its loss is the set loss's terms against its own object, with no match and no "no object":
//! cross-entropy to `l` (the true label), `‖b − b̂‖₁` and `1 − GIoU`, weighted as the set loss's
//! (`λ_ce`, `λ_L1`, `λ_giou`), the cross-entropy averaged over the denoising queries and the box
//! terms divided by `G·N` (`N` the batch's boxes as in the set loss), on every decoder layer
//! with auxiliary losses.
//!
//! Noise (DN-DETR §3.3, its code's `box_noise_scale` λ and `label_noise_ratio` p):
//! `cx' = cx + λ·(w/2)·u₁`, `cy' = cy + λ·(h/2)·u₂`, `w' = w·(1 + λ·u₃)`, `h' = h·(1 + λ·u₄)`,
//! `uₖ ~ U(−1, 1)`, then clipped to `[0, 1]` (sizes to at least `1e-3`); with probability `p`
//! the label is replaced by one drawn uniformly from all classes. DN-DETR uses λ = 0.4,
//! p = 0.2.
//!
//! Groups: `G` noised copies of each image's objects. Each (group, image) is decoded as its own
//! batch entry on that image's memory, so no group sees another, nor the matching queries
//! (what DN-DETR's attention mask enforces; unlike it, the denoising queries do not see the
//! matching ones either). Within an entry, the padding queries (images with fewer objects than
//! the batch's most) are masked out of self-attention.

use burn::module::{Module, Param};
use burn::nn::{Linear, LinearConfig};
use burn::tensor::activation::log_softmax;
use burn::tensor::{Bool, Device, Distribution, Int, Tensor, TensorData};
use rand::Rng;

use crate::loss::box_terms;
use crate::model::position::sine_embedding_at;
use crate::model::{DetrModel, Encoded, Predictions};

/// The training-only embeddings of the denoising queries' inputs.
#[derive(Module, Debug)]
pub struct DnEmbed {
    /// Label embedding `E`, `[C, d]`.
    pub label: Param<Tensor<2>>,
    /// The size code `W`, `(w, h) → d`.
    pub size: Linear,
}

impl DnEmbed {
    /// Fresh embeddings for `classes` real classes and a `d`-wide decoder.
    #[must_use]
    pub fn new(d: usize, classes: usize, device: &Device) -> Self {
        Self {
            label: Param::from_tensor(Tensor::random(
                [classes, d],
                Distribution::Normal(0.0, 1.0),
                device,
            )),
            size: LinearConfig::new(2, d).init(device),
        }
    }
}

/// The noise of the denoising queries (module doc).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DnNoise {
    /// Groups `G` of noised copies.
    pub groups: usize,
    /// Box noise scale λ.
    pub box_noise: f64,
    /// Label flip probability p.
    pub label_noise: f64,
    /// Real classes.
    pub classes: usize,
}

/// One image's denoising queries: `G·n` noised objects, group-major (`g·n + j` is object `j`
/// of group `g`), and the `n` objects they reconstruct.
#[derive(Debug, Clone, PartialEq)]
pub struct DnImage {
    /// Noised labels, `G·n`.
    pub labels: Vec<usize>,
    /// Noised boxes `(cx, cy, w, h)`, `G·n`.
    pub boxes: Vec<[f32; 4]>,
}

/// One noised copy of box `b` (`cxcywh`, normalised) with scale `lambda`.
#[must_use]
pub fn noise_box(b: [f32; 4], lambda: f32, rng: &mut impl Rng) -> [f32; 4] {
    let mut u = || rng.random_range(-1.0f32..=1.0);
    let [cx, cy, w, h] = b;
    let cx = (cx + lambda * 0.5 * w * u()).clamp(0.0, 1.0);
    let cy = (cy + lambda * 0.5 * h * u()).clamp(0.0, 1.0);
    let w = (w * (1.0 + lambda * u())).clamp(1e-3, 1.0);
    let h = (h * (1.0 + lambda * u())).clamp(1e-3, 1.0);
    [cx, cy, w, h]
}

/// The denoising queries of one image with objects `labels`, `boxes`.
#[must_use]
pub fn noise_image(
    labels: &[usize],
    boxes: &[[f32; 4]],
    noise: &DnNoise,
    rng: &mut impl Rng,
) -> DnImage {
    let n = labels.len().min(boxes.len());
    let mut out = DnImage {
        labels: Vec::with_capacity(noise.groups * n),
        boxes: Vec::with_capacity(noise.groups * n),
    };
    for _ in 0..noise.groups {
        for j in 0..n {
            let flip = noise.classes > 0 && rng.random_bool(noise.label_noise.clamp(0.0, 1.0));
            out.labels.push(if flip {
                rng.random_range(0..noise.classes)
            } else {
                labels[j]
            });
            out.boxes
                .push(noise_box(boxes[j], noise.box_noise as f32, rng));
        }
    }
    out
}

/// The host-side layout of a batch's denoising queries: `G·B` entries (group-major, entry
/// `g·B + i` is group `g` of image `i`, as [`Encoded::repeat`] lays out the memory), each of
/// `m` queries, `m` the batch's most objects.
#[derive(Debug, Clone, PartialEq)]
pub struct DnLayout {
    /// Entries `G·B`.
    pub entries: usize,
    /// Queries per entry `m`.
    pub per_entry: usize,
    /// Label of each query slot, `G·B·m` (padding: 0).
    pub labels: Vec<i64>,
    /// Noised `(w, h)` of each slot, `G·B·m·2` (padding: 0).
    pub sizes: Vec<f32>,
    /// Query positions `sine(cx, cy)`, `G·B·m·d`.
    pub positions: Vec<f32>,
    /// Self-attention key padding `G·B·m` (true = padding; slot 0 never is, so no query
    /// attends to nothing).
    pub pad: Vec<bool>,
    /// For each real query: its slot, its target label and box.
    pub real: Vec<(usize, usize, [f32; 4])>,
}

/// Lay out `dn` (one per image) against the images' `targets` for a `d`-wide decoder;
/// `None` when the batch has no objects.
#[must_use]
pub fn layout(
    dn: &[DnImage],
    targets: &[(Vec<usize>, Vec<[f32; 4]>)],
    groups: usize,
    d: usize,
) -> Option<DnLayout> {
    let b = targets.len();
    let m = targets.iter().map(|t| t.0.len()).max().unwrap_or(0);
    if m == 0 || groups == 0 {
        return None;
    }
    let entries = groups * b;
    let mut l = DnLayout {
        entries,
        per_entry: m,
        labels: vec![0; entries * m],
        sizes: vec![0.0; entries * m * 2],
        positions: Vec::with_capacity(entries * m * d),
        pad: vec![true; entries * m],
        real: Vec::new(),
    };
    let centre = sine_embedding_at(0.5, 0.5, d);
    for g in 0..groups {
        for (i, ((tl, tb), q)) in targets.iter().zip(dn).enumerate() {
            let n = tl.len();
            for j in 0..m {
                let slot = (g * b + i) * m + j;
                if j < n {
                    let k = g * n + j;
                    let nb = q.boxes[k];
                    l.labels[slot] = q.labels[k] as i64;
                    l.sizes[slot * 2] = nb[2];
                    l.sizes[slot * 2 + 1] = nb[3];
                    l.positions.extend(sine_embedding_at(nb[0], nb[1], d));
                    l.pad[slot] = false;
                    l.real.push((slot, tl[j], tb[j]));
                } else {
                    l.positions.extend_from_slice(&centre);
                    l.pad[slot] = j > 0;
                }
            }
        }
    }
    Some(l)
}

/// Decode the denoising queries of `l` on `enc` (the batch's memory, `[B, …]`): the last
/// layer's predictions and, with `aux`, every earlier one's, each `[G·B, m, …]`.
pub fn decode(
    model: &DetrModel,
    embed: &DnEmbed,
    enc: &Encoded,
    l: &DnLayout,
    aux: bool,
) -> (Predictions, Vec<Predictions>) {
    let device = embed.label.device();
    let (e, m) = (l.entries, l.per_entry);
    let d = model.d_model;
    let labels: Tensor<1, Int> =
        Tensor::from_data(TensorData::new(l.labels.clone(), [e * m]), &device);
    let sizes: Tensor<2> = Tensor::from_data(TensorData::new(l.sizes.clone(), [e * m, 2]), &device);
    let t0 = (embed.label.val().select(0, labels) + embed.size.forward(sizes)).reshape([e, m, d]);
    let qpos: Tensor<3> =
        Tensor::from_data(TensorData::new(l.positions.clone(), [e, m, d]), &device);
    let pad: Tensor<2, Bool> = Tensor::from_data(TensorData::new(l.pad.clone(), [e, m]), &device);
    let groups = e / enc.memory.dims()[0];
    model.decode_from(&enc.repeat(groups), t0, qpos, Some(&pad), aux)
}

/// The reconstruction loss of one decoder output `p` (`[G·B, m, …]`) of the queries of `l`
/// (module doc): the weighted total with its graph. `norm` is `G·N`.
pub fn loss(
    p: &Predictions,
    l: &DnLayout,
    weights: [f32; 3],
    norm: f32,
    device: &Device,
) -> Tensor<1> {
    let [e, m, c1] = p.logits.dims();
    let n = l.real.len();
    let slots: Vec<i64> = l.real.iter().map(|r| r.0 as i64).collect();
    let cls: Vec<i64> = l.real.iter().map(|r| r.1 as i64).collect();
    let tb: Vec<f32> = l.real.iter().flat_map(|r| r.2).collect();
    let idx: Tensor<1, Int> = Tensor::from_data(TensorData::new(slots, [n]), device);
    let logits = p.logits.clone().reshape([e * m, c1]).select(0, idx.clone());
    let tc: Tensor<2, Int> = Tensor::from_data(TensorData::new(cls, [n, 1]), device);
    let ce = log_softmax(logits, 1).gather(1, tc).neg().mean();
    let src = p.boxes.clone().reshape([e * m, 4]).select(0, idx);
    let tgt: Tensor<2> = Tensor::from_data(TensorData::new(tb, [n, 4]), device);
    let (l1, gl) = box_terms(src, tgt, norm);
    ce.mul_scalar(weights[0]) + l1.mul_scalar(weights[1]) + gl.mul_scalar(weights[2])
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn noised_boxes_stay_within_the_noise_scale_and_the_image() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let b = [0.5, 0.4, 0.2, 0.1];
        for _ in 0..1000 {
            let [cx, cy, w, h] = noise_box(b, 0.4, &mut rng);
            assert!((cx - 0.5).abs() <= 0.4 * 0.1 + 1e-6, "{cx}");
            assert!((cy - 0.4).abs() <= 0.4 * 0.05 + 1e-6, "{cy}");
            assert!((0.12 - 1e-6..=0.28 + 1e-6).contains(&w), "{w}");
            assert!((0.06 - 1e-6..=0.14 + 1e-6).contains(&h), "{h}");
        }
        // at the border the centre is clipped into the image, a tiny size kept positive
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        for _ in 0..200 {
            let [cx, cy, w, h] = noise_box([0.0, 1.0, 1e-4, 1.0], 1.0, &mut rng);
            assert!((0.0..=1.0).contains(&cx) && (0.0..=1.0).contains(&cy));
            assert!(w >= 1e-3 && h <= 1.0);
        }
        // λ = 0 is the box itself
        assert_eq!(noise_box(b, 0.0, &mut rng), b);
    }

    #[test]
    fn label_flips_come_at_their_rate_and_the_stream_is_fixed_by_the_seed() {
        let noise = DnNoise {
            groups: 50,
            box_noise: 0.4,
            label_noise: 0.2,
            classes: 5,
        };
        let labels = vec![1usize; 40];
        let boxes = vec![[0.5f32, 0.5, 0.2, 0.2]; 40];
        let a = noise_image(&labels, &boxes, &noise, &mut ChaCha8Rng::seed_from_u64(9));
        let b = noise_image(&labels, &boxes, &noise, &mut ChaCha8Rng::seed_from_u64(9));
        assert_eq!(a, b);
        assert_eq!(a.labels.len(), 2000);
        // a flip draws any class, itself included: P(changed) = p·(C − 1)/C = 0.16
        let changed = a.labels.iter().filter(|&&l| l != 1).count() as f64 / 2000.0;
        assert!((changed - 0.16).abs() < 0.03, "{changed}");
        let none = DnNoise {
            label_noise: 0.0,
            ..noise
        };
        let c = noise_image(&labels, &boxes, &none, &mut ChaCha8Rng::seed_from_u64(9));
        assert!(c.labels.iter().all(|&l| l == 1));
    }

    #[test]
    fn the_layout_pads_to_the_batch_s_most_objects_group_major() {
        let targets = vec![
            (vec![2, 0], vec![[0.3, 0.3, 0.1, 0.1], [0.7, 0.6, 0.2, 0.3]]),
            (vec![], vec![]),
            (vec![1], vec![[0.5, 0.5, 0.4, 0.4]]),
        ];
        let noise = DnNoise {
            groups: 2,
            box_noise: 0.0,
            label_noise: 0.0,
            classes: 3,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let dn: Vec<_> = targets
            .iter()
            .map(|(l, b)| noise_image(l, b, &noise, &mut rng))
            .collect();
        let d = 8;
        let l = layout(&dn, &targets, 2, d).unwrap();
        assert_eq!((l.entries, l.per_entry), (6, 2));
        // entries: g0·img0, g0·img1, g0·img2, g1·img0, …; image 1 has no objects, its slot 0
        // stays visible so that its (unused) queries attend to something
        assert_eq!(
            l.pad,
            vec![
                false, false, false, true, false, true, false, false, false, true, false, true
            ]
        );
        let slots: Vec<_> = l.real.iter().map(|r| (r.0, r.1)).collect();
        assert_eq!(slots, vec![(0, 2), (1, 0), (4, 1), (6, 2), (7, 0), (10, 1)]);
        assert_eq!(l.labels[1], 0);
        assert_eq!(l.labels[4], 1);
        assert_eq!(&l.sizes[2..4], &[0.2, 0.3]);
        assert_eq!(&l.positions[d..2 * d], &sine_embedding_at(0.7, 0.6, d)[..]);
        assert_eq!(l.positions.len(), 12 * d);
        // without objects there is nothing to denoise
        let empty = vec![(vec![], vec![])];
        assert!(layout(&dn[1..2], &empty, 2, d).is_none());
    }

    #[test]
    fn the_loss_is_zero_for_a_perfect_reconstruction_and_counts_only_real_queries() {
        let device = crate::default_device();
        let targets = vec![
            (vec![1, 0], vec![[0.3, 0.3, 0.1, 0.1], [0.7, 0.6, 0.2, 0.3]]),
            (vec![1], vec![[0.5, 0.5, 0.4, 0.4]]),
        ];
        let noise = DnNoise {
            groups: 1,
            box_noise: 0.4,
            label_noise: 0.0,
            classes: 2,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let dn: Vec<_> = targets
            .iter()
            .map(|(l, b)| noise_image(l, b, &noise, &mut rng))
            .collect();
        let l = layout(&dn, &targets, 1, 8).unwrap();
        // predictions: every real slot exact and sure of its class; the padding slot (3) wrong
        let mut logits = vec![0f32; 4 * 3];
        let mut boxes = vec![0.9f32; 4 * 4];
        for &(slot, c, b) in &l.real {
            logits[slot * 3 + c] = 50.0;
            boxes[slot * 4..slot * 4 + 4].copy_from_slice(&b);
        }
        logits[3 * 3 + 2] = 50.0;
        let preds = |logits: &[f32], boxes: &[f32]| Predictions {
            logits: Tensor::from_data(TensorData::new(logits.to_vec(), [2, 2, 3]), &device),
            boxes: Tensor::from_data(TensorData::new(boxes.to_vec(), [2, 2, 4]), &device),
        };
        let v: f32 = loss(&preds(&logits, &boxes), &l, [1.0, 5.0, 2.0], 3.0, &device).into_scalar();
        assert!(v.abs() < 1e-4, "{v}");
        // one box off by 0.1 in cx: L1 0.1 / norm, times 5
        boxes[0] += 0.1;
        let v: f32 = loss(&preds(&logits, &boxes), &l, [1.0, 5.0, 0.0], 3.0, &device).into_scalar();
        assert!((v - 5.0 * 0.1 / 3.0).abs() < 1e-4, "{v}");
    }
}
