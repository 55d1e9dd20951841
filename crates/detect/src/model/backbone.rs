//! ResNet backbones of DETR (He et al., CVPR 2016), as Hugging Face's `ResNetBackbone` and
//! timm's `resnet18/34/50/101` build them, with frozen batch-norm.
//!
//! Stem: 7×7 conv, stride 2, padding 3 → FBN → ReLU → 3×3 max-pool, stride 2, padding 1.
//! Stages `s = 0…3` of `depths[s]` blocks with `hidden_sizes[s]` output channels; the first
//! block of stage `s > 0` has stride 2 (stage 0 too when `downsample_in_first_stage`).
//! Basic block: `relu(FBN(conv3×3(relu(FBN(conv3×3_stride(x))))) + shortcut(x))`; bottleneck:
//! 1×1 (to `out/4`) → 3×3 (stride here unless `downsample_in_bottleneck`) → 1×1 (to `out`).
//! The shortcut is `FBN(conv1×1_stride(x))` when the stride or channel count changes, else `x`.
//! Output: the last stage's map, `[batch, hidden_sizes[3], ⌈H/32⌉, ⌈W/32⌉]` (roughly). Fewer
//! stages are allowed in transformers' layout (`out_features: ["stage3"]`): three stages give
//! a stride-16 map, four times the tokens, for small objects.
//!
//! Frozen batch-norm (DETR's `FrozenBatchNorm2d`): `y = (x − mean)·w·rsqrt(var + 1e-5) + b`,
//! computed as `x·scale + (b − mean·scale)`. Mean and variance are never trained; `w` and `b`
//! are trainable here only when [`FrozenBatchNorm::affine_trainable`] is set (training from
//! scratch, where no pretrained statistics exist).
//!
//! Training from scratch, a backbone without normalisation learns slowly (DETR freezes its
//! batch-norm only because its ResNet comes pretrained). With [`ResNet::with_batch_statistics`]
//! each layer normalises by the batch's own mean and (biased) variance over `[B, H, W]` while
//! it trains on an autodiff device, and keeps `running ← 0.9·running + 0.1·batch` (PyTorch's
//! momentum 0.1), where the batch's variance is the unbiased one (`n/(n − 1)` times the biased,
//! `n = B·H·W`), as in PyTorch's `BatchNorm2d` (checked against it in
//! `tests/batch_norm_torch.rs`, on a fixture of `tools/detect/batch_norm_fixture.py`);
//! inference, and any plain device, uses the running statistics, so the saved model is still
//! a plain frozen-batch-norm DETR that transformers loads. The momentum is a setting
//! ([`ResNet::with_stats_momentum`]): `1/(i + 1)` at batch `i` makes the running values the
//! plain average over the batches seen (PyTorch's `momentum=None`), which is how the training's
//! precise-batch-norm pass (Wu & Johnson, *Rethinking "Batch" in BatchNorm*, 2021) re-estimates
//! them at the end.

use burn::module::{Module, Param, RunningState};
use burn::nn::PaddingConfig2d;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::tensor::activation::relu;
use burn::tensor::module::max_pool2d;
use burn::tensor::ops::MaxPoolOptions;
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

/// Which residual block a ResNet stacks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BlockKind {
    /// Two 3×3 convolutions (ResNet-18/34).
    Basic,
    /// 1×1 → 3×3 → 1×1 with a 4× channel reduction (ResNet-50/101).
    Bottleneck,
}

/// How the backbone's tensors are named in a Hugging Face folder.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BackboneLayout {
    /// transformers' own `ResNetBackbone` (`use_timm_backbone=False`):
    /// `embedder.embedder.convolution`, `encoder.stages.S.layers.L.layer.K`.
    Hf,
    /// timm's ResNet (`facebook/detr-resnet-50`): `conv1`, `bn1`, `layerS.L.convK`, `downsample`.
    Timm,
}

/// A ResNet backbone's shape.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BackboneConfig {
    /// Block type.
    pub block: BlockKind,
    /// Channels of the stem convolution (64 in the standard ResNets).
    pub embedding_size: usize,
    /// Output channels per stage (standard: 64,128,256,512 basic; 256,512,1024,2048 bottleneck).
    pub hidden_sizes: Vec<usize>,
    /// Blocks per stage (ResNet-18: 2,2,2,2; 34 and 50: 3,4,6,3).
    pub depths: Vec<usize>,
    /// Stride 2 in the first stage too (HF `downsample_in_first_stage`, false in ResNets).
    pub downsample_in_first_stage: bool,
    /// In bottlenecks, stride on the first 1×1 instead of the 3×3 (false in DETR's ResNets).
    pub downsample_in_bottleneck: bool,
    /// Tensor naming in Hugging Face folders.
    pub layout: BackboneLayout,
}

impl BackboneConfig {
    /// The standard ResNet-`depth` (18, 34, 50 or 101) in the given layout; `None` otherwise.
    #[must_use]
    pub fn resnet(depth: usize, layout: BackboneLayout) -> Option<Self> {
        let (block, depths) = match depth {
            18 => (BlockKind::Basic, vec![2, 2, 2, 2]),
            34 => (BlockKind::Basic, vec![3, 4, 6, 3]),
            50 => (BlockKind::Bottleneck, vec![3, 4, 6, 3]),
            101 => (BlockKind::Bottleneck, vec![3, 4, 23, 3]),
            _ => return None,
        };
        let m = if block == BlockKind::Basic { 1 } else { 4 };
        Some(Self {
            block,
            embedding_size: 64,
            hidden_sizes: vec![64 * m, 128 * m, 256 * m, 512 * m],
            depths,
            downsample_in_first_stage: false,
            downsample_in_bottleneck: false,
            layout,
        })
    }

    /// Multiply-adds of the convolutions on a `height × width` input, with the output grid
    /// `[h, w]` and its channels (every stride-2 step rounds up, as a padded 3×3 or 7×7 does).
    #[must_use]
    pub fn macs(&self, height: usize, width: usize) -> (f64, [usize; 2], usize) {
        let half = |n: usize| n.div_ceil(2);
        let conv = |cin: usize, cout: usize, k: usize, h: usize, w: usize| {
            (cin * cout * k * k * h * w) as f64
        };
        // stem (stride 2), then max-pool (stride 2)
        let (mut h, mut w) = (half(height), half(width));
        let mut f = conv(3, self.embedding_size, 7, h, w);
        (h, w) = (half(h), half(w));
        let mut cin = self.embedding_size;
        for (s, (&cout, &depth)) in self.hidden_sizes.iter().zip(&self.depths).enumerate() {
            for l in 0..depth {
                let stride2 = l == 0 && (s > 0 || self.downsample_in_first_stage);
                let (ho, wo) = if stride2 { (half(h), half(w)) } else { (h, w) };
                if stride2 || cin != cout {
                    f += conv(cin, cout, 1, ho, wo);
                }
                f += match self.block {
                    BlockKind::Basic => conv(cin, cout, 3, ho, wo) + conv(cout, cout, 3, ho, wo),
                    BlockKind::Bottleneck => {
                        let red = cout / 4;
                        let (h1, w1) = if self.downsample_in_bottleneck {
                            (ho, wo)
                        } else {
                            (h, w)
                        };
                        conv(cin, red, 1, h1, w1)
                            + conv(red, red, 3, ho, wo)
                            + conv(red, cout, 1, ho, wo)
                    }
                };
                (h, w, cin) = (ho, wo, cout);
            }
        }
        (f, [h, w], cin)
    }

    /// Channels of the output feature map.
    #[must_use]
    pub fn out_channels(&self) -> usize {
        self.hidden_sizes
            .last()
            .copied()
            .unwrap_or(self.embedding_size)
    }

    /// Build the backbone with Kaiming-normal convolutions, identity batch-norm statistics and,
    /// when `zero_init_residual`, the last batch-norm weight of each block at 0 (so every block
    /// starts as the identity, which lets a BN-free ResNet train from scratch).
    #[must_use]
    pub fn init(&self, zero_init_residual: bool, device: &Device) -> ResNet {
        let conv = |cin: usize, cout: usize, k: usize, stride: usize| {
            Conv2dConfig::new([cin, cout], [k, k])
                .with_stride([stride, stride])
                .with_padding(PaddingConfig2d::Explicit(k / 2, k / 2, k / 2, k / 2))
                .with_bias(false)
                .with_initializer(burn::nn::Initializer::KaimingNormal {
                    gain: std::f64::consts::SQRT_2,
                    fan_out_only: true,
                })
                .init(device)
        };
        let stem = ConvBn {
            conv: conv(3, self.embedding_size, 7, 2),
            bn: FrozenBatchNorm::new(self.embedding_size, 1.0, device),
        };
        let mut stages = Vec::new();
        let mut cin = self.embedding_size;
        for (s, (&cout, &depth)) in self.hidden_sizes.iter().zip(&self.depths).enumerate() {
            let mut blocks = Vec::new();
            for l in 0..depth {
                let stride = if l == 0 && (s > 0 || self.downsample_in_first_stage) {
                    2
                } else {
                    1
                };
                let last_w = if zero_init_residual { 0.0 } else { 1.0 };
                let shortcut = (stride != 1 || cin != cout).then(|| ConvBn {
                    conv: conv(cin, cout, 1, stride),
                    bn: FrozenBatchNorm::new(cout, 1.0, device),
                });
                let layers = match self.block {
                    BlockKind::Basic => vec![
                        ConvBn {
                            conv: conv(cin, cout, 3, stride),
                            bn: FrozenBatchNorm::new(cout, 1.0, device),
                        },
                        ConvBn {
                            conv: conv(cout, cout, 3, 1),
                            bn: FrozenBatchNorm::new(cout, last_w, device),
                        },
                    ],
                    BlockKind::Bottleneck => {
                        let red = cout / 4;
                        let (s1, s3) = if self.downsample_in_bottleneck {
                            (stride, 1)
                        } else {
                            (1, stride)
                        };
                        vec![
                            ConvBn {
                                conv: conv(cin, red, 1, s1),
                                bn: FrozenBatchNorm::new(red, 1.0, device),
                            },
                            ConvBn {
                                conv: conv(red, red, 3, s3),
                                bn: FrozenBatchNorm::new(red, 1.0, device),
                            },
                            ConvBn {
                                conv: conv(red, cout, 1, 1),
                                bn: FrozenBatchNorm::new(cout, last_w, device),
                            },
                        ]
                    }
                };
                blocks.push(Block { layers, shortcut });
                cin = cout;
            }
            stages.push(blocks);
        }
        ResNet { stem, stages }
    }
}

/// Frozen batch-norm over channels (`[B, C, H, W]`), see the module doc.
#[derive(Module, Debug)]
pub struct FrozenBatchNorm {
    /// Scale `w` `[C]`.
    pub weight: Param<Tensor<1>>,
    /// Shift `b` `[C]`.
    pub bias: Param<Tensor<1>>,
    /// Running mean `[C]` (never trained; updated from batches with batch statistics on).
    pub running_mean: RunningState<Tensor<1>>,
    /// Running variance `[C]` (never trained; updated as the mean).
    pub running_var: RunningState<Tensor<1>>,
    /// Normalise by batch statistics while training (see the module doc).
    #[module(skip)]
    pub batch_statistics: bool,
    /// Weight of a batch in the running statistics' update (0.1, PyTorch's default).
    #[module(skip)]
    pub stats_momentum: f64,
}

impl FrozenBatchNorm {
    /// Identity statistics, weight `w0`, bias 0; weight and bias trainable, statistics not.
    #[must_use]
    pub fn new(channels: usize, w0: f32, device: &Device) -> Self {
        Self {
            weight: Param::from_tensor(Tensor::full([channels], w0, device)),
            bias: Param::from_tensor(Tensor::zeros([channels], device)),
            running_mean: RunningState::new(Tensor::zeros([channels], device)),
            running_var: RunningState::new(Tensor::ones([channels], device)),
            batch_statistics: false,
            stats_momentum: 0.1,
        }
    }

    /// Freeze the affine weight and bias too (DETR's behaviour for pretrained backbones).
    #[must_use]
    pub fn affine_trainable(mut self, trainable: bool) -> Self {
        self.weight = self.weight.set_require_grad(trainable);
        self.bias = self.bias.set_require_grad(trainable);
        self
    }

    /// `[B, C, H, W] → [B, C, H, W]`.
    #[must_use]
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        if self.batch_statistics && x.device().is_autodiff() {
            return self.forward_batch(x);
        }
        let [c] = self.weight.dims();
        let (scale, shift) = self.scale_shift();
        x * scale.reshape([1, c, 1, 1]) + shift.reshape([1, c, 1, 1])
    }

    /// The frozen layer as `y = x·scale + shift` per channel: `scale = w·rsqrt(var + 1e-5)`,
    /// `shift = b − mean·scale` (what [`Self::forward`] applies, and what the inference trunk
    /// folds into the convolution before it, [`super::fused`]).
    #[must_use]
    pub fn scale_shift(&self) -> (Tensor<1>, Tensor<1>) {
        let scale = self.weight.val() * (self.running_var.value() + 1e-5).sqrt().recip();
        let shift = self.bias.val() - self.running_mean.value() * scale.clone();
        (scale, shift)
    }

    /// Training with batch statistics: normalise by the batch (biased variance), update the
    /// running ones (unbiased variance, as PyTorch's `BatchNorm2d` keeps it).
    fn forward_batch(&self, x: Tensor<4>) -> Tensor<4> {
        let m = self.stats_momentum;
        let [b, _, h, w] = x.dims();
        let n = (b * h * w) as f64;
        let unbiased = if n > 1.0 { n / (n - 1.0) } else { 1.0 };
        let r = burn::tensor::module::batch_norm_train(x, self.weight.val(), self.bias.val(), 1e-5);
        let mean =
            self.running_mean.value_sync().mul_scalar(1.0 - m) + r.mean.detach().mul_scalar(m);
        let var = self.running_var.value_sync().mul_scalar(1.0 - m)
            + r.variance.detach().mul_scalar(m * unbiased);
        self.running_mean.update(mean.detach());
        self.running_var.update(var.detach());
        r.output
    }
}

/// Convolution (no bias) followed by frozen batch-norm.
#[derive(Module, Debug)]
pub struct ConvBn {
    /// The convolution.
    pub conv: Conv2d,
    /// Its batch-norm.
    pub bn: FrozenBatchNorm,
}

impl ConvBn {
    /// `[B, Cin, H, W] → [B, Cout, H', W']`, no activation.
    #[must_use]
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        self.bn.forward(self.conv.forward(x))
    }
}

/// One residual block (basic: 2 layers, bottleneck: 3).
#[derive(Module, Debug)]
pub struct Block {
    /// The main path, ReLU between layers.
    pub layers: Vec<ConvBn>,
    /// The projection shortcut, when the shape changes.
    pub shortcut: Option<ConvBn>,
}

impl Block {
    /// `[B, Cin, H, W] → [B, Cout, H/stride, W/stride]`.
    #[must_use]
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let residual = match &self.shortcut {
            Some(s) => s.forward(x.clone()),
            None => x.clone(),
        };
        let n = self.layers.len();
        let mut h = x;
        for (i, l) in self.layers.iter().enumerate() {
            h = l.forward(h);
            if i + 1 < n {
                h = relu(h);
            }
        }
        relu(h + residual)
    }
}

/// A ResNet trunk without its classifier.
#[derive(Module, Debug)]
pub struct ResNet {
    /// 7×7 stride-2 stem (followed by ReLU and max-pool).
    pub stem: ConvBn,
    /// The stages of blocks (four in the standard ResNets).
    pub stages: Vec<Vec<Block>>,
}

impl ResNet {
    /// The output map's stride in pixels: 4 from the stem and its max-pool, times every
    /// block's convolution strides (32 for the standard 4-stage ResNets, 16 for 3 stages).
    #[must_use]
    pub fn stride(&self) -> usize {
        let blocks: usize = self
            .stages
            .iter()
            .flatten()
            .flat_map(|b| &b.layers)
            .map(|l| l.conv.stride[0])
            .product();
        4 * blocks
    }

    /// Every batch-norm of the trunk, stem first.
    pub(crate) fn batch_norms_mut(&mut self) -> impl Iterator<Item = &mut FrozenBatchNorm> {
        std::iter::once(&mut self.stem.bn).chain(
            self.stages
                .iter_mut()
                .flatten()
                .flat_map(|b| b.layers.iter_mut().chain(b.shortcut.as_mut()))
                .map(|l| &mut l.bn),
        )
    }

    /// Train every batch-norm with batch statistics (`true`) or keep them frozen.
    #[must_use]
    pub fn with_batch_statistics(mut self, on: bool) -> Self {
        self.batch_norms_mut()
            .for_each(|bn| bn.batch_statistics = on);
        self
    }

    /// Set every batch-norm's running-statistics momentum (module doc).
    #[must_use]
    pub fn with_stats_momentum(mut self, momentum: f64) -> Self {
        self.batch_norms_mut()
            .for_each(|bn| bn.stats_momentum = momentum);
        self
    }

    /// `[B, 3, H, W] → [B, C_last, h, w]` (stride 32).
    #[must_use]
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let x = relu(self.stem.forward(x));
        let mut x = max_pool2d(
            x,
            MaxPoolOptions::new([3, 3])
                .with_stride([2, 2])
                .with_padding([1, 1]),
        );
        for stage in &self.stages {
            for b in stage {
                x = b.forward(x);
            }
        }
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::TensorData;

    #[test]
    fn batch_statistics_normalise_the_batch_and_move_the_running_ones() {
        let dev = Device::default().autodiff();
        let (b, c, h, w) = (2, 3, 4, 5);
        let vals: Vec<f32> = (0..b * c * h * w)
            .map(|i| {
                let ch = (i / (h * w)) % c;
                (i as f32 * 0.37).sin() * (ch as f32 + 1.0) + 2.0 * ch as f32
            })
            .collect();
        let x: Tensor<4> = Tensor::from_data(TensorData::new(vals.clone(), [b, c, h, w]), &dev);
        let mut bn = FrozenBatchNorm::new(c, 1.0, &dev);
        bn.batch_statistics = true;
        let y = bn.forward(x.clone());
        let ys = y.clone().into_data().try_to_vec::<f32>().unwrap();
        let n = (b * h * w) as f32;
        for ch in 0..c {
            let pick = |v: &[f32]| -> Vec<f32> {
                (0..b)
                    .flat_map(|bi| {
                        let o = (bi * c + ch) * h * w;
                        v[o..o + h * w].to_vec()
                    })
                    .collect()
            };
            let (xs, yc) = (pick(&vals), pick(&ys));
            let mx = xs.iter().sum::<f32>() / n;
            let vx = xs.iter().map(|v| (v - mx).powi(2)).sum::<f32>() / n;
            let my = yc.iter().sum::<f32>() / n;
            let vy = yc.iter().map(|v| (v - my).powi(2)).sum::<f32>() / n;
            assert!(
                my.abs() < 1e-5 && (vy - vx / (vx + 1e-5)).abs() < 1e-4,
                "{my} {vy}"
            );
            let rm = bn
                .running_mean
                .value_sync()
                .into_data()
                .try_to_vec::<f32>()
                .unwrap()[ch];
            let rv = bn
                .running_var
                .value_sync()
                .into_data()
                .try_to_vec::<f32>()
                .unwrap()[ch];
            assert!(
                (rm - 0.1 * mx).abs() < 1e-5,
                "running mean {rm} vs {}",
                0.1 * mx
            );
            // PyTorch's running variance: the unbiased batch variance
            let vu = vx * n / (n - 1.0);
            assert!(
                (rv - 0.9 - 0.1 * vu).abs() < 1e-5 * vu.max(1.0),
                "running var {rv} vs {}",
                0.9 + 0.1 * vu
            );
        }
        // gradients reach the affine weight; a plain device uses the running statistics
        let grads = y.powi_scalar(2).sum().backward();
        assert!(bn.weight.grad(&grads).is_some());
        let plain = bn.valid();
        let xp: Tensor<4> =
            Tensor::from_data(TensorData::new(vals, [b, c, h, w]), &Device::default());
        let yp = plain.forward(xp).into_data().try_to_vec::<f32>().unwrap();
        let rm0 = plain
            .running_mean
            .value()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap()[0];
        let rv0 = plain
            .running_var
            .value()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap()[0];
        let expect = (0.0f32.sin() - rm0) / (rv0 + 1e-5).sqrt();
        assert!((yp[0] - expect).abs() < 1e-5, "{} vs {expect}", yp[0]);
    }

    #[test]
    fn multiply_adds_match_torchvisions_resnet_figures() {
        // torchvision's model cards: resnet18 1.81, resnet50 4.09 GFLOPS (multiply-adds) at
        // 224 × 224, their 1000-way fc (0.5 M, 2 M) included.
        for (depth, expected, fc) in [(18, 1.814e9, 0.512e6), (50, 4.089e9, 2.048e6)] {
            let cfg = BackboneConfig::resnet(depth, BackboneLayout::Hf).unwrap();
            let (macs, grid, c) = cfg.macs(224, 224);
            assert_eq!(grid, [7, 7]);
            assert_eq!(c, if depth == 18 { 512 } else { 2048 });
            let rel = (macs + fc - expected).abs() / expected;
            assert!(rel < 0.005, "resnet{depth}: {macs} (+fc) vs {expected}");
        }
    }
}
