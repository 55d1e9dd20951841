//! Anchor-point initialisation of a DETR trained from scratch (a training aid; the model stays a
//! plain DETR that transformers loads).
//!
//! DETR's object queries start as random vectors, so at first every query attends everywhere
//! and the Hungarian matcher pairs queries with objects almost at random; Conditional DETR
//! (Meng et al., ICCV 2021) and Anchor DETR (Wang et al., AAAI 2022) trace much of DETR's slow
//! convergence to that missing spatial prior. Here the prior is put into DETR's own parameters:
//! - query `q` gets the sine position embedding ([`crate::model::position`]) of an anchor point
//!   `a_q` on a regular `n_x × n_y` grid over the image (cell centres), so its decoder
//!   positional input is the encoder's positional input at `a_q`;
//! - each decoder layer's cross-attention query and key projections start as `β·P + 0.1·W₀`
//!   (`W₀` their random init), `P` giving every head the 8 highest-frequency `y` channels and
//!   the 8 highest-frequency `x` channels of its input, so a head's logit at memory position `p`
//!   holds `β²/√d_h · Σ_k cos(ω_k (a − p))`, peaked at the anchor in both axes.
//!
//! `β = √3` makes that peak about 6 (at `d_h = 16`): each query starts out reading its own
//! neighbourhood, and matching is spatially consistent from the first step. Requires
//! `d_model / heads ≥ 16` and `d_model / 2 ≥ 8`.

use burn::module::Param;
use burn::nn::attention::MultiHeadAttention;
use burn::tensor::{Device, Tensor, TensorData};

use crate::model::DetrModel;
use crate::model::position::sine_embedding_at;

/// Anchor points `(x, y)` in `(0, 1)²` for `n` queries: a grid of cell centres, `n_x` columns
/// (about 4:3 wider than tall), filled row by row.
#[must_use]
pub fn anchor_points(n: usize) -> Vec<(f32, f32)> {
    if n == 0 {
        return Vec::new();
    }
    let nx = ((n as f64 * 4.0 / 3.0).sqrt().round() as usize).clamp(1, n);
    let ny = n.div_ceil(nx);
    (0..n)
        .map(|i| {
            let (cx, cy) = (i % nx, i / nx);
            ((cx as f32 + 0.5) / nx as f32, (cy as f32 + 0.5) / ny as f32)
        })
        .collect()
}

/// The `[n, d]` query positions: the sine embedding of each anchor point.
#[must_use]
pub fn anchor_embeddings(n: usize, d: usize, device: &Device) -> Tensor<2> {
    let data: Vec<f32> = anchor_points(n)
        .iter()
        .flat_map(|&(x, y)| sine_embedding_at(x, y, d))
        .collect();
    Tensor::from_data(TensorData::new(data, [n, d]), device)
}

/// The localising projection `β·P` (`[d_in, d_out]`, burn's `Linear` layout).
fn localising_projection(d: usize, heads: usize, beta: f32) -> Vec<f32> {
    let dh = d / heads;
    let n = d / 2;
    let mut w = vec![0f32; d * d];
    for h in 0..heads {
        for c in 0..dh.min(16) {
            let src = if c < 8 { c } else { n + c - 8 };
            w[src * d + h * dh + c] = beta;
        }
    }
    w
}

fn localise(m: &mut MultiHeadAttention, heads: usize, device: &Device) {
    let [d, _] = m.query.weight.dims();
    let p: Tensor<2> = Tensor::from_data(
        TensorData::new(localising_projection(d, heads, 3f32.sqrt()), [d, d]),
        device,
    );
    for lin in [&mut m.query, &mut m.key] {
        let w = lin.weight.val().mul_scalar(0.1) + p.clone();
        lin.weight = Param::from_tensor(w.detach());
        if let Some(b) = lin.bias.as_mut() {
            *b = Param::from_tensor(b.val().zeros_like().detach());
        }
    }
}

/// Query positions of `groups` extra query groups (Group DETR), each the anchors of
/// [`anchor_embeddings`] plus `N(0, 0.1²)` noise, so the groups do not start identical:
/// `[groups·n, d]`.
#[must_use]
pub fn anchor_groups(groups: usize, n: usize, d: usize, device: &Device) -> Tensor<2> {
    let a = anchor_embeddings(n, d, device);
    let noise = Tensor::random(
        [groups * n, d],
        burn::tensor::Distribution::Normal(0.0, 0.1),
        device,
    );
    (a.repeat_dim(0, groups) + noise).detach()
}

/// Put the anchor prior into a freshly initialised model (module doc).
#[must_use]
pub fn init_anchors(mut model: DetrModel, heads: usize, device: &Device) -> DetrModel {
    let [n, d] = model.query_position_embeddings.dims();
    model.query_position_embeddings = Param::from_tensor(anchor_embeddings(n, d, device));
    for layer in &mut model.decoder {
        localise(&mut layer.encoder_attn, heads, device);
    }
    model
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::model::position::sine_embedding;

    #[test]
    fn anchors_tile_the_image_and_embed_as_the_encoder_positions() {
        let a = anchor_points(20);
        assert_eq!(a.len(), 20);
        assert_eq!(a[0], (0.1, 0.125)); // 5 × 4 grid
        assert!(
            a.iter()
                .all(|&(x, y)| x > 0.0 && x < 1.0 && y > 0.0 && y < 1.0)
        );
        // a 4 × 5 feature map's position (row 1, column 2) is the point (3/5, 2/4)
        let grid = sine_embedding(&[true; 20], 4, 5, 32);
        let at = sine_embedding_at(3.0 / 5.0, 2.0 / 4.0, 32);
        let p = 5 + 2;
        for k in 0..32 {
            assert!((grid[p * 32 + k] - at[k]).abs() < 1e-5, "channel {k}");
        }
    }

    #[test]
    fn anchored_parameters_train_on_an_autodiff_device() {
        let dev = Device::default().autodiff();
        let spec = crate::train::TrainConfig {
            model: crate::train::ModelSpec {
                embedding_size: 8,
                hidden_sizes: vec![8, 8, 16, 16],
                depths: vec![1, 1, 1, 1],
                d_model: 32,
                encoder_layers: 1,
                decoder_layers: 2,
                heads: 2,
                ffn_dim: 32,
                num_queries: 5,
                ..crate::train::ModelSpec::default()
            },
            ..crate::train::TrainConfig::default()
        };
        let cfg = spec.detr_config_for(&["box".to_owned()]);
        let m = init_anchors(cfg.init(&dev).unwrap(), cfg.decoder_attention_heads, &dev);
        assert!(m.query_position_embeddings.val().is_require_grad());
        assert!(
            m.decoder[0]
                .encoder_attn
                .query
                .weight
                .val()
                .is_require_grad()
        );
        let g = anchor_groups(2, 3, 32, &dev);
        assert_eq!(g.dims(), [6, 32]);
    }

    #[test]
    fn each_head_of_the_localising_projection_peaks_at_its_anchor() {
        // logits of one head for an anchor against every position of a 6 × 8 map
        let (d, heads, h, w) = (128, 8, 6, 8);
        let p = localising_projection(d, heads, 3f32.sqrt());
        let pos = sine_embedding(&vec![true; h * w], h, w, d);
        let proj = |v: &[f32]| -> Vec<f32> {
            (0..d)
                .map(|o| (0..d).map(|i| v[i] * p[i * d + o]).sum())
                .collect()
        };
        let (ax, ay) = (5, 2); // column, row
        let q = proj(&sine_embedding_at(
            (ax + 1) as f32 / w as f32,
            (ay + 1) as f32 / h as f32,
            d,
        ));
        let dh = d / heads;
        for head in 0..heads {
            let logit = |r: usize, c: usize| -> f32 {
                let k = proj(&pos[(r * w + c) * d..(r * w + c + 1) * d]);
                (0..dh)
                    .map(|j| q[head * dh + j] * k[head * dh + j])
                    .sum::<f32>()
                    / (dh as f32).sqrt()
            };
            let best = (0..h * w)
                .max_by(|&i, &j| logit(i / w, i % w).total_cmp(&logit(j / w, j % w)))
                .unwrap();
            assert_eq!((best / w, best % w), (ay, ax), "head {head}");
            assert!(logit(ay, ax) > 5.0 && logit(ay, ax) - logit(0, 0) > 3.0);
        }
    }
}
