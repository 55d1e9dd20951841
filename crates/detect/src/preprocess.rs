//! DETR image pre-processing, as transformers 5's default `DetrImageProcessor` (torchvision
//! backend) does it: resize on uint8, rescale, normalise, pad with a pixel mask.
//!
//! 1. **Size** (`get_size_with_aspect_ratio`): for `{shortest_edge: s, longest_edge: l}`
//!    (default 800/1333), if `max/min · s > l` then `raw = l · min/max` and `s = round(raw)`
//!    (ties to even, as Python); an image whose short side already equals `s` is kept;
//!    otherwise the short side becomes `s` and the long side `⌊raw · long/short⌋` (or
//!    `⌊s · long/short⌋`). `{height, width}` resizes to exactly that.
//! 2. **Resize**: bilinear with antialiasing on uint8, as torchvision/ATen's
//!    `_upsample_bilinear2d_aa` for `uint8`: per axis, output `i` has centre `(i + ½)·σ`
//!    (`σ = in/out`), support `max(σ, 1)`, triangle weights normalised to sum 1, quantised to
//!    int16 with the largest precision that fits; horizontal pass first, each pass rounded
//!    and clamped to uint8. The PIL backend (`DetrImageProcessorPil`) uses 22-bit weights
//!    instead, so its uint8 values can differ by 1 after resizing.
//! 3. **Rescale and normalise**, fused as transformers does: `(x − 255·μ_c) / (255·σ_c)` in f32
//!    with ImageNet `μ = (0.485, 0.456, 0.406)`, `σ = (0.229, 0.224, 0.225)`.
//! 4. **Pad** a batch to its largest height and width with zeros at the bottom and right;
//!    the pixel mask is 1 on the image, 0 on the padding.

use std::path::Path;

use serde_json::{Value, json};

use crate::error::{Error, Result};

/// Target size of the resize step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SizeRule {
    /// Short side to `shortest_edge`, long side at most `longest_edge`, aspect kept.
    ShortestLongest {
        /// Target of the short side, px.
        shortest_edge: usize,
        /// Bound on the long side, px.
        longest_edge: usize,
    },
    /// Exactly `height × width` (aspect not kept).
    Exact {
        /// Height, px.
        height: usize,
        /// Width, px.
        width: usize,
    },
}

/// The `preprocessor_config.json` settings that matter.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcessorConfig {
    /// Resize at all.
    pub do_resize: bool,
    /// Target size.
    pub size: SizeRule,
    /// Multiply by `rescale_factor`.
    pub do_rescale: bool,
    /// 1/255.
    pub rescale_factor: f64,
    /// Subtract the mean, divide by the std.
    pub do_normalize: bool,
    /// Per-channel mean (RGB).
    pub image_mean: [f64; 3],
    /// Per-channel std (RGB).
    pub image_std: [f64; 3],
    /// Pad batches to a common size.
    pub do_pad: bool,
}

impl Default for ProcessorConfig {
    fn default() -> Self {
        Self {
            do_resize: true,
            size: SizeRule::ShortestLongest {
                shortest_edge: 800,
                longest_edge: 1333,
            },
            do_rescale: true,
            rescale_factor: 1.0 / 255.0,
            do_normalize: true,
            image_mean: [0.485, 0.456, 0.406],
            image_std: [0.229, 0.224, 0.225],
            do_pad: true,
        }
    }
}

fn perr(path: &Path, msg: String) -> Error {
    Error::Parse {
        path: path.to_path_buf(),
        line: 0,
        msg,
    }
}

impl ProcessorConfig {
    /// Read a `preprocessor_config.json`.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(Error::io(path))?;
        let v: Value = serde_json::from_str(&text).map_err(|e| perr(path, e.to_string()))?;
        Self::from_json(&v, path)
    }

    /// Parse the JSON value of a `preprocessor_config.json` (`path` for errors).
    pub fn from_json(v: &Value, path: &Path) -> Result<Self> {
        let d = Self::default();
        let b = |k: &str, def: bool| v.get(k).and_then(Value::as_bool).unwrap_or(def);
        let tri = |k: &str, def: [f64; 3]| -> Result<[f64; 3]> {
            match v.get(k) {
                None | Some(Value::Null) => Ok(def),
                Some(Value::Number(n)) => {
                    let x = n.as_f64().unwrap_or(0.0);
                    Ok([x, x, x])
                }
                Some(Value::Array(a)) if a.len() == 3 => {
                    let mut o = [0.0; 3];
                    for (i, x) in a.iter().enumerate() {
                        o[i] = x
                            .as_f64()
                            .ok_or_else(|| perr(path, format!("{k}[{i}] is not a number")))?;
                    }
                    Ok(o)
                }
                Some(x) => Err(perr(path, format!("{k} = {x}: expected 3 numbers"))),
            }
        };
        if let Some(r) = v.get("resample").and_then(Value::as_u64)
            && r != 2
        {
            return Err(Error::Invalid {
                what: "resample".into(),
                value: r.to_string(),
                expected: "2 (bilinear, the only one implemented)".into(),
            });
        }
        let max_size = v
            .get("max_size")
            .and_then(Value::as_u64)
            .map(|x| x as usize);
        let size = match v.get("size") {
            None | Some(Value::Null) => d.size,
            Some(Value::Number(n)) => SizeRule::ShortestLongest {
                shortest_edge: n.as_u64().unwrap_or(800) as usize,
                longest_edge: max_size.unwrap_or(1333),
            },
            Some(Value::Object(o)) => {
                let g = |k: &str| o.get(k).and_then(Value::as_u64).map(|x| x as usize);
                match (
                    g("shortest_edge"),
                    g("longest_edge"),
                    g("height"),
                    g("width"),
                ) {
                    (Some(s), l, _, _) => SizeRule::ShortestLongest {
                        shortest_edge: s,
                        longest_edge: l.or(max_size).unwrap_or(1333),
                    },
                    (None, _, Some(h), Some(w)) => SizeRule::Exact {
                        height: h,
                        width: w,
                    },
                    _ => {
                        return Err(Error::Invalid {
                            what: "size".into(),
                            value: Value::Object(o.clone()).to_string(),
                            expected: "{shortest_edge, longest_edge} or {height, width}".into(),
                        });
                    }
                }
            }
            Some(x) => return Err(perr(path, format!("size = {x}: not understood"))),
        };
        Ok(Self {
            do_resize: b("do_resize", d.do_resize),
            size,
            do_rescale: b("do_rescale", d.do_rescale),
            rescale_factor: v
                .get("rescale_factor")
                .and_then(Value::as_f64)
                .unwrap_or(d.rescale_factor),
            do_normalize: b("do_normalize", d.do_normalize),
            image_mean: tri("image_mean", d.image_mean)?,
            image_std: tri("image_std", d.image_std)?,
            do_pad: b("do_pad", d.do_pad),
        })
    }

    /// The JSON transformers writes for these settings.
    #[must_use]
    pub fn to_json(&self) -> Value {
        let size = match self.size {
            SizeRule::ShortestLongest {
                shortest_edge,
                longest_edge,
            } => json!({"shortest_edge": shortest_edge, "longest_edge": longest_edge}),
            SizeRule::Exact { height, width } => json!({"height": height, "width": width}),
        };
        json!({
            "image_processor_type": "DetrImageProcessor",
            "do_resize": self.do_resize,
            "size": size,
            "resample": 2,
            "do_rescale": self.do_rescale,
            "rescale_factor": self.rescale_factor,
            "do_normalize": self.do_normalize,
            "image_mean": self.image_mean,
            "image_std": self.image_std,
            "do_pad": self.do_pad,
            "do_convert_annotations": true,
            "format": "coco_detection",
        })
    }

    /// The resized `(height, width)` of a `height × width` image.
    #[must_use]
    pub fn output_size(&self, height: usize, width: usize) -> (usize, usize) {
        if !self.do_resize {
            return (height, width);
        }
        match self.size {
            SizeRule::Exact { height, width } => (height, width),
            SizeRule::ShortestLongest {
                shortest_edge,
                longest_edge,
            } => size_with_aspect_ratio(height, width, shortest_edge, Some(longest_edge)),
        }
    }
}

/// transformers' `get_size_with_aspect_ratio((height, width), size, max_size)`.
#[must_use]
pub fn size_with_aspect_ratio(
    height: usize,
    width: usize,
    size: usize,
    max_size: Option<usize>,
) -> (usize, usize) {
    let mut size = size;
    let mut raw: Option<f64> = None;
    if let Some(m) = max_size {
        let mn = height.min(width) as f64;
        let mx = height.max(width) as f64;
        if mx / mn * size as f64 > m as f64 {
            let r = m as f64 * mn / mx;
            raw = Some(r);
            size = r.round_ties_even() as usize;
        }
    }
    if (height <= width && height == size) || (width <= height && width == size) {
        (height, width)
    } else if width < height {
        let oh = match raw {
            Some(r) => (r * height as f64 / width as f64) as usize,
            None => ((size * height) as f64 / width as f64) as usize,
        };
        (oh, size)
    } else {
        let ow = match raw {
            Some(r) => (r * width as f64 / height as f64) as usize,
            None => ((size * width) as f64 / height as f64) as usize,
        };
        (size, ow)
    }
}

/// Per output index: first input index and int16 weights, plus the weights' precision.
struct AaWeights {
    start: Vec<usize>,
    weights: Vec<Vec<i32>>,
    precision: u32,
}

fn aa_weights(input: usize, output: usize) -> AaWeights {
    let scale = input as f64 / output as f64;
    let support = if scale >= 1.0 { scale } else { 1.0 };
    let invscale = if scale >= 1.0 { 1.0 / scale } else { 1.0 };
    let mut start = Vec::with_capacity(output);
    let mut fw: Vec<Vec<f64>> = Vec::with_capacity(output);
    let mut wt_max = 0f64;
    for i in 0..output {
        let center = scale * (i as f64 + 0.5);
        let xmin = ((center - support + 0.5) as i64).max(0) as usize;
        let xmax = ((center + support + 0.5) as i64).min(input as i64) as usize;
        let n = xmax.saturating_sub(xmin);
        let mut w: Vec<f64> = (0..n)
            .map(|j| {
                let x = ((j + xmin) as f64 - center + 0.5) * invscale;
                let x = x.abs();
                if x < 1.0 { 1.0 - x } else { 0.0 }
            })
            .collect();
        let total: f64 = w.iter().sum();
        if total != 0.0 {
            for x in &mut w {
                *x /= total;
            }
        }
        for &x in &w {
            wt_max = wt_max.max(x);
        }
        start.push(xmin);
        fw.push(w);
    }
    let mut precision = 0u32;
    while precision < 22 {
        let next = (0.5 + wt_max * f64::from(1u32 << (precision + 1))) as i64;
        if next >= (1 << 15) {
            break;
        }
        precision += 1;
    }
    let scale_w = f64::from(1u32 << precision);
    let weights = fw
        .into_iter()
        .map(|w| {
            w.into_iter()
                .map(|x| {
                    if x < 0.0 {
                        (-0.5 + x * scale_w) as i16 as i32
                    } else {
                        (0.5 + x * scale_w) as i16 as i32
                    }
                })
                .collect()
        })
        .collect();
    AaWeights {
        start,
        weights,
        precision,
    }
}

fn clamp_u8(acc: i64, precision: u32) -> u8 {
    (acc >> precision).clamp(0, 255) as u8
}

/// Antialiased bilinear resize of an RGB8 image (row-major, `height × width × 3`), bit-exact
/// with torchvision's uint8 path (see the module doc).
#[must_use]
pub fn resize_rgb8(src: &[u8], height: usize, width: usize, oh: usize, ow: usize) -> Vec<u8> {
    use rayon::prelude::*;
    if oh == 0 || ow == 0 {
        return Vec::new();
    }
    // Horizontal pass (skipped when the width is unchanged); rows in parallel, each output
    // value computed as in the sequential form, so the result does not depend on the threads.
    let horiz: Vec<u8> = if ow == width {
        src.to_vec()
    } else {
        let aw = aa_weights(width, ow);
        let half = 1i64 << (aw.precision.max(1) - 1);
        let mut out = vec![0u8; height * ow * 3];
        out.par_chunks_mut(ow * 3)
            .enumerate()
            .for_each(|(y, orow)| {
                let row = &src[y * width * 3..(y + 1) * width * 3];
                for x in 0..ow {
                    let s = aw.start[x];
                    for c in 0..3 {
                        let mut acc = half;
                        for (k, &w) in aw.weights[x].iter().enumerate() {
                            acc += i64::from(row[(s + k) * 3 + c]) * i64::from(w);
                        }
                        orow[x * 3 + c] = clamp_u8(acc, aw.precision);
                    }
                }
            });
        out
    };
    if oh == height {
        return horiz;
    }
    let ah = aa_weights(height, oh);
    let half = 1i64 << (ah.precision.max(1) - 1);
    let mut out = vec![0u8; oh * ow * 3];
    out.par_chunks_mut(ow * 3)
        .enumerate()
        .for_each(|(y, orow)| {
            let s = ah.start[y];
            for x in 0..ow {
                for c in 0..3 {
                    let mut acc = half;
                    for (k, &w) in ah.weights[y].iter().enumerate() {
                        acc += i64::from(horiz[((s + k) * ow + x) * 3 + c]) * i64::from(w);
                    }
                    orow[x * 3 + c] = clamp_u8(acc, ah.precision);
                }
            }
        });
    out
}

/// One pre-processed image: `pixel_values` `[3, height, width]` (channel-major f32).
#[derive(Debug, Clone, PartialEq)]
pub struct Processed {
    /// Normalised values, `[3, height, width]`.
    pub pixel_values: Vec<f32>,
    /// Height after resizing, px.
    pub height: usize,
    /// Width after resizing, px.
    pub width: usize,
}

/// Check an RGB8 buffer's length against its size.
pub fn check_rgb8(rgb: &[u8], width: usize, height: usize) -> Result<()> {
    if width == 0 || height == 0 || rgb.len() != width * height * 3 {
        return Err(Error::Image {
            what: "RGB8 buffer".into(),
            msg: format!(
                "{} bytes for {width}×{height} (expected {} = width·height·3, both positive)",
                rgb.len(),
                width * height * 3
            ),
        });
    }
    Ok(())
}

/// Resize, rescale and normalise one RGB8 image (row-major, `height × width × 3`).
pub fn preprocess(
    rgb: &[u8],
    width: usize,
    height: usize,
    cfg: &ProcessorConfig,
) -> Result<Processed> {
    check_rgb8(rgb, width, height)?;
    let (oh, ow) = cfg.output_size(height, width);
    let resized;
    let px: &[u8] = if (oh, ow) == (height, width) {
        rgb
    } else {
        resized = resize_rgb8(rgb, height, width, oh, ow);
        &resized
    };
    let mut mean = [0f32; 3];
    let mut inv = [1f32; 3];
    let mut rescale = 1f32;
    for c in 0..3 {
        if cfg.do_normalize {
            // transformers fuses rescale into normalise: mean/rf, std/rf, in f64 then f32.
            let rf = if cfg.do_rescale {
                cfg.rescale_factor
            } else {
                1.0
            };
            mean[c] = (cfg.image_mean[c] / rf) as f32;
            inv[c] = (cfg.image_std[c] / rf) as f32;
        } else if cfg.do_rescale {
            rescale = cfg.rescale_factor as f32;
        }
    }
    let n = oh * ow;
    let mut out = vec![0f32; 3 * n];
    for p in 0..n {
        for c in 0..3 {
            let x = f32::from(px[p * 3 + c]);
            out[c * n + p] = if cfg.do_normalize {
                (x - mean[c]) / inv[c]
            } else {
                x * rescale
            };
        }
    }
    Ok(Processed {
        pixel_values: out,
        height: oh,
        width: ow,
    })
}

/// A padded batch: `pixel_values` `[B, 3, H, W]` and the mask `[B, H, W]` (true = real).
#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    /// `[B, 3, H, W]` row-major.
    pub pixel_values: Vec<f32>,
    /// `[B, H, W]`, true on the image, false on padding.
    pub pixel_mask: Vec<bool>,
    /// Batch size.
    pub batch: usize,
    /// Padded height.
    pub height: usize,
    /// Padded width.
    pub width: usize,
}

/// Pad images to the largest height and width of the batch (zeros bottom/right).
#[must_use]
pub fn pad_batch(images: &[Processed]) -> Batch {
    let hh = images.iter().map(|p| p.height).max().unwrap_or(0);
    let ww = images.iter().map(|p| p.width).max().unwrap_or(0);
    let b = images.len();
    let mut pv = vec![0f32; b * 3 * hh * ww];
    let mut mask = vec![false; b * hh * ww];
    for (i, p) in images.iter().enumerate() {
        for c in 0..3 {
            for y in 0..p.height {
                let src = &p.pixel_values[(c * p.height + y) * p.width..][..p.width];
                let dst = ((i * 3 + c) * hh + y) * ww;
                pv[dst..dst + p.width].copy_from_slice(src);
            }
        }
        for y in 0..p.height {
            let dst = (i * hh + y) * ww;
            mask[dst..dst + p.width].fill(true);
        }
    }
    Batch {
        pixel_values: pv,
        pixel_mask: mask,
        batch: b,
        height: hh,
        width: ww,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_follow_transformers() {
        // 480×640 → 800×1066 (short side 800, long ⌊800·640/480⌋).
        assert_eq!(
            size_with_aspect_ratio(480, 640, 800, Some(1333)),
            (800, 1066)
        );
        // already at the target
        assert_eq!(
            size_with_aspect_ratio(800, 1200, 800, Some(1333)),
            (800, 1200)
        );
        // long side bound: 400×2000 → raw = 1333·400/2000 = 266.6 → 267, w = ⌊266.6·5⌋ = 1333
        assert_eq!(
            size_with_aspect_ratio(400, 2000, 800, Some(1333)),
            (267, 1333)
        );
        // portrait
        assert_eq!(
            size_with_aspect_ratio(640, 480, 800, Some(1333)),
            (1066, 800)
        );
    }

    #[test]
    fn identity_resize_and_constant_image() {
        let img = vec![7u8; 5 * 4 * 3];
        assert_eq!(resize_rgb8(&img, 5, 4, 5, 4), img);
        let up = resize_rgb8(&img, 5, 4, 9, 7);
        assert!(up.iter().all(|&x| x == 7));
        let down = resize_rgb8(&img, 5, 4, 2, 3);
        assert!(down.iter().all(|&x| x == 7));
    }

    #[test]
    fn bad_buffer_is_an_error() {
        assert!(preprocess(&[0u8; 10], 2, 2, &ProcessorConfig::default()).is_err());
    }
}
