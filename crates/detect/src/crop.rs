//! Random-crop augmentation at native resolution: train where the small objects live.
//!
//! A detector that sees the whole 640 × 480 frame at half size (the servo detector's 320 × 240
//! input) sees a 20-px bottle as 10 px, a third of one stride-32 feature cell. Cropping a fixed
//! network input `(cw, ch)` out of the native image instead shows the same objects at
//! `scale ∈ [s₀, s₁]` of their native size (DETR's own `RandomSizeCrop`, here with a fixed output
//! so that every batch is the size the loop later feeds: the hand camera's region of interest
//! and the side camera's tiles, `vservo_run::detector`).
//!
//! Per image, from the training stream:
//! 1. a scale `s ~ U[s₀, s₁]`, raised to `max(s, cw/W, ch/H)` so the window fits the image; the
//!    window in source pixels is `(w, h) = (min(round(cw/s), W), min(round(ch/s), H))`;
//! 2. its origin: with probability `centre_prob` around a random object (its centre at a
//!    uniform fraction `u ∈ [¼, ¾]` of the window on each axis), else uniform; then clamped to
//!    the image, `x₀ ∈ [0, W − w]`, `y₀ ∈ [0, H − h]`;
//! 3. boxes (continuous pixels `[x₀, x₁) × [y₀, y₁)`) are intersected with the window; a box
//!    whose visible area is below `min_visible` of its own area is dropped, the others are
//!    clipped and renormalised to the window, `cx' = (cx_clip − x₀)/w` etc. The window is then
//!    resized to `(cw, ch)` by the pre-processing (normalised boxes do not change).
//!
//! Conventions: boxes normalised `(cx, cy, w, h)` of the image they belong to, as DETR's
//! targets; windows in integer source pixels.

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Random-crop settings (`[crop]` of a training TOML).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CropConfig {
    /// Network input `[width, height]` (px): every window is resized to this.
    pub size: [usize; 2],
    /// Range `[s₀, s₁]` of the scale of the objects relative to the native image.
    pub scale: [f64; 2],
    /// Probability that the window is placed around a random object.
    pub centre_prob: f64,
    /// Smallest visible fraction of a box's area for it to stay a target.
    pub min_visible: f64,
}

impl Default for CropConfig {
    fn default() -> Self {
        Self {
            size: [320, 240],
            scale: [0.5, 1.25],
            centre_prob: 0.7,
            min_visible: 0.4,
        }
    }
}

impl CropConfig {
    /// Checks every range.
    pub fn validate(&self) -> Result<()> {
        let [s0, s1] = self.scale;
        if self.size.contains(&0)
            || !(s0.is_finite() && s1.is_finite() && s0 > 0.0 && s0 <= s1)
            || !(0.0..=1.0).contains(&self.centre_prob)
            || !(self.min_visible > 0.0 && self.min_visible <= 1.0)
        {
            return Err(Error::Invalid {
                what: "crop".into(),
                value: format!("{self:?}"),
                expected: "positive size, 0 < scale[0] ≤ scale[1], centre_prob in [0, 1], \
                           min_visible in (0, 1]"
                    .into(),
            });
        }
        Ok(())
    }
}

/// A crop window in integer source pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    /// Left column.
    pub x0: usize,
    /// Top row.
    pub y0: usize,
    /// Width (px).
    pub width: usize,
    /// Height (px).
    pub height: usize,
}

/// The window size for scale `s` in a `W × H` image (module doc, step 1).
#[must_use]
pub fn window_size(cfg: &CropConfig, s: f64, image: (usize, usize)) -> (usize, usize) {
    let (iw, ih) = image;
    let [cw, ch] = cfg.size.map(|v| v as f64);
    let s = s.max(cw / iw as f64).max(ch / ih as f64);
    let w = ((cw / s).round() as usize).clamp(1, iw);
    let h = ((ch / s).round() as usize).clamp(1, ih);
    (w, h)
}

/// The origin on one axis that puts `centre` at fraction `u` of a window of `len` in an image of
/// `extent`, clamped inside the image.
fn place(centre: f64, u: f64, len: usize, extent: usize) -> usize {
    let x = (centre - u * len as f64).round();
    (x.max(0.0) as usize).min(extent - len)
}

/// Draws a window (module doc, steps 1–2); `boxes` normalised `(cx, cy, w, h)`.
pub fn draw_window<R: Rng>(
    cfg: &CropConfig,
    image: (usize, usize),
    boxes: &[[f32; 4]],
    rng: &mut R,
) -> Window {
    let (iw, ih) = image;
    let s = rng.random_range(cfg.scale[0]..=cfg.scale[1]);
    let (w, h) = window_size(cfg, s, image);
    let centred = !boxes.is_empty() && rng.random_bool(cfg.centre_prob);
    let (x0, y0) = if centred {
        let b = boxes[rng.random_range(0..boxes.len())];
        let (ux, uy) = (rng.random_range(0.25..=0.75), rng.random_range(0.25..=0.75));
        (
            place(f64::from(b[0]) * iw as f64, ux, w, iw),
            place(f64::from(b[1]) * ih as f64, uy, h, ih),
        )
    } else {
        (rng.random_range(0..=iw - w), rng.random_range(0..=ih - h))
    };
    Window {
        x0,
        y0,
        width: w,
        height: h,
    }
}

/// The targets inside `win` (module doc, step 3): labels and normalised boxes of the window.
#[must_use]
pub fn crop_targets(
    labels: &[usize],
    boxes: &[[f32; 4]],
    image: (usize, usize),
    win: &Window,
    min_visible: f64,
) -> (Vec<usize>, Vec<[f32; 4]>) {
    let (iw, ih) = (image.0 as f64, image.1 as f64);
    let (wx0, wy0) = (win.x0 as f64, win.y0 as f64);
    let (wx1, wy1) = (wx0 + win.width as f64, wy0 + win.height as f64);
    let (ww, wh) = (win.width as f64, win.height as f64);
    let mut out_l = Vec::new();
    let mut out_b = Vec::new();
    for (&l, b) in labels.iter().zip(boxes) {
        let [cx, cy, w, h] = b.map(f64::from);
        let (x0, x1) = ((cx - w / 2.0) * iw, (cx + w / 2.0) * iw);
        let (y0, y1) = ((cy - h / 2.0) * ih, (cy + h / 2.0) * ih);
        let (cx0, cx1) = (x0.max(wx0), x1.min(wx1));
        let (cy0, cy1) = (y0.max(wy0), y1.min(wy1));
        let area = (x1 - x0) * (y1 - y0);
        if cx1 <= cx0 || cy1 <= cy0 || area <= 0.0 {
            continue;
        }
        if (cx1 - cx0) * (cy1 - cy0) < min_visible * area {
            continue;
        }
        out_l.push(l);
        out_b.push(
            [
                ((cx0 + cx1) / 2.0 - wx0) / ww,
                ((cy0 + cy1) / 2.0 - wy0) / wh,
                (cx1 - cx0) / ww,
                (cy1 - cy0) / wh,
            ]
            .map(|v| v as f32),
        );
    }
    (out_l, out_b)
}

/// The pixels of `win` out of a row-major RGB8 image of width `width`.
#[must_use]
pub fn crop_rgb(rgb: &[u8], width: usize, win: &Window) -> Vec<u8> {
    crop_plane(rgb, width, 3, win)
}

/// The pixels of `win` out of row-major `data` of `channels` values a pixel and `width` pixels a
/// row (RGB, depth, an id buffer); empty in, empty out (a frame without that plane).
#[must_use]
pub fn crop_plane<T: Copy>(data: &[T], width: usize, channels: usize, win: &Window) -> Vec<T> {
    if data.is_empty() {
        return Vec::new();
    }
    let mut out = Vec::with_capacity(win.width * win.height * channels);
    for y in win.y0..win.y0 + win.height {
        let a = (y * width + win.x0) * channels;
        out.extend_from_slice(&data[a..a + win.width * channels]);
    }
    out
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// `[x0, y0, x1, y1]` px of a 640 × 480 image → normalised `(cx, cy, w, h)`.
    fn norm(b: [f64; 4]) -> [f32; 4] {
        [
            (b[0] + b[2]) / 2.0 / 640.0,
            (b[1] + b[3]) / 2.0 / 480.0,
            (b[2] - b[0]) / 640.0,
            (b[3] - b[1]) / 480.0,
        ]
        .map(|v| v as f32)
    }

    #[test]
    fn window_sizes_follow_the_scale_and_fit_the_image() {
        let c = CropConfig::default();
        assert_eq!(window_size(&c, 1.0, (640, 480)), (320, 240));
        assert_eq!(window_size(&c, 1.25, (640, 480)), (256, 192));
        assert_eq!(window_size(&c, 0.5, (640, 480)), (640, 480));
        // a scale below what fits is raised: never a window larger than the image
        assert_eq!(window_size(&c, 0.1, (640, 480)), (640, 480));
        // aspect kept by the raised scale: 400 × 480 image, s ≥ 320/400 = 0.8
        assert_eq!(window_size(&c, 0.5, (400, 480)), (400, 300));
    }

    #[test]
    fn boxes_are_clipped_renormalised_and_dropped_exactly() {
        let win = Window {
            x0: 100,
            y0: 50,
            width: 200,
            height: 100,
        };
        let boxes = [
            norm([120.0, 60.0, 160.0, 100.0]), // inside
            norm([80.0, 60.0, 120.0, 100.0]),  // half outside on the left: 0.5 visible
            norm([70.0, 60.0, 110.0, 100.0]),  // a quarter visible: dropped at 0.4
            norm([400.0, 60.0, 440.0, 100.0]), // outside
        ];
        let (l, b) = crop_targets(&[0, 1, 2, 3], &boxes, (640, 480), &win, 0.4);
        assert_eq!(l, vec![0, 1]);
        let close = |a: [f32; 4], e: [f64; 4]| {
            for (x, y) in a.iter().zip(e) {
                assert!((f64::from(*x) - y).abs() < 1e-6, "{a:?} vs {e:?}");
            }
        };
        // [120,160)×[60,100) in the window: [20,60)×[10,50) of 200 × 100
        close(
            b[0],
            [40.0 / 200.0, 30.0 / 100.0, 40.0 / 200.0, 40.0 / 100.0],
        );
        // clipped to [100,120)×[60,100): [0,20)×[10,50)
        close(
            b[1],
            [10.0 / 200.0, 30.0 / 100.0, 20.0 / 200.0, 40.0 / 100.0],
        );
        // at min_visible 0.2 the quarter-visible box stays, clipped to [0,10)
        let (l, b) = crop_targets(&[0, 1, 2, 3], &boxes, (640, 480), &win, 0.2);
        assert_eq!(l, vec![0, 1, 2]);
        close(
            b[2],
            [5.0 / 200.0, 30.0 / 100.0, 10.0 / 200.0, 40.0 / 100.0],
        );
    }

    #[test]
    fn the_whole_image_as_window_keeps_every_box() {
        let win = Window {
            x0: 0,
            y0: 0,
            width: 640,
            height: 480,
        };
        let boxes = [
            norm([0.0, 0.0, 640.0, 480.0]),
            norm([10.0, 20.0, 30.0, 60.0]),
        ];
        let (l, b) = crop_targets(&[4, 5], &boxes, (640, 480), &win, 1.0);
        assert_eq!(l, vec![4, 5]);
        for (x, y) in b.iter().zip(&boxes) {
            for k in 0..4 {
                assert!((x[k] - y[k]).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn centred_windows_contain_their_object_and_stay_inside() {
        let c = CropConfig {
            centre_prob: 1.0,
            ..CropConfig::default()
        };
        let b = norm([600.0, 440.0, 620.0, 470.0]);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..200 {
            let w = draw_window(&c, (640, 480), &[b], &mut rng);
            assert!(w.x0 + w.width <= 640 && w.y0 + w.height <= 480);
            // the object's centre (610, 455) lies in the window
            assert!(w.x0 <= 610 && 610 < w.x0 + w.width, "{w:?}");
            assert!(w.y0 <= 455 && 455 < w.y0 + w.height, "{w:?}");
            let (l, _) = crop_targets(&[0], &[b], (640, 480), &w, 0.4);
            assert_eq!(l.len(), 1);
        }
    }

    #[test]
    fn crop_rgb_takes_the_window_rows() {
        // 4 × 3 image, pixel value = 10·y + x in every channel
        let rgb: Vec<u8> = (0..12u8).flat_map(|i| [10 * (i / 4) + i % 4; 3]).collect();
        let win = Window {
            x0: 1,
            y0: 1,
            width: 2,
            height: 2,
        };
        let c = crop_rgb(&rgb, 4, &win);
        assert_eq!(c, [11, 11, 11, 12, 12, 12, 21, 21, 21, 22, 22, 22]);
    }

    #[test]
    fn bad_settings_are_refused() {
        for c in [
            CropConfig {
                size: [0, 240],
                ..CropConfig::default()
            },
            CropConfig {
                scale: [1.0, 0.5],
                ..CropConfig::default()
            },
            CropConfig {
                min_visible: 0.0,
                ..CropConfig::default()
            },
            CropConfig {
                centre_prob: f64::NAN,
                ..CropConfig::default()
            },
        ] {
            assert!(c.validate().is_err(), "{c:?}");
        }
        assert!(CropConfig::default().validate().is_ok());
    }
}
