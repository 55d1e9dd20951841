//! Single-window inference on plain `f32` slices: a [`Predictor`] copied out of its tensors
//! into one flat evaluator, for the closed loop's one prediction per frame.
//!
//! Why by hand: at batch 1 a predictor is ~60-120 tiny tensor operations, and burn's cost per
//! operation (dispatch, shape checks, an allocation per result) is what a 200-260 µs window
//! spends its time on, not arithmetic (a BiLSTM window is ~0.4 M multiply-adds). No crate
//! evaluates a burn module graph without that overhead, so the eight architectures are
//! written out here once, over the same parameters, with every product in the
//! "axpy" form `y += x_i · W[i, :]` on burn's own row-major `[in, out]` layout, vectorised
//! with `pulp` (already in the tree through burn's matmul; safe run-time CPU dispatch, so a
//! baseline x86-64 binary still uses AVX2 + FMA). `exp`, `tanh`, `σ` and `erf` are branch-free
//! polynomials (Cephes, Abramowitz & Stegun; [`crate::kernels`]) so their loops vectorise too.
//!
//! What each part computes (`W` window steps, `d` inputs, row vectors):
//! - LSTM / BiLSTM: per direction and step `z = [x_t | h] · [W_ih; W_hh] + b_ih + b_hh`, gates
//!   `[i, f, o, g]`, `c = σ(f) ⊙ c + σ(i) ⊙ tanh(g)`, `h = σ(o) ⊙ tanh(c)`; the reverse
//!   direction reads `x_{W−1−t}`; the feature is the final `h` (forward, then reverse);
//! - TCN: causal dilated `Conv1d` (left padding `(k−1)·δ`, `y_t = b + Σ_j x_{t+jδ−(k−1)δ} W_j`),
//!   ReLU, residual (1×1 skip when widths differ), ReLU; only the time steps the last output
//!   depends on are computed;
//! - Transformer: `x W_e + b_e + PE_t`, then per pre-norm layer
//!   `x ← x + MHA(LN_2(x))`, `x ← x + W_2 GELU(W_1 LN_1(x))` (burn names the attention's norm
//!   `norm_2`), attention `softmax(q kᵀ / √d_k) v` per head; the last layer is evaluated for
//!   the last token only, which is all the feature needs;
//! - heads: `LN → Linear → GELU(erf) → Linear`, or `LN → KAN` with
//!   `y_o = Σ_i w_b[o,i] SiLU(x_i) + Σ_{i,c} (w_s c)[o,i,c] B_c(x_i)` (Cox–de Boor on each input's
//!   knots, [`crate::kan`]); an optional linear skip of the flattened window is added.
//!
//! Equal to [`Predictor::forward`] at batch 1 to float rounding (tests: all eight models,
//! with and without skip, ≤ 2e-5). Modules this evaluator does not know (a non-fusable LSTM,
//! quiet softmax, another feed-forward activation, masks) are refused by [`HostPredictor::new`]
//! with an error, and the caller keeps the tensor path. LayerNorm's ε is burn's default 1e-5
//! (the field is private in burn 0.22; every model here is built with the default).

use burn::nn::activation::Activation;
use burn::nn::conv::Conv1d;
use burn::nn::transformer::TransformerEncoderLayer;
use burn::nn::{LayerNorm, Linear, Lstm, PaddingConfig1d};
use burn::tensor::Tensor;

use crate::error::{Error, Result};
use crate::fused;
use crate::kan::KanLinear;
use crate::kernels::{axpy, exp, gelu, gemv, gemv_acc, sigmoid, tanh};
use crate::models::{Encoder, Head, Predictor};

const LN_EPS: f32 = 1e-5;

fn values<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .map_err(|_| Error::Numerical("tensor readback"))
}

fn unsupported(what: &'static str) -> Error {
    Error::InvalidConfig {
        field: "host inference",
        value: what.to_owned(),
        expected: "the modules ModelConfig::init builds",
    }
}

/// A dense layer, weights `[in, out]` row-major as burn stores them.
#[derive(Clone, Debug)]
struct Dense {
    w: Vec<f32>,
    b: Vec<f32>,
    d_out: usize,
}

impl Dense {
    fn new(l: &Linear) -> Result<Self> {
        let [_, d_out] = l.weight.dims();
        let b = match &l.bias {
            Some(b) => values(b.val())?,
            None => vec![0.0; d_out],
        };
        Ok(Self {
            w: values(l.weight.val())?,
            b,
            d_out,
        })
    }

    /// `y = x W + b`.
    fn apply(&self, x: &[f32], y: &mut [f32]) {
        gemv(y, &self.b, x, &self.w);
    }

    fn call(&self, x: &[f32]) -> Vec<f32> {
        let mut y = vec![0.0; self.d_out];
        self.apply(x, &mut y);
        y
    }
}

/// LayerNorm over the last axis (biased variance, ε = 1e-5).
#[derive(Clone, Debug)]
struct Norm {
    g: Vec<f32>,
    b: Vec<f32>,
}

impl Norm {
    fn new(n: &LayerNorm) -> Result<Self> {
        let g = values(n.gamma.val())?;
        let b = match &n.beta {
            Some(b) => values(b.val())?,
            None => vec![0.0; g.len()],
        };
        Ok(Self { g, b })
    }

    fn apply(&self, x: &[f32], y: &mut [f32]) {
        let n = x.len() as f32;
        let mean = x.iter().sum::<f32>() / n;
        let var = x.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / n;
        let r = 1.0 / (var + LN_EPS).sqrt();
        for (y, (v, (g, b))) in y.iter_mut().zip(x.iter().zip(self.g.iter().zip(&self.b))) {
            *y = (v - mean) * r * g + b;
        }
    }

    fn call(&self, x: &[f32]) -> Vec<f32> {
        let mut y = vec![0.0; x.len()];
        self.apply(x, &mut y);
        y
    }
}

/// One LSTM direction, gates stacked `[i, f, o, g]` along the output axis.
#[derive(Clone, Debug)]
struct Direction {
    /// `[W_ih; W_hh]`, `[d + H, 4H]`.
    w: Vec<f32>,
    /// `[4H]`, input plus hidden bias.
    b: Vec<f32>,
    reverse: bool,
}

impl Direction {
    fn new(l: &Lstm, reverse: bool) -> Result<Self> {
        if !fused::fusable(l) {
            return Err(unsupported(
                "an LSTM with a coupled forget gate, clip or other activations",
            ));
        }
        let h = l.d_hidden;
        let gates = fused::gates(l);
        let d = gates[0].input_transform.weight.dims()[0];
        let (mut w, mut b) = (vec![0.0; (d + h) * 4 * h], vec![0.0; 4 * h]);
        for (k, g) in gates.iter().enumerate() {
            let wi = values(g.input_transform.weight.val())?;
            let wh = values(g.hidden_transform.weight.val())?;
            for (r, row) in wi.chunks_exact(h).chain(wh.chunks_exact(h)).enumerate() {
                w[r * 4 * h + k * h..][..h].copy_from_slice(row);
            }
            for bias in [&g.input_transform.bias, &g.hidden_transform.bias]
                .into_iter()
                .flatten()
            {
                axpy(&mut b[k * h..][..h], 1.0, &values(bias.val())?);
            }
        }
        Ok(Self { w, b, reverse })
    }

    /// Final hidden state over `x` `[W, d]`.
    fn final_hidden(&self, x: &[f32], d: usize) -> Vec<f32> {
        let h4 = self.b.len();
        let h = h4 / 4;
        let steps = x.len() / d;
        // u = [x_t | h]
        let (mut u, mut cs, mut z) = (vec![0.0; d + h], vec![0.0; h], vec![0.0; h4]);
        for t in 0..steps {
            let t = if self.reverse { steps - 1 - t } else { t };
            u[..d].copy_from_slice(&x[t * d..][..d]);
            gemv(&mut z, &self.b, &u, &self.w);
            let (zi, rest) = z.split_at(h);
            let (zf, rest) = rest.split_at(h);
            let (zo, zg) = rest.split_at(h);
            for ((((c, hs), i), (f, o)), g) in cs
                .iter_mut()
                .zip(&mut u[d..])
                .zip(zi)
                .zip(zf.iter().zip(zo))
                .zip(zg)
            {
                *c = sigmoid(*f) * *c + sigmoid(*i) * tanh(*g);
                *hs = sigmoid(*o) * tanh(*c);
            }
        }
        u.split_off(d)
    }
}

/// A causal dilated convolution, weights `[c_in·k, c_out]` (row `c·k + j`).
#[derive(Clone, Debug)]
struct Causal {
    w: Vec<f32>,
    b: Vec<f32>,
    c_in: usize,
    c_out: usize,
    k: usize,
    dilation: usize,
    pad: usize,
}

impl Causal {
    fn new(c: &Conv1d) -> Result<Self> {
        let [c_out, c_in, k] = c.weight.dims();
        let pad = match &c.padding {
            PaddingConfig1d::Explicit(l, 0) => *l,
            PaddingConfig1d::Valid if k == 1 => 0,
            _ => return Err(unsupported("a convolution other than left-padded causal")),
        };
        if c.stride != 1 || c.groups != 1 || pad != (k - 1) * c.dilation {
            return Err(unsupported("a strided, grouped or non-causal convolution"));
        }
        let w0 = values(c.weight.val())?;
        let mut w = vec![0.0; c_in * k * c_out];
        for o in 0..c_out {
            for i in 0..c_in {
                for j in 0..k {
                    w[(i * k + j) * c_out + o] = w0[(o * c_in + i) * k + j];
                }
            }
        }
        let b = match &c.bias {
            Some(b) => values(b.val())?,
            None => vec![0.0; c_out],
        };
        Ok(Self {
            w,
            b,
            c_in,
            c_out,
            k,
            dilation: c.dilation,
            pad,
        })
    }

    /// Input steps output step `t` reads.
    fn taps(&self, t: usize) -> impl Iterator<Item = (usize, usize)> + '_ {
        (0..self.k).filter_map(move |j| {
            (t + j * self.dilation)
                .checked_sub(self.pad)
                .map(|s| (j, s))
        })
    }

    /// `x` `[T, c_in]` time-major → `[T, c_out]`, computed where `need` is set (zero elsewhere).
    fn apply(&self, x: &[f32], need: &[bool]) -> Vec<f32> {
        let mut y = vec![0.0; need.len() * self.c_out];
        for (t, _) in need.iter().enumerate().filter(|(_, n)| **n) {
            let yt = &mut y[t * self.c_out..][..self.c_out];
            yt.copy_from_slice(&self.b);
            for (j, s) in self.taps(t) {
                for (i, xi) in x[s * self.c_in..][..self.c_in].iter().enumerate() {
                    axpy(
                        yt,
                        *xi,
                        &self.w[(i * self.k + j) * self.c_out..][..self.c_out],
                    );
                }
            }
        }
        y
    }

    /// Which input steps the outputs in `need` read.
    fn needs(&self, need: &[bool]) -> Vec<bool> {
        let mut n = vec![false; need.len()];
        for (t, _) in need.iter().enumerate().filter(|(_, n)| **n) {
            for (_, s) in self.taps(t) {
                n[s] = true;
            }
        }
        n
    }
}

#[derive(Clone, Debug)]
struct Block {
    conv1: Causal,
    conv2: Causal,
    skip: Option<Causal>,
}

/// One pre-norm encoder layer.
#[derive(Clone, Debug)]
struct Layer {
    norm_att: Norm,
    q: Dense,
    k: Dense,
    v: Dense,
    o: Dense,
    norm_ff: Norm,
    ff1: Dense,
    ff2: Dense,
    heads: usize,
}

impl Layer {
    fn new(l: &TransformerEncoderLayer) -> Result<Self> {
        if !l.norm_first || l.mha.quiet_softmax || !matches!(l.pwff.activation, Activation::Gelu(_))
        {
            return Err(unsupported(
                "a post-norm, quiet-softmax or non-GELU encoder layer",
            ));
        }
        Ok(Self {
            norm_att: Norm::new(&l.norm_2)?,
            q: Dense::new(&l.mha.query)?,
            k: Dense::new(&l.mha.key)?,
            v: Dense::new(&l.mha.value)?,
            o: Dense::new(&l.mha.output)?,
            norm_ff: Norm::new(&l.norm_1)?,
            ff1: Dense::new(&l.pwff.linear_inner)?,
            ff2: Dense::new(&l.pwff.linear_outer)?,
            heads: l.mha.n_heads,
        })
    }

    /// `x` `[T·D]` (token-major) → the outputs of the tokens `from..T`, `[(T − from)·D]`.
    fn apply(&self, x: &[f32], from: usize) -> Vec<f32> {
        let dm = self.q.d_out;
        let t_len = x.len() / dm;
        let (mut y, mut k, mut v) = (vec![0.0; x.len()], vec![0.0; x.len()], vec![0.0; x.len()]);
        for t in 0..t_len {
            let r = t * dm..(t + 1) * dm;
            self.norm_att.apply(&x[r.clone()], &mut y[r.clone()]);
            self.k.apply(&y[r.clone()], &mut k[r.clone()]);
            self.v.apply(&y[r.clone()], &mut v[r]);
        }
        let dk = dm / self.heads;
        let scale = (dk as f32).sqrt();
        let mut scores = vec![0.0f32; t_len];
        let (mut q, mut ctx, mut n) = (vec![0.0; dm], vec![0.0; dm], vec![0.0; dm]);
        let mut f = vec![0.0; self.ff1.d_out];
        let mut out = x[from * dm..].to_vec();
        for (t, a) in (from..t_len).zip(out.chunks_exact_mut(dm)) {
            self.q.apply(&y[t * dm..][..dm], &mut q);
            ctx.fill(0.0);
            for h in 0..self.heads {
                let r = h * dk..(h + 1) * dk;
                for (s, kr) in scores.iter_mut().zip(k.chunks_exact(dm)) {
                    *s = q[r.clone()]
                        .iter()
                        .zip(&kr[r.clone()])
                        .map(|(a, b)| a * b)
                        .sum::<f32>()
                        / scale;
                }
                let m = scores.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                let mut sum = 0.0;
                for s in &mut scores {
                    *s = exp(*s - m);
                    sum += *s;
                }
                for (s, vr) in scores.iter().zip(v.chunks_exact(dm)) {
                    axpy(&mut ctx[r.clone()], s / sum, &vr[r.clone()]);
                }
            }
            // a = x + ctx·W_o + b_o, then a += W_2 GELU(W_1 LN(a))
            axpy(a, 1.0, &self.o.b);
            gemv_acc(a, &ctx, &self.o.w);
            self.norm_ff.apply(a, &mut n);
            self.ff1.apply(&n, &mut f);
            for v in &mut f {
                *v = gelu(*v);
            }
            axpy(a, 1.0, &self.ff2.b);
            gemv_acc(a, &f, &self.ff2.w);
        }
        out
    }
}

#[derive(Clone, Debug)]
enum Enc {
    Lstm(Vec<Direction>),
    Tcn(Vec<Block>),
    Transformer {
        embed: Dense,
        pos: Vec<f32>,
        layers: Vec<Layer>,
    },
}

/// One KAN layer: SiLU weights `[in, out]`, scaled spline weights `[in·(G+k), out]`, knots.
#[derive(Clone, Debug)]
struct KanLayer {
    base: Vec<f32>,
    spline: Vec<f32>,
    grid: Vec<f32>,
    n_knots: usize,
    order: usize,
    d_out: usize,
}

impl KanLayer {
    fn new(l: &KanLinear) -> Result<Self> {
        let (d_in, d_out) = (l.d_input(), l.d_output());
        let c = l.grid_size + l.spline_order;
        let base = values(l.base_weight.val().transpose())?;
        let spline = values(
            l.scaled_spline_weight()
                .reshape([d_out, d_in * c])
                .transpose(),
        )?;
        let grid = values(l.grid.val())?;
        Ok(Self {
            base,
            spline,
            n_knots: grid.len() / d_in,
            grid,
            order: l.spline_order,
            d_out,
        })
    }

    fn call(&self, x: &[f32]) -> Vec<f32> {
        let c = self.n_knots - 1 - self.order;
        let mut b = vec![0.0f32; self.n_knots - 1];
        let mut bases = vec![0.0f32; x.len() * c];
        for (i, &xi) in x.iter().enumerate() {
            let g = &self.grid[i * self.n_knots..][..self.n_knots];
            for (j, bj) in b.iter_mut().enumerate() {
                *bj = f32::from(u8::from(xi >= g[j] && xi < g[j + 1]));
            }
            for k in 1..=self.order {
                for j in 0..self.n_knots - k - 1 {
                    let inv_l = 1.0 / (g[j + k] - g[j]);
                    let inv_r = 1.0 / (g[j + k + 1] - g[j + 1]);
                    b[j] = (xi - g[j]) * inv_l * b[j] + (g[j + k + 1] - xi) * inv_r * b[j + 1];
                }
            }
            bases[i * c..][..c].copy_from_slice(&b[..c]);
        }
        let silu: Vec<f32> = x.iter().map(|&v| v * sigmoid(v)).collect();
        let mut y = vec![0.0; self.d_out];
        gemv_acc(&mut y, &silu, &self.base);
        gemv_acc(&mut y, &bases, &self.spline);
        y
    }
}

#[derive(Clone, Debug)]
enum Hd {
    Mlp(Norm, Dense, Dense),
    Kan(Norm, Vec<KanLayer>),
}

/// A [`Predictor`]'s parameters as flat `f32` arrays, evaluated one window at a time
/// (module doc).
#[derive(Clone, Debug)]
pub struct HostPredictor {
    enc: Enc,
    head: Hd,
    skip: Option<Dense>,
    d_input: usize,
    window: usize,
}

impl HostPredictor {
    /// Copy `model` (its window is `window` steps of `d_input` features); an error names
    /// a module this evaluator does not implement.
    pub fn new(model: &Predictor, window: usize, d_input: usize) -> Result<Self> {
        let enc = match &model.encoder {
            Encoder::Lstm(l) => Enc::Lstm(vec![Direction::new(l, l.reverse)?]),
            Encoder::BiLstm(l) => Enc::Lstm(vec![
                Direction::new(&l.forward, false)?,
                Direction::new(&l.reverse, true)?,
            ]),
            Encoder::Tcn(t) => Enc::Tcn(
                t.blocks
                    .iter()
                    .map(|b| {
                        Ok(Block {
                            conv1: Causal::new(&b.conv1)?,
                            conv2: Causal::new(&b.conv2)?,
                            skip: b.skip.as_ref().map(Causal::new).transpose()?,
                        })
                    })
                    .collect::<Result<_>>()?,
            ),
            Encoder::Transformer(t) => {
                let [_, max, dm] = t.pos.sinusoids.dims();
                if max < window {
                    return Err(unsupported("a positional encoding shorter than the window"));
                }
                Enc::Transformer {
                    embed: Dense::new(&t.embed)?,
                    pos: values(
                        t.pos
                            .sinusoids
                            .clone()
                            .narrow(1, 0, window)
                            .reshape([window * dm]),
                    )?,
                    layers: t
                        .encoder
                        .layers
                        .iter()
                        .map(Layer::new)
                        .collect::<Result<_>>()?,
                }
            }
        };
        let head = match &model.head {
            Head::Mlp(m) => Hd::Mlp(Norm::new(&m.norm)?, Dense::new(&m.l1)?, Dense::new(&m.l2)?),
            Head::Kan(k) => Hd::Kan(
                Norm::new(&k.norm)?,
                k.kan
                    .layers
                    .iter()
                    .map(KanLayer::new)
                    .collect::<Result<_>>()?,
            ),
        };
        Ok(Self {
            enc,
            head,
            skip: model.skip.as_ref().map(Dense::new).transpose()?,
            d_input,
            window,
        })
    }

    /// Encoder feature of one window `x` `[W·d]` (row-major, oldest step first).
    fn feature(&self, x: &[f32]) -> Vec<f32> {
        let (w, d) = (self.window, self.d_input);
        match &self.enc {
            Enc::Lstm(dirs) => dirs.iter().flat_map(|dir| dir.final_hidden(x, d)).collect(),
            Enc::Tcn(blocks) => {
                // which steps each block's output is needed at, last block first
                let mut need = vec![vec![false; w]; blocks.len() + 1];
                need[blocks.len()][w - 1] = true;
                for (l, b) in blocks.iter().enumerate().rev() {
                    let mut n = b.conv1.needs(&b.conv2.needs(&need[l + 1]));
                    for (n, o) in n.iter_mut().zip(&need[l + 1]) {
                        *n |= *o;
                    }
                    need[l] = n;
                }
                let mut y = x.to_vec();
                for (l, b) in blocks.iter().enumerate() {
                    let out = &need[l + 1];
                    let h = b.conv1.apply(&y, &b.conv2.needs(out));
                    let h: Vec<f32> = h.into_iter().map(|v| v.max(0.0)).collect();
                    let mut z = b.conv2.apply(&h, out);
                    let res = match &b.skip {
                        Some(s) => s.apply(&y, out),
                        None => y,
                    };
                    for (z, r) in z.iter_mut().zip(&res) {
                        *z = (z.max(0.0) + r).max(0.0);
                    }
                    y = z;
                }
                let c = y.len() / w;
                y[(w - 1) * c..].to_vec()
            }
            Enc::Transformer { embed, pos, layers } => {
                let dm = embed.d_out;
                let mut rows = pos.clone();
                for (t, e) in rows.chunks_exact_mut(dm).enumerate() {
                    axpy(e, 1.0, &embed.b);
                    gemv_acc(e, &x[t * d..][..d], &embed.w);
                }
                for (l, layer) in layers.iter().enumerate() {
                    let from = if l + 1 == layers.len() { w - 1 } else { 0 };
                    rows = layer.apply(&rows, from);
                }
                rows
            }
        }
    }

    /// The network's output for one window `x` `[W·d]`: `[3H]` standardised targets, as
    /// [`Predictor::forward`] returns them at batch 1.
    pub fn forward(&self, x: &[f32]) -> Result<Vec<f32>> {
        if x.len() != self.window * self.d_input {
            return Err(Error::Shape {
                what: "window",
                expected: vec![self.window, self.d_input],
                got: vec![x.len()],
            });
        }
        let f = self.feature(x);
        let mut y = match &self.head {
            Hd::Mlp(n, l1, l2) => {
                let h: Vec<f32> = l1.call(&n.call(&f)).into_iter().map(gelu).collect();
                l2.call(&h)
            }
            Hd::Kan(n, layers) => layers.iter().fold(n.call(&f), |z, l| l.call(&z)),
        };
        if let Some(s) = &self.skip {
            axpy(&mut y, 1.0, &s.call(x));
        }
        Ok(y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::models::ModelConfig;
    use burn::tensor::{Device, Distribution, TensorData};

    #[test]
    fn equals_the_tensor_path_for_all_eight_models() {
        let dev = Device::default();
        for cfg in ModelConfig::all() {
            for skip in [false, true] {
                let cfg = cfg.clone().with_hidden(16).with_linear_skip(skip);
                let m = cfg.init(&dev).unwrap();
                let host = HostPredictor::new(&m, cfg.window, cfg.d_input).unwrap();
                for seed in 0..3u64 {
                    dev.seed(seed);
                    let x = Tensor::<3>::random(
                        [1, cfg.window, cfg.d_input],
                        Distribution::Normal(0.0, 1.5),
                        &dev,
                    );
                    let xs = values(x.clone().reshape([cfg.window * cfg.d_input])).unwrap();
                    let want = values(m.forward(x).reshape([3 * cfg.horizon])).unwrap();
                    let got = host.forward(&xs).unwrap();
                    let err = want
                        .iter()
                        .zip(&got)
                        .map(|(a, b)| (a - b).abs() / a.abs().max(1.0))
                        .fold(0.0f32, f32::max);
                    assert!(err < 2e-5, "{} skip {skip}: {err}", cfg.name());
                }
            }
        }
    }

    #[test]
    fn a_kan_after_a_grid_update_still_matches() {
        let dev = Device::default();
        let cfg = ModelConfig::from_name("bilstm-kan").unwrap().with_hidden(8);
        let m = cfg.init(&dev).unwrap();
        let xb = Tensor::<3>::random([64, 10, 6], Distribution::Normal(0.0, 1.0), &dev);
        let m = m.update_grid(xb, 0.01).unwrap();
        let host = HostPredictor::new(&m, 10, 6).unwrap();
        let xs: Vec<f32> = (0..60)
            .map(|i| ((i * 37 % 11) as f32 - 5.0) / 3.0)
            .collect();
        let x = Tensor::<3>::from_data(TensorData::new(xs.clone(), [1, 10, 6]), &dev);
        let want = values(m.forward(x).reshape([30])).unwrap();
        let got = host.forward(&xs).unwrap();
        for (a, b) in want.iter().zip(&got) {
            assert!((a - b).abs() < 2e-5, "{a} {b}");
        }
        assert!(host.forward(&xs[..59]).is_err());
    }
}
