//! The inference trunk: the ResNet backbone and DETR's 1×1 input projection, with every frozen
//! batch-norm folded into the convolution before it, run on channels-last (NHWC) feature maps.
//!
//! Folding (exact in real arithmetic): a convolution `W ∗ x` followed by frozen batch-norm
//! `(y − μ)·γ/√(σ² + ε) + β` is the convolution `(s·W) ∗ x + (β − μ·s)` with
//! `s = γ/√(σ² + ε)` per output channel. Each layer is then one im2col + matrix product
//! `[M, K] × [K, N]` (`M = B·H'·W'` output pixels, `K = k·k·C_in`, `N = C_out`) and one fused
//! epilogue pass (bias, the block's residual, ReLU); a 1×1 stride-1 layer multiplies the map
//! itself. The packed weights `W[(ky·k + kx)·C_in + c, o]` are built once, at load: a second
//! copy of the backbone's weights (6.3 MB for `models/small-detr`, 94 MB for DETR-R50).
//!
//! Why by hand: burn-flex runs every 2-D convolution as a 3-D one that repacks its weights and
//! converts its input to channels-last on one thread at every call, and runs batch-norm, the
//! residual sum and ReLU as separate element-wise passes; on DETR-R50 on two threads those
//! serial parts kept its speed-up over one thread at 1.4×. Here the maps stay channels-last
//! from the stem to the projection, im2col and the epilogue run on rayon, and the matrix
//! product is burn's (gemm). Inference only: training keeps burn's convolutions and autodiff.
//!
//! Conventions as [`super::backbone`]: square kernels, symmetric explicit padding, no dilation,
//! one group (any other layer makes [`FusedTrunk::new`] return `None` and the caller keeps the
//! module path); max-pool pads with −∞ as PyTorch does. Output: tokens `[B, h·w, d_model]` in
//! row-major order of the grid, as `encode` flattens the projection's `[B, d, h, w]`.

use burn::nn::PaddingConfig2d;
use burn::nn::conv::Conv2d;
use burn::tensor::{Device, Tensor, TensorData};
use rayon::prelude::*;

use super::backbone::{ConvBn, FrozenBatchNorm, ResNet};
use crate::error::Result;

/// A feature map in channels-last order: `data[((b·H + y)·W + x)·C + c]`.
#[derive(Debug, Clone)]
struct Nhwc {
    data: Vec<f32>,
    batch: usize,
    height: usize,
    width: usize,
    channels: usize,
}

/// One convolution with its batch-norm folded in (see the module doc).
#[derive(Debug, Clone)]
struct FusedConv {
    kernel: usize,
    stride: usize,
    pad: usize,
    cin: usize,
    cout: usize,
    /// `[K, N]`, `K = kernel²·cin`, rows in `(ky, kx, c)` order.
    weight: Tensor<2>,
    /// `[N]`.
    bias: Vec<f32>,
}

impl FusedConv {
    /// Fold `bn` (or nothing) into `conv`; `None` for a layout this trunk does not run.
    fn new(conv: &Conv2d, bn: Option<&FrozenBatchNorm>, device: &Device) -> Option<Self> {
        let [cout, cin, kh, kw] = conv.weight.dims();
        let [sy, sx] = conv.stride;
        let pad = match conv.padding {
            PaddingConfig2d::Explicit(t, l, b, r) if t == l && t == b && t == r => t,
            PaddingConfig2d::Valid => 0,
            _ => return None,
        };
        if kh != kw || sy != sx || conv.dilation != [1, 1] || conv.groups != 1 {
            return None;
        }
        fn host<const D: usize>(t: Tensor<D>) -> Option<Vec<f32>> {
            crate::host_f32(t, "folded weights").ok()
        }
        let w = host(conv.weight.val())?;
        let conv_bias = match &conv.bias {
            Some(b) => host(b.val())?,
            None => vec![0.0; cout],
        };
        let (scale, shift) = match bn {
            Some(bn) => {
                let (s, t) = bn.scale_shift();
                (host(s)?, host(t)?)
            }
            None => (vec![1.0; cout], vec![0.0; cout]),
        };
        let k = kh;
        let rows = k * k * cin;
        let mut packed = vec![0.0f32; rows * cout];
        for o in 0..cout {
            for c in 0..cin {
                for ky in 0..k {
                    for kx in 0..k {
                        let src = ((o * cin + c) * k + ky) * k + kx;
                        let row = (ky * k + kx) * cin + c;
                        packed[row * cout + o] = w[src] * scale[o];
                    }
                }
            }
        }
        let bias = (0..cout)
            .map(|o| conv_bias[o] * scale[o] + shift[o])
            .collect();
        Some(Self {
            kernel: k,
            stride: sy,
            pad,
            cin,
            cout,
            weight: Tensor::from_data(TensorData::new(packed, [rows, cout]), device),
            bias,
        })
    }

    fn from_conv_bn(cb: &ConvBn, device: &Device) -> Option<Self> {
        Self::new(&cb.conv, Some(&cb.bn), device)
    }

    /// The output size along a side of `n`; `None` when the padded side is shorter than the
    /// kernel.
    fn out_size(&self, n: usize) -> Option<usize> {
        Some((n + 2 * self.pad).checked_sub(self.kernel)? / self.stride + 1)
    }

    /// The im2col matrix `[B·H'·W', k²·C]` of `x` (zeros where the window leaves the map).
    fn im2col(&self, x: &Nhwc, oh: usize, ow: usize) -> Vec<f32> {
        let (k, s, p, c) = (self.kernel, self.stride, self.pad, self.cin);
        let row_len = k * k * c;
        let mut col = vec![0.0f32; x.batch * oh * ow * row_len];
        col.par_chunks_mut(ow * row_len)
            .enumerate()
            .for_each(|(by, out)| {
                let (b, oy) = (by / oh, by % oh);
                for ox in 0..ow {
                    let dst = &mut out[ox * row_len..(ox + 1) * row_len];
                    for ky in 0..k {
                        let Some(iy) = (oy * s + ky).checked_sub(p).filter(|&v| v < x.height)
                        else {
                            continue;
                        };
                        for kx in 0..k {
                            let Some(ix) = (ox * s + kx).checked_sub(p).filter(|&v| v < x.width)
                            else {
                                continue;
                            };
                            let src = ((b * x.height + iy) * x.width + ix) * c;
                            let d = (ky * k + kx) * c;
                            dst[d..d + c].copy_from_slice(&x.data[src..src + c]);
                        }
                    }
                }
            });
        col
    }

    /// `relu?(conv(x) + bias + residual?)`. A 1×1 stride-1 layer lends `x`'s buffer to the
    /// matrix product and takes it back unchanged (no copy).
    fn forward(
        &self,
        x: &mut Nhwc,
        residual: Option<&Nhwc>,
        relu: bool,
        device: &Device,
    ) -> Result<Nhwc> {
        let (Some(oh), Some(ow)) = (self.out_size(x.height), self.out_size(x.width)) else {
            return Err(crate::error::Error::Invalid {
                what: "feature map".into(),
                value: format!("{}×{}", x.height, x.width),
                expected: format!(
                    "at least {0}×{0} after padding {1} for a {0}×{0} convolution",
                    self.kernel, self.pad
                ),
            });
        };
        let m = x.batch * oh * ow;
        let k = self.kernel * self.kernel * self.cin;
        let product = if self.kernel == 1 && self.stride == 1 && self.pad == 0 {
            let data = std::mem::take(&mut x.data);
            let lhs: Tensor<2> = Tensor::from_data(TensorData::new(data, [m, k]), device);
            let product = lhs.clone().matmul(self.weight.clone());
            x.data = crate::host_f32(lhs, "fused convolution input")?;
            product
        } else {
            let lhs = self.im2col(x, oh, ow);
            Tensor::<2>::from_data(TensorData::new(lhs, [m, k]), device).matmul(self.weight.clone())
        };
        let mut out = crate::host_f32(product, "fused convolution")?;
        let n = self.cout;
        let epilogue = |row: &mut [f32], res: Option<&[f32]>| {
            for (o, v) in row.iter_mut().enumerate() {
                let mut y = *v + self.bias[o];
                if let Some(r) = res {
                    y += r[o];
                }
                *v = if relu { y.max(0.0) } else { y };
            }
        };
        match residual {
            Some(r) => out
                .par_chunks_mut(n)
                .zip(r.data.par_chunks(n))
                .for_each(|(row, res)| epilogue(row, Some(res))),
            None => out.par_chunks_mut(n).for_each(|row| epilogue(row, None)),
        }
        Ok(Nhwc {
            data: out,
            batch: x.batch,
            height: oh,
            width: ow,
            channels: n,
        })
    }
}

/// 3×3 max-pool, stride 2, padding 1 (−∞), on a channels-last map.
fn max_pool_3x3_s2(x: &Nhwc) -> Nhwc {
    let (oh, ow, c) = ((x.height - 1) / 2 + 1, (x.width - 1) / 2 + 1, x.channels);
    let mut out = vec![f32::NEG_INFINITY; x.batch * oh * ow * c];
    out.par_chunks_mut(ow * c)
        .enumerate()
        .for_each(|(by, row)| {
            let (b, oy) = (by / oh, by % oh);
            for ox in 0..ow {
                let dst = &mut row[ox * c..(ox + 1) * c];
                for iy in (2 * oy).saturating_sub(1)..(2 * oy + 2).min(x.height) {
                    for ix in (2 * ox).saturating_sub(1)..(2 * ox + 2).min(x.width) {
                        let src = &x.data[((b * x.height + iy) * x.width + ix) * c..][..c];
                        for (d, &s) in dst.iter_mut().zip(src) {
                            *d = d.max(s);
                        }
                    }
                }
            }
        });
    Nhwc {
        data: out,
        batch: x.batch,
        height: oh,
        width: ow,
        channels: c,
    }
}

/// One residual block, folded.
#[derive(Debug, Clone)]
struct FusedBlock {
    layers: Vec<FusedConv>,
    shortcut: Option<FusedConv>,
}

impl FusedBlock {
    /// `relu(layers(x) + shortcut(x))`, ReLU between the layers.
    fn forward(&self, mut x: Nhwc, device: &Device) -> Result<Nhwc> {
        let shortcut = match &self.shortcut {
            Some(s) => Some(s.forward(&mut x, None, false, device)?),
            None => None,
        };
        let Some((first, rest)) = self.layers.split_first() else {
            return Ok(x);
        };
        let mut h = first.forward(&mut x, None, true, device)?;
        let residual = shortcut.as_ref().unwrap_or(&x);
        let n = rest.len();
        for (i, l) in rest.iter().enumerate() {
            let last = i + 1 == n;
            h = l.forward(&mut h, last.then_some(residual), true, device)?;
        }
        Ok(h)
    }
}

/// The backbone and input projection, folded and channels-last (see the module doc).
#[derive(Debug, Clone)]
pub struct FusedTrunk {
    stem: FusedConv,
    blocks: Vec<FusedBlock>,
    projection: FusedConv,
    device: Device,
}

impl FusedTrunk {
    /// Fold `backbone` and `projection` (the model's `input_projection`) on `device`; `None`
    /// when a layer is outside this trunk's conventions (module doc) or its weights cannot be
    /// read, in which case the module path runs instead.
    #[must_use]
    pub fn new(backbone: &ResNet, projection: &Conv2d, device: &Device) -> Option<Self> {
        let blocks = backbone
            .stages
            .iter()
            .flatten()
            .map(|b| {
                // a block is two (basic) or three (bottleneck) layers
                if b.layers.len() < 2 {
                    return None;
                }
                Some(FusedBlock {
                    layers: b
                        .layers
                        .iter()
                        .map(|l| FusedConv::from_conv_bn(l, device))
                        .collect::<Option<_>>()?,
                    shortcut: match &b.shortcut {
                        Some(s) => Some(FusedConv::from_conv_bn(s, device)?),
                        None => None,
                    },
                })
            })
            .collect::<Option<_>>()?;
        Some(Self {
            stem: FusedConv::from_conv_bn(&backbone.stem, device)?,
            blocks,
            projection: FusedConv::new(projection, None, device)?,
            device: device.clone(),
        })
    }

    /// Channel-first `pixel_values` `[B, 3, H, W]` (row-major) → tokens `[B, h·w, d_model]`
    /// and the grid `[h, w]`.
    pub fn forward(
        &self,
        pixel_values: &[f32],
        batch: usize,
        height: usize,
        width: usize,
    ) -> Result<(Tensor<3>, [usize; 2])> {
        let c = self.stem.cin;
        let plane = height * width;
        if plane == 0 || batch == 0 || pixel_values.len() != batch * c * plane {
            return Err(crate::error::Error::Invalid {
                what: "pixel_values".into(),
                value: format!(
                    "{} values for [{batch}, {c}, {height}, {width}]",
                    pixel_values.len()
                ),
                expected: format!("a non-empty [B, {c}, H, W] batch, B·{c}·H·W values"),
            });
        }
        let mut data = vec![0.0f32; batch * plane * c];
        data.par_chunks_mut(plane * c)
            .enumerate()
            .for_each(|(b, img)| {
                for (i, px) in img.chunks_mut(c).enumerate() {
                    for (ch, v) in px.iter_mut().enumerate() {
                        *v = pixel_values[(b * c + ch) * plane + i];
                    }
                }
            });
        let mut x = Nhwc {
            data,
            batch,
            height,
            width,
            channels: c,
        };
        let d = &self.device;
        let mut x = max_pool_3x3_s2(&self.stem.forward(&mut x, None, true, d)?);
        for b in &self.blocks {
            x = b.forward(x, d)?;
        }
        let t = self.projection.forward(&mut x, None, false, d)?;
        let grid = [t.height, t.width];
        let tokens = Tensor::from_data(
            TensorData::new(t.data, [batch, grid[0] * grid[1], t.channels]),
            d,
        );
        Ok((tokens, grid))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{BackboneConfig, BackboneLayout, BlockKind};
    use burn::module::{Param, RunningState};
    use burn::nn::conv::Conv2dConfig;

    fn vals(n: usize, seed: f32) -> Vec<f32> {
        (0..n)
            .map(|i| ((i as f32 * 0.618 + seed).sin() * 43_758.547).fract())
            .collect()
    }

    /// Batch-norm statistics and affine values far from the identity, so a wrong fold shows.
    fn randomise(bn: &mut FrozenBatchNorm, seed: f32, dev: &Device) {
        let [c] = bn.weight.dims();
        let t = |v: Vec<f32>| Tensor::<1>::from_data(TensorData::new(v, [c]), dev);
        let v = vals(4 * c, seed);
        bn.weight = Param::from_tensor(t(v[..c].iter().map(|x| 0.5 + x).collect()));
        bn.bias = Param::from_tensor(t(v[c..2 * c].to_vec()));
        bn.running_mean = RunningState::new(t(v[2 * c..3 * c].iter().map(|x| 0.3 * x).collect()));
        bn.running_var = RunningState::new(t(v[3 * c..].iter().map(|x| 0.2 + x.abs()).collect()));
    }

    fn check(cfg: &BackboneConfig, h: usize, w: usize) {
        let dev = Device::default();
        let mut net = cfg.init(false, &dev);
        let mut seed = 0.0;
        for bn in net.batch_norms_mut() {
            seed += 1.0;
            randomise(bn, seed, &dev);
        }
        let proj = Conv2dConfig::new([cfg.out_channels(), 16], [1, 1]).init(&dev);
        let fused = FusedTrunk::new(&net, &proj, &dev).expect("foldable");
        let b = 2;
        let px = vals(b * 3 * h * w, 0.5);
        let x: Tensor<4> = Tensor::from_data(TensorData::new(px.clone(), [b, 3, h, w]), &dev);
        let want = proj.forward(net.forward(x));
        let [_, d, gh, gw] = want.dims();
        let want =
            crate::host_f32(want.reshape([b, d, gh * gw]).swap_dims(1, 2), "module path").unwrap();
        let (got, grid) = fused.forward(&px, b, h, w).unwrap();
        assert_eq!(grid, [gh, gw]);
        let got = crate::host_f32(got, "fused").unwrap();
        let scale = want.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        let err = want
            .iter()
            .zip(&got)
            .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
        assert!(scale > 1e-3, "degenerate output (max |y| {scale})");
        assert!(
            err <= 1e-5 * scale.max(1.0),
            "max error {err} (scale {scale})"
        );
    }

    #[test]
    fn the_folded_trunk_gives_the_module_paths_tokens() {
        // basic blocks, odd sizes (padded windows at the right and bottom edges, max-pool's
        // −∞ padding), and a bottleneck with a projection shortcut in every stage
        let basic = BackboneConfig {
            block: BlockKind::Basic,
            embedding_size: 8,
            hidden_sizes: vec![8, 12, 16],
            depths: vec![1, 2, 1],
            downsample_in_first_stage: false,
            downsample_in_bottleneck: false,
            layout: BackboneLayout::Hf,
        };
        check(&basic, 37, 45);
        let bottleneck = BackboneConfig {
            block: BlockKind::Bottleneck,
            embedding_size: 8,
            hidden_sizes: vec![16, 24, 32, 48],
            depths: vec![2, 1, 1, 1],
            downsample_in_first_stage: false,
            downsample_in_bottleneck: false,
            layout: BackboneLayout::Hf,
        };
        check(&bottleneck, 64, 48);
    }

    #[test]
    fn unsupported_layers_keep_the_module_path() {
        let dev = Device::default();
        let net = BackboneConfig::resnet(18, BackboneLayout::Hf)
            .expect("resnet18")
            .init(false, &dev);
        let grouped = Conv2dConfig::new([512, 16], [1, 1])
            .with_groups(16)
            .init(&dev);
        assert!(FusedTrunk::new(&net, &grouped, &dev).is_none());
    }

    #[test]
    fn a_wrong_input_size_is_an_error_not_a_panic() {
        let dev = Device::default();
        let cfg = BackboneConfig {
            block: BlockKind::Basic,
            embedding_size: 8,
            hidden_sizes: vec![8],
            depths: vec![1],
            downsample_in_first_stage: false,
            downsample_in_bottleneck: false,
            layout: BackboneLayout::Hf,
        };
        let net = cfg.init(false, &dev);
        let proj = Conv2dConfig::new([8, 4], [1, 1]).init(&dev);
        let f = FusedTrunk::new(&net, &proj, &dev).expect("foldable");
        assert!(f.forward(&[0.0; 3 * 8 * 8], 1, 8, 8).is_ok());
        for (n, b, h, w) in [(3 * 8 * 8 - 1, 1, 8, 8), (0, 1, 0, 8), (0, 0, 8, 8)] {
            assert!(
                f.forward(&vec![0.0; n], b, h, w).is_err(),
                "{n} {b} {h} {w}"
            );
        }
        // an unpadded 3×3 convolution on a 2×2 map has no output
        let valid = FusedConv::new(&Conv2dConfig::new([3, 4], [3, 3]).init(&dev), None, &dev)
            .expect("foldable");
        let mut tiny = Nhwc {
            data: vec![0.0; 2 * 2 * 3],
            batch: 1,
            height: 2,
            width: 2,
            channels: 3,
        };
        assert!(valid.forward(&mut tiny, None, false, &dev).is_err());
        tiny = Nhwc {
            data: vec![0.0; 3 * 3 * 3],
            height: 3,
            width: 3,
            ..tiny
        };
        assert!(valid.forward(&mut tiny, None, false, &dev).is_ok());
    }
}
