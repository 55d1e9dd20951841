//! DETR's sine position embedding (Carion et al. 2020, HF `DetrSinePositionEmbedding` with
//! `normalize=True`), computed on the host from the feature-level pixel mask.
//!
//! With `m` the mask (1 = real pixel), `ŷ = cumsum_rows(m)`, `x̂ = cumsum_cols(m)`, normalised
//! as `ŷ / (ŷ_last + 1e-6) · 2π` (and likewise `x̂`). For `n = d/2` features and `k < n`,
//! `τ_k = 10000^(2⌊k/2⌋/n)`; feature `k` of each half is `sin(ŷ/τ_k)` for even `k` and
//! `cos(ŷ/τ_k)` for odd `k` (interleaved). The `y` half comes before the `x` half, so the
//! embedding of a position is `[y₀ … y_{n−1}, x₀ … x_{n−1}]`. Arithmetic in f32, as torch.

/// Feature-level mask by PyTorch's legacy `nearest` interpolation of the pixel mask:
/// output `(i, j)` takes input `(⌊i·H/h⌋, ⌊j·W/w⌋)` with the scale in f32.
/// `mask`: `[H·W]` row-major, true = real pixel. Returns `[h·w]`.
#[must_use]
pub fn downsample_mask(
    mask: &[bool],
    height: usize,
    width: usize,
    h: usize,
    w: usize,
) -> Vec<bool> {
    let sy = height as f32 / h as f32;
    let sx = width as f32 / w as f32;
    let mut out = Vec::with_capacity(h * w);
    for i in 0..h {
        let iy = ((i as f32 * sy).floor() as usize).min(height - 1);
        for j in 0..w {
            let ix = ((j as f32 * sx).floor() as usize).min(width - 1);
            out.push(mask[iy * width + ix]);
        }
    }
    out
}

/// The embedding for one image: `mask` `[h·w]` (true = real) → `[h·w, d_model]` row-major,
/// positions in row-major order (the order of the flattened feature map).
#[must_use]
pub fn sine_embedding(mask: &[bool], h: usize, w: usize, d_model: usize) -> Vec<f32> {
    let n = d_model / 2;
    let scale = 2.0 * std::f32::consts::PI;
    let mut y = vec![0f32; h * w];
    let mut x = vec![0f32; h * w];
    for j in 0..w {
        let mut acc = 0f32;
        for i in 0..h {
            acc += f32::from(u8::from(mask[i * w + j]));
            y[i * w + j] = acc;
        }
    }
    for i in 0..h {
        let mut acc = 0f32;
        for j in 0..w {
            acc += f32::from(u8::from(mask[i * w + j]));
            x[i * w + j] = acc;
        }
    }
    for j in 0..w {
        let last = y[(h - 1) * w + j] + 1e-6;
        for i in 0..h {
            y[i * w + j] = y[i * w + j] / last * scale;
        }
    }
    for i in 0..h {
        let last = x[i * w + w - 1] + 1e-6;
        for j in 0..w {
            x[i * w + j] = x[i * w + j] / last * scale;
        }
    }
    let dim_t = temperatures(n);
    let mut out = vec![0f32; h * w * d_model];
    for p in 0..h * w {
        embed(&mut out[p * d_model..(p + 1) * d_model], y[p], x[p], &dim_t);
    }
    out
}

/// `τ_k = 10000^(2⌊k/2⌋/n)`, `k < n`.
fn temperatures(n: usize) -> Vec<f32> {
    (0..n)
        .map(|k| 10000f32.powf((2 * (k / 2)) as f32 / n as f32))
        .collect()
}

/// One position's row `[y₀ … y_{n−1}, x₀ … x_{n−1}]` from its scaled coordinates `ŷ`, `x̂`.
fn embed(row: &mut [f32], y: f32, x: f32, dim_t: &[f32]) {
    let n = dim_t.len();
    for (k, &t) in dim_t.iter().enumerate() {
        let (vy, vx) = (y / t, x / t);
        if k % 2 == 0 {
            row[k] = vy.sin();
            row[n + k] = vx.sin();
        } else {
            row[k] = vy.cos();
            row[n + k] = vx.cos();
        }
    }
}

/// The embedding of one point at normalised coordinates `(x, y)` in `(0, 1]` (the encoder's
/// position `(i, j)` of an `h × w` map is `((j + 1)/w, (i + 1)/h)`, up to the `1e-6`): `[d]`.
#[must_use]
pub fn sine_embedding_at(x: f32, y: f32, d_model: usize) -> Vec<f32> {
    let scale = 2.0 * std::f32::consts::PI;
    let mut row = vec![0f32; d_model];
    embed(&mut row, y * scale, x * scale, &temperatures(d_model / 2));
    row
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn full_mask_first_position() {
        let m = vec![true; 6];
        let e = sine_embedding(&m, 2, 3, 8);
        // position (0,0): ŷ = 1/2·2π = π, x̂ = 1/3·2π; τ = [1, 1, 100, 100]
        let y = std::f32::consts::PI / (2.0 + 1e-6) * 2.0;
        assert!((e[0] - y.sin()).abs() < 1e-6);
        assert!((e[1] - y.cos()).abs() < 1e-6);
        assert!((e[2] - (y / 100.0).sin()).abs() < 1e-6);
        let x = 1.0 / (3.0 + 1e-6) * 2.0 * std::f32::consts::PI;
        assert!((e[4] - x.sin()).abs() < 1e-6);
        assert!((e[5] - x.cos()).abs() < 1e-6);
    }

    #[test]
    fn nearest_downsample_matches_torch_rule() {
        // 5 → 2: scale 2.5, picks rows 0 and 2.
        let mut m = vec![false; 5];
        m[2] = true;
        assert_eq!(downsample_mask(&m, 5, 1, 2, 1), vec![false, true]);
    }
}
