//! Kolmogorov–Arnold network layers (efficient-kan formulation).
//!
//! Each edge `(i → o)` carries a learnable univariate function
//!
//! `φ_oi(x) = w_b[o,i] · SiLU(x) + w_s[o,i] · Σ_c c[o,i,c] · B_c(x)`
//!
//! and the layer output is `y_o = Σ_i φ_oi(x_i)` (Liu et al. 2024, "KAN: Kolmogorov–Arnold
//! Networks", eq. 2.10; the efficient reformulation of Blealtan/efficient-kan, where the
//! spline term is one matmul over the flattened basis `[batch, in·(G+k)]`).
//!
//! `B_c` are the cardinal B-splines of order `k` (default 3, cubic) on a uniform grid of `G`
//! intervals (default 5) over `[grid_min, grid_max]` (default `[-1, 1]`), extended by `k`
//! knots on each side, so there are `G + 2k + 1` knots and `G + k` basis functions per input.
//! They are evaluated with the Cox–de Boor recursion
//! `B_{c,0}(x) = [t_c ≤ x < t_{c+1}]`,
//! `B_{c,p}(x) = (x − t_c)/(t_{c+p} − t_c) · B_{c,p−1}(x) + (t_{c+p+1} − x)/(t_{c+p+1} − t_{c+1}) · B_{c+1,p−1}(x)`.
//! Outside the grid every basis is zero and only the SiLU branch remains, hence the
//! LayerNorm the heads put in front of a KAN.
//!
//! Regularisation follows efficient-kan: the "L1" of an edge is the mean absolute spline
//! coefficient, `L = λ_act Σ |φ|₁ + λ_ent · (−Σ p log p)` with `p = |φ|₁ / Σ |φ|₁`.
//!
//! Grid update ([`KanLinear::update_grid`]) places the knots at data quantiles blended with a
//! uniform grid (`grid_eps`, default 0.02) and refits the coefficients by least squares so the
//! spline function is kept. One deliberate deviation from efficient-kan: efficient-kan stores
//! the least-squares solution in `spline_weight` but keeps `spline_scaler`, so its update does
//! *not* preserve the function unless the scaler is 1; here the scaler is reset to 1 so it does.
//!
//! Why not the `burn-efficient-kan` crate: version 0.3.0 depends on burn 0.16 (backend-generic
//! API), so it cannot be used with burn 0.22; the layer is ~200 lines and is checked against
//! efficient-kan itself, run in PyTorch (`tests/kan_parity.rs`, fixture made by
//! `tools/learn/kan_efficient_torch.py`: forward, bases, regularisation, the grid update and the
//! forward after it, to 1e-5), and against an earlier numpy port (`tools/learn/kan_reference.py`).
//!
//! Initialisation is efficient-kan's `reset_parameters`: Kaiming-uniform base and scaler
//! weights (`a = √5 · scale`), and spline coefficients that are the minimum-norm
//! least-squares fit (`curve2coeff`) of uniform noise in `±scale_noise/(2G)` sampled at the
//! `G + 1` grid points.
//!
//! Every parameter a grid update rebuilds keeps `require_grad` (a regression test guards
//! this: earlier the rebuilt spline weights silently stopped training).

use burn::config::Config;
use burn::module::{Module, Param};
use burn::tensor::activation::silu;
use burn::tensor::{Device, Distribution, Tensor, TensorData};

use crate::error::{Error, Result};

/// Configuration of one [`KanLinear`] layer.
#[derive(Config, Debug)]
pub struct KanLinearConfig {
    /// Input features.
    pub d_input: usize,
    /// Output features.
    pub d_output: usize,
    /// Grid intervals `G` (default 5).
    #[config(default = 5)]
    pub grid_size: usize,
    /// Spline order `k` (default 3, cubic).
    #[config(default = 3)]
    pub spline_order: usize,
    /// Lower end of the initial grid (default −1, standardised units).
    #[config(default = -1.0)]
    pub grid_min: f64,
    /// Upper end of the initial grid (default 1).
    #[config(default = 1.0)]
    pub grid_max: f64,
    /// Amplitude of the initial coefficient noise (default 0.1).
    #[config(default = 0.1)]
    pub scale_noise: f64,
    /// Scale of the base (SiLU) weight init (default 1).
    #[config(default = 1.0)]
    pub scale_base: f64,
    /// Scale of the spline scaler init (default 1).
    #[config(default = 1.0)]
    pub scale_spline: f64,
    /// Weight of the uniform grid in a grid update, in [0, 1] (default 0.02).
    #[config(default = 0.02)]
    pub grid_eps: f64,
}

/// One KAN layer: a `d_output × d_input` matrix of learnable univariate functions.
#[derive(Module, Debug)]
pub struct KanLinear {
    /// Knots, `[d_input, G + 2k + 1]`; not trained (changed only by grid updates).
    pub grid: Param<Tensor<2>>,
    /// SiLU-branch weights `w_b`, `[d_output, d_input]`.
    pub base_weight: Param<Tensor<2>>,
    /// Spline coefficients `c`, `[d_output, d_input, G + k]`.
    pub spline_weight: Param<Tensor<3>>,
    /// Per-edge spline scale `w_s`, `[d_output, d_input]`.
    pub spline_scaler: Param<Tensor<2>>,
    /// Grid intervals `G`.
    pub grid_size: usize,
    /// Spline order `k`.
    pub spline_order: usize,
    /// Uniform-grid weight in grid updates.
    pub grid_eps: f64,
}

/// Uniform extended knot vector: `G + 2k + 1` knots, spacing `(max − min)/G`, starting at
/// `min − k·h`.
#[must_use]
pub fn uniform_knots(grid_size: usize, spline_order: usize, min: f64, max: f64) -> Vec<f64> {
    let h = (max - min) / grid_size as f64;
    (0..grid_size + 2 * spline_order + 1)
        .map(|j| min + (j as f64 - spline_order as f64) * h)
        .collect()
}

/// B-spline basis values at `x` for `knots` (length `n`), order `order`, by Cox–de Boor in
/// f64; returns `n − order − 1` values. Uses the half-open convention `t_c ≤ x < t_{c+1}`.
#[must_use]
pub fn bspline_basis(x: f64, knots: &[f64], order: usize) -> Vec<f64> {
    let n = knots.len();
    if n < order + 2 {
        return Vec::new();
    }
    let mut b: Vec<f64> = (0..n - 1)
        .map(|c| f64::from(u8::from(knots[c] <= x && x < knots[c + 1])))
        .collect();
    for p in 1..=order {
        let m = n - 1 - p;
        let mut next = vec![0.0; m];
        for (c, v) in next.iter_mut().enumerate() {
            let left = (x - knots[c]) / (knots[c + p] - knots[c]) * b[c];
            let right = (knots[c + p + 1] - x) / (knots[c + p + 1] - knots[c + 1]) * b[c + 1];
            *v = left + right;
        }
        b = next;
    }
    b
}

impl KanLinearConfig {
    /// efficient-kan's `curve2coeff` of noise (module doc): `[d_output, d_input·(G + k)]`.
    /// The noise comes from the device's seeded generator; the fit is the same for every
    /// input because the initial grids are equal.
    fn noise_coefficients(&self, knots: &[f64], device: &Device) -> Tensor<2> {
        let (g, k) = (self.grid_size, self.spline_order);
        let c = g + k;
        let amp = 0.5 * self.scale_noise / g as f64;
        let noise = Tensor::<2>::random(
            [g + 1, self.d_input * self.d_output],
            Distribution::Uniform(-amp, amp),
            device,
        );
        // Basis at the G + 1 interior knots, and its minimum-norm pseudo-inverse (c × (G+1)).
        let mut a = nalgebra::DMatrix::<f64>::zeros(g + 1, c);
        for j in 0..=g {
            let x = knots[k + j];
            // The last interior knot sits on the half-open boundary: evaluate just inside.
            let x = if j == g {
                x - 1e-12 * (1.0 + x.abs())
            } else {
                x
            };
            for (cc, v) in bspline_basis(x, knots, k).into_iter().enumerate() {
                a[(j, cc)] = v;
            }
        }
        let pinv = a
            .pseudo_inverse(1e-12)
            .unwrap_or_else(|_| nalgebra::DMatrix::zeros(c, g + 1));
        let pinv: Vec<f32> = (0..c)
            .flat_map(|r| (0..=g).map(move |j| (r, j)))
            .map(|(r, j)| pinv[(r, j)] as f32)
            .collect();
        let pinv = Tensor::<2>::from_data(TensorData::new(pinv, [c, g + 1]), device);
        // [c, G+1] · [G+1, in·out] → [c, in·out] → [out, in, c].
        pinv.matmul(noise)
            .reshape([c, self.d_input, self.d_output])
            .permute([2, 1, 0])
            .reshape([self.d_output, self.d_input * c])
    }

    /// Check ranges: sizes ≥ 1, `grid_max > grid_min`, `grid_eps ∈ [0, 1]`.
    pub fn validate(&self) -> Result<()> {
        let bad = |field, value: String, expected| {
            Err(Error::InvalidConfig {
                field,
                value,
                expected,
            })
        };
        if self.d_input == 0 || self.d_output == 0 {
            return bad(
                "d_input/d_output",
                format!("{}/{}", self.d_input, self.d_output),
                ">= 1",
            );
        }
        if self.grid_size == 0 {
            return bad("grid_size", self.grid_size.to_string(), ">= 1");
        }
        if self.grid_max.partial_cmp(&self.grid_min) != Some(std::cmp::Ordering::Greater) {
            return bad("grid_max", self.grid_max.to_string(), "> grid_min");
        }
        if !(0.0..=1.0).contains(&self.grid_eps) {
            return bad("grid_eps", self.grid_eps.to_string(), "in [0, 1]");
        }
        Ok(())
    }

    /// Number of trainable parameters: `out·in·(G + k + 2)`.
    #[must_use]
    pub fn num_params(&self) -> usize {
        self.d_output * self.d_input * (self.grid_size + self.spline_order + 2)
    }

    /// Build the layer on `device`.
    pub fn init(&self, device: &Device) -> KanLinear {
        let knots = uniform_knots(
            self.grid_size,
            self.spline_order,
            self.grid_min,
            self.grid_max,
        );
        let n = knots.len();
        let mut g = Vec::with_capacity(self.d_input * n);
        for _ in 0..self.d_input {
            g.extend(knots.iter().map(|&v| v as f32));
        }
        let grid = Tensor::<2>::from_data(TensorData::new(g, [self.d_input, n]), device);
        // Kaiming-uniform with a = √5·scale: bound = scale-adjusted 1/√fan_in.
        let kaiming = |scale: f64| {
            let a2 = 5.0 * scale * scale;
            let gain = (2.0 / (1.0 + a2)).sqrt();
            gain * (3.0 / self.d_input as f64).sqrt()
        };
        let bb = kaiming(self.scale_base);
        let bs = kaiming(self.scale_spline);
        let shape2 = [self.d_output, self.d_input];
        let coeffs = self.grid_size + self.spline_order;
        let spline = self.noise_coefficients(&knots, device);
        KanLinear {
            grid: Param::from_tensor(grid).set_require_grad(false),
            base_weight: Param::from_tensor(Tensor::random(
                shape2,
                Distribution::Uniform(-bb, bb),
                device,
            )),
            spline_weight: Param::from_tensor(spline.reshape([
                self.d_output,
                self.d_input,
                coeffs,
            ])),
            spline_scaler: Param::from_tensor(Tensor::random(
                shape2,
                Distribution::Uniform(-bs, bs),
                device,
            )),
            grid_size: self.grid_size,
            spline_order: self.spline_order,
            grid_eps: self.grid_eps,
        }
    }
}

impl KanLinear {
    /// Input width.
    #[must_use]
    pub fn d_input(&self) -> usize {
        self.base_weight.dims()[1]
    }

    /// Output width.
    #[must_use]
    pub fn d_output(&self) -> usize {
        self.base_weight.dims()[0]
    }

    /// Build from efficient-kan tensors (row-major f32): `grid [in, G+2k+1]`,
    /// `base_weight [out, in]`, `spline_weight [out, in, G+k]`, `spline_scaler [out, in]`.
    pub fn from_weights(
        dims: [usize; 2],
        grid_size: usize,
        spline_order: usize,
        weights: [Vec<f32>; 4],
        device: &Device,
    ) -> Result<Self> {
        let [d_in, d_out] = dims;
        let c = grid_size + spline_order;
        let n = c + spline_order + 1;
        let [grid, base, spline, scaler] = weights;
        let check = |what, v: &Vec<f32>, shape: Vec<usize>| {
            if v.len() == shape.iter().product::<usize>() {
                Ok(())
            } else {
                Err(Error::Shape {
                    what,
                    expected: shape,
                    got: vec![v.len()],
                })
            }
        };
        check("grid", &grid, vec![d_in, n])?;
        check("base_weight", &base, vec![d_out, d_in])?;
        check("spline_weight", &spline, vec![d_out, d_in, c])?;
        check("spline_scaler", &scaler, vec![d_out, d_in])?;
        let t2 = |v: Vec<f32>, s: [usize; 2]| Tensor::<2>::from_data(TensorData::new(v, s), device);
        Ok(Self {
            grid: Param::from_tensor(t2(grid, [d_in, n])).set_require_grad(false),
            base_weight: Param::from_tensor(t2(base, [d_out, d_in])),
            spline_weight: Param::from_tensor(Tensor::<3>::from_data(
                TensorData::new(spline, [d_out, d_in, c]),
                device,
            )),
            spline_scaler: Param::from_tensor(t2(scaler, [d_out, d_in])),
            grid_size,
            spline_order,
            grid_eps: 0.02,
        })
    }

    /// B-spline bases: `[batch, in] → [batch, in, G + k]`. On burn-flex one operation with
    /// its own backward pass (`flex_ops::bspline`), else [`Self::b_splines_tensor_ops`].
    pub fn b_splines(&self, x: Tensor<2>) -> Tensor<3> {
        #[cfg(feature = "flex")]
        if let Some(b) = crate::flex_ops::bspline::bases(&x, &self.grid.val(), self.spline_order) {
            return b;
        }
        self.b_splines_tensor_ops(x)
    }

    /// [`Self::b_splines`] by the Cox–de Boor recursion in burn tensor operations (any
    /// backend; the reference the fused operation is tested against).
    pub fn b_splines_tensor_ops(&self, x: Tensor<2>) -> Tensor<3> {
        let [b, n_in] = x.dims();
        let grid = self.grid.val();
        let n = grid.dims()[1];
        // Knot-only terms stay [1, in, ·] and broadcast over the batch.
        let g = grid.unsqueeze_dim::<3>(0);
        let x = x.unsqueeze_dim::<3>(2); // [b, in, 1]
        let k0 = n - 1;
        let xe = x.clone().expand([b, n_in, k0]);
        let mut bases = xe
            .clone()
            .greater_equal(g.clone().narrow(2, 0, k0).expand([b, n_in, k0]))
            .bool_and(xe.lower(g.clone().narrow(2, 1, k0).expand([b, n_in, k0])))
            .float();
        for k in 1..=self.spline_order {
            let m = n - k - 1;
            let g_lo = g.clone().narrow(2, 0, m);
            let g_k1 = g.clone().narrow(2, k + 1, m);
            let inv_l = (g.clone().narrow(2, k, m) - g_lo.clone()).recip();
            let inv_r = (g_k1.clone() - g.clone().narrow(2, 1, m)).recip();
            let left = (x.clone() - g_lo) * inv_l * bases.clone().narrow(2, 0, m);
            let right = (g_k1 - x.clone()) * inv_r * bases.narrow(2, 1, m);
            bases = left + right;
        }
        bases
    }

    /// Effective spline weights `w_s · c`: `[out, in, G + k]`.
    pub fn scaled_spline_weight(&self) -> Tensor<3> {
        self.spline_weight.val() * self.spline_scaler.val().unsqueeze_dim::<3>(2)
    }

    /// Forward pass: `[batch, in] → [batch, out]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        let [b, n_in] = x.dims();
        let n_out = self.d_output();
        let base = silu(x.clone()).matmul(self.base_weight.val().transpose());
        let c = self.grid_size + self.spline_order;
        let bases = self.b_splines(x).reshape([b, n_in * c]);
        let w = self.scaled_spline_weight().reshape([n_out, n_in * c]);
        base + bases.matmul(w.transpose())
    }

    /// efficient-kan's regularisation `λ_act · Σ|φ|₁ + λ_ent · H(p)`; a scalar `[1]`.
    pub fn regularization_loss(&self, lambda_act: f64, lambda_ent: f64) -> Tensor<1> {
        let l1 = self.spline_weight.val().abs().mean_dim(2); // [out, in, 1]
        let total = l1.clone().sum();
        let p = l1 / total.clone().unsqueeze::<3>();
        let ent = (p.clone() * (p + 1e-12).log()).sum().neg();
        total * lambda_act + ent * lambda_ent
    }

    /// Grid update from a batch `x` of layer inputs `[batch, in]` (efficient-kan's
    /// `update_grid`, margin in input units, default 0.01): knots move to blended data
    /// quantiles, coefficients are refitted by least squares (f64, SVD) and the scaler is
    /// reset to 1 so that the spline function is kept on the data.
    pub fn update_grid(self, x: Tensor<2>, margin: f64) -> Result<Self> {
        let device = self.base_weight.device();
        let [batch, n_in] = x.dims();
        if n_in != self.d_input() {
            return Err(Error::Shape {
                what: "KanLinear::update_grid input",
                expected: vec![batch, self.d_input()],
                got: vec![batch, n_in],
            });
        }
        if batch < 2 {
            return Err(Error::Dataset(
                "grid update needs at least 2 samples".into(),
            ));
        }
        let n_out = self.d_output();
        let order = self.spline_order;
        let gsz = self.grid_size;
        let c = gsz + order;
        let n = gsz + 2 * order + 1;
        let xs = to_f64(x.into_data())?;
        let grid_old = to_f64(self.grid.val().into_data())?;
        let ssw = to_f64(self.scaled_spline_weight().into_data())?;
        let mut new_grid = vec![0.0f64; n_in * n];
        let mut new_coef = vec![0.0f64; n_out * n_in * c];
        for i in 0..n_in {
            let knots_old = &grid_old[i * n..(i + 1) * n];
            let col: Vec<f64> = (0..batch).map(|r| xs[r * n_in + i]).collect();
            // Target: current spline output of every edge (i → o) on the data.
            let mut y = nalgebra::DMatrix::<f64>::zeros(batch, n_out);
            for (r, &xv) in col.iter().enumerate() {
                let bv = bspline_basis(xv, knots_old, order);
                for o in 0..n_out {
                    let w = &ssw[(o * n_in + i) * c..(o * n_in + i + 1) * c];
                    y[(r, o)] = bv.iter().zip(w).map(|(a, b)| a * b).sum();
                }
            }
            let mut sorted = col.clone();
            sorted.sort_by(f64::total_cmp);
            let (lo, hi) = (sorted[0], sorted[batch - 1]);
            let step = (hi - lo + 2.0 * margin) / gsz as f64;
            let knots = &mut new_grid[i * n..(i + 1) * n];
            for j in 0..=gsz {
                // torch.linspace(0, batch-1, G+1, dtype=int64) truncates toward zero.
                let idx = ((j as f64) * (batch - 1) as f64 / gsz as f64) as usize;
                let adaptive = sorted[idx.min(batch - 1)];
                let uniform = j as f64 * step + lo - margin;
                knots[order + j] = self.grid_eps * uniform + (1.0 - self.grid_eps) * adaptive;
            }
            for j in 0..order {
                knots[order - 1 - j] = knots[order] - step * (j + 1) as f64;
                knots[order + gsz + 1 + j] = knots[order + gsz] + step * (j + 1) as f64;
            }
            let mut a = nalgebra::DMatrix::<f64>::zeros(batch, c);
            for (r, &xv) in col.iter().enumerate() {
                for (cc, v) in bspline_basis(xv, knots, order).into_iter().enumerate() {
                    a[(r, cc)] = v;
                }
            }
            let sol = a
                .svd(true, true)
                .solve(&y, 1e-12)
                .map_err(|_| Error::Numerical("KAN grid-update least squares"))?;
            for o in 0..n_out {
                for cc in 0..c {
                    new_coef[(o * n_in + i) * c + cc] = sol[(cc, o)];
                }
            }
        }
        let f32v = |v: Vec<f64>| v.into_iter().map(|a| a as f32).collect::<Vec<f32>>();
        let grid = Tensor::<2>::from_data(TensorData::new(f32v(new_grid), [n_in, n]), &device);
        let coef =
            Tensor::<3>::from_data(TensorData::new(f32v(new_coef), [n_out, n_in, c]), &device);
        let ones = Tensor::<2>::ones([n_out, n_in], &device);
        // `Param::initialized` alone gives a tensor without gradient tracking: set it again,
        // or the spline branch stops training after the first update.
        Ok(Self {
            grid: Param::initialized(self.grid.id, grid).set_require_grad(false),
            spline_weight: Param::initialized(self.spline_weight.id, coef).set_require_grad(true),
            spline_scaler: Param::initialized(self.spline_scaler.id, ones).set_require_grad(true),
            ..self
        })
    }
}

/// Configuration of a multi-layer [`Kan`] (`widths = [d_in, h₁, …, d_out]`).
#[derive(Config, Debug)]
pub struct KanConfig {
    /// Layer widths including input and output.
    pub widths: Vec<usize>,
    /// Grid intervals (default 5).
    #[config(default = 5)]
    pub grid_size: usize,
    /// Spline order (default 3).
    #[config(default = 3)]
    pub spline_order: usize,
}

/// A stack of [`KanLinear`] layers (no activation in between: the edges are the
/// nonlinearity).
#[derive(Module, Debug)]
pub struct Kan {
    /// The layers, input first.
    pub layers: Vec<KanLinear>,
}

impl KanConfig {
    fn layer(&self, i: usize) -> KanLinearConfig {
        KanLinearConfig::new(self.widths[i], self.widths[i + 1])
            .with_grid_size(self.grid_size)
            .with_spline_order(self.spline_order)
    }

    /// Trainable parameter count.
    #[must_use]
    pub fn num_params(&self) -> usize {
        (0..self.widths.len().saturating_sub(1))
            .map(|i| self.layer(i).num_params())
            .sum()
    }

    /// Build on `device`.
    pub fn init(&self, device: &Device) -> Kan {
        Kan {
            layers: (0..self.widths.len().saturating_sub(1))
                .map(|i| self.layer(i).init(device))
                .collect(),
        }
    }
}

impl Kan {
    /// `[batch, d_in] → [batch, d_out]`.
    pub fn forward(&self, mut x: Tensor<2>) -> Tensor<2> {
        for l in &self.layers {
            x = l.forward(x);
        }
        x
    }

    /// Sum of the layers' regularisation terms, `[1]`.
    pub fn regularization_loss(&self, lambda_act: f64, lambda_ent: f64) -> Option<Tensor<1>> {
        self.layers
            .iter()
            .map(|l| l.regularization_loss(lambda_act, lambda_ent))
            .reduce(|a, b| a + b)
    }

    /// Update every layer's grid in turn on the activations of `x` (`[batch, d_in]`).
    pub fn update_grid(self, mut x: Tensor<2>, margin: f64) -> Result<Self> {
        let mut layers = Vec::with_capacity(self.layers.len());
        for l in self.layers {
            let l = l.update_grid(x.clone(), margin)?;
            x = l.forward(x);
            layers.push(l);
        }
        Ok(Self { layers })
    }
}

/// Read a float tensor back as f64 values (row-major).
pub fn to_f64(data: TensorData) -> Result<Vec<f64>> {
    data.convert::<f32>()
        .try_into_vec::<f32>()
        .map(|v| v.into_iter().map(f64::from).collect())
        .map_err(|_| Error::Numerical("tensor readback"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn basis_partition_of_unity_inside_grid() {
        let knots = uniform_knots(5, 3, -1.0, 1.0);
        for i in 0..=200 {
            let x = -1.0 + 2.0 * f64::from(i) / 200.0 - 1e-9;
            let x = x.max(-1.0);
            let b = bspline_basis(x, &knots, 3);
            assert_eq!(b.len(), 8);
            let s: f64 = b.iter().sum();
            assert!((s - 1.0).abs() < 1e-12, "x={x} sum={s}");
            assert!(b.iter().all(|&v| v >= -1e-15));
        }
        // Outside the extended grid every basis vanishes.
        assert!(bspline_basis(3.0, &knots, 3).iter().all(|&v| v == 0.0));
    }

    #[test]
    fn basis_matches_closed_form_cubic() {
        // Uniform cubic B-spline at knot offsets: values 1/6, 2/3, 1/6 at a knot.
        let knots = uniform_knots(5, 3, -1.0, 1.0);
        let b = bspline_basis(0.2, &knots, 3); // 0.2 is knot index 3 + 3 = 6
        let nz: Vec<f64> = b.iter().copied().filter(|v| v.abs() > 1e-12).collect();
        assert_eq!(nz.len(), 3);
        for (v, e) in nz.iter().zip([1.0 / 6.0, 2.0 / 3.0, 1.0 / 6.0]) {
            assert!((v - e).abs() < 1e-12);
        }
    }

    #[test]
    fn tensor_basis_matches_cox_de_boor() {
        let device = Device::default();
        let layer = KanLinearConfig::new(2, 3).init(&device);
        let xs = [-0.95f32, -0.3, 0.0, 0.41, 0.99, 1.2];
        let x = Tensor::<2>::from_data(TensorData::new(xs.to_vec(), [3, 2]), &device);
        let b = to_f64(layer.b_splines(x).into_data()).unwrap();
        let knots = uniform_knots(5, 3, -1.0, 1.0);
        for (r, &xv) in xs.iter().enumerate() {
            let e = bspline_basis(f64::from(xv), &knots, 3);
            for c in 0..8 {
                assert!((b[r * 8 + c] - e[c]).abs() < 1e-5, "x={xv} c={c}");
            }
        }
    }

    /// Regression: after a grid update the spline weights must still receive gradients and
    /// change under an optimiser step.
    #[test]
    fn spline_weights_train_after_grid_update() {
        use burn::optim::{AdamConfig, GradientsParams};
        let device = Device::default().autodiff();
        device.seed(3);
        let kan = KanConfig::new(vec![3, 4, 2]).init(&device);
        let x = Tensor::<2>::random([64, 3], Distribution::Normal(0.0, 1.0), &device);
        let kan = kan.update_grid(x.clone(), 0.01).unwrap();
        for l in &kan.layers {
            assert!(l.spline_weight.val().is_require_grad());
            assert!(l.spline_scaler.val().is_require_grad());
            assert!(!l.grid.val().is_require_grad());
        }
        let before = to_f64(kan.layers[0].spline_weight.val().into_data()).unwrap();
        let mut optim = AdamConfig::new().init();
        let loss = kan.forward(x).powi_scalar(2).mean();
        let grads = GradientsParams::from_grads(loss.backward(), &kan);
        let kan = optim.step(1e-2, kan, grads);
        let after = to_f64(kan.layers[0].spline_weight.val().into_data()).unwrap();
        let moved = before.iter().zip(&after).filter(|(a, b)| a != b).count();
        assert!(
            moved > before.len() / 2,
            "{moved} of {} moved",
            before.len()
        );
    }

    /// efficient-kan's init: the spline of every edge passes through noise of amplitude
    /// `scale_noise/(2G)` at the grid points, so coefficients are of that order and not all
    /// equal.
    #[test]
    fn spline_init_fits_noise_at_grid_points() {
        let device = Device::default();
        let cfg = KanLinearConfig::new(3, 2);
        let l = cfg.init(&device);
        let c = to_f64(l.spline_weight.val().into_data()).unwrap();
        let amp = 0.5 * 0.1 / 5.0;
        let max = c.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(max > 0.2 * amp && max < 4.0 * amp, "{max}");
        let knots = uniform_knots(5, 3, -1.0, 1.0);
        // Each edge's spline values at the 6 grid points lie within the noise amplitude.
        for e in 0..6 {
            for j in 0..5 {
                let b = bspline_basis(knots[3 + j], &knots, 3);
                let v: f64 = b
                    .iter()
                    .zip(&c[e * 8..(e + 1) * 8])
                    .map(|(a, w)| a * w)
                    .sum();
                assert!(v.abs() <= amp * 1.0001, "edge {e} point {j}: {v}");
            }
        }
    }

    #[test]
    fn param_count_formula() {
        let cfg = KanLinearConfig::new(4, 3);
        let l = cfg.init(&Device::default());
        let grid = l.grid.val().dims().iter().product::<usize>();
        assert_eq!(l.num_params() - grid, cfg.num_params());
    }
}
