//! Tabletop segmentation in image space: the object a coarse box points at, cut out of a depth
//! image by removing the surface it stands on and splitting what is left at depth edges.
//!
//! This is the tabletop pipeline of PCL and ROS's `tabletop_object_detector` (Rusu et al.,
//! "Close-range scene segmentation and reconstruction of 3D point cloud maps for mobile
//! manipulation", IROS 2009: a RANSAC plane, then Euclidean clusters above it), done on the
//! depth image instead of a point cloud. It needs no intrinsics: a plane `n·X = d` seen by a
//! pinhole camera, `X = z K⁻¹ p` with `p = (u, v, 1)`, has
//!
//! ```text
//! z · n·K⁻¹p = d   ⇒   1/z = ρ(u, v) = a u + b v + c,
//! ```
//!
//! inverse depth affine in the pixel coordinates. A pixel of depth `z` lies on the plane when
//! `z ρ(u, v) = 1`, in front of it (between it and the camera) when `z ρ < 1`, behind it when
//! `z ρ > 1`; `1 − z ρ` is the pixel's distance in front of the plane along its ray over the
//! plane's depth there, so the tolerances below are relative and hold at any range.
//!
//! [`segment_box`] runs these stages on a `width × height` depth image (camera-frame `z` in
//! metres, non-finite where nothing is seen; pixel `(i, j)` has its centre at `(i + ½, j + ½)`
//! and spans `[i, i + 1) × [j, j + 1)`, the convention of [`crate::pinhole`]):
//! 1. **window**: the prior box grown by `reach` times its size on each side, inside the image;
//! 2. **support**: RANSAC over the window's ring (the pixels outside the prior box grown by
//!    `ring_margin`) for the affine `ρ` with the most inliers `|1 − z ρ| ≤ plane_tol`, then a
//!    least-squares fit of `ρ` to those inliers; no support when under `min_support` of the
//!    ring agrees;
//! 3. **foreground**: the window's pixels with finite depth at least `height_tol` in front of
//!    the support (`z ρ < 1 − height_tol`; every finite pixel without a support);
//! 4. **objects**: 4-connected foreground components, neighbours joined when their depths differ
//!    by at most `edge_tol` times the nearer one;
//! 5. **pick**: the component whose bounding box overlaps the prior box most (intersection over
//!    union, at least `min_iou`) and does not run into the window's edge inside the image.
//!
//! The result is the component's box in the same half-open pixel convention, `[x₀, y₀, x₁ + 1,
//! y₁ + 1]` for pixel columns `x₀…x₁` and rows `y₀…y₁`: exactly the box of the object's visible
//! pixels wherever its silhouette stands `height_tol` off the support and off its neighbours.
//! A learned detector's box is a few pixels off the object's extent by a bias that changes with
//! the view; this box is not (`crates/run`'s refinement stage, and `docs/results/closed-loop.md`).
//!
//! Written by hand: the image-space form needs a plane fit, a flood fill and a box, a few dozen
//! lines that no image crate offers as one piece over a float depth buffer.

use serde::{Deserialize, Serialize};

/// Tolerances of [`segment_box`] (module doc). Defaults suit a noise-free depth image at
/// 0.3-3 m; with depth noise σ at range z, `plane_tol` and `height_tol` want ≥ 3σ/z.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SegmentConfig {
    /// The window grows the prior box by this times its size on each side. Default 0.5.
    pub reach: f64,
    /// The ring leaves out the prior box grown by this times its size on each side. Default
    /// 0.1.
    pub ring_margin: f64,
    /// A ring pixel is on the support when `|1 − z ρ| ≤ plane_tol`. Default 0.002.
    pub plane_tol: f64,
    /// A pixel is foreground when `z ρ < 1 − height_tol`. Default 0.005 (at 0.5 m and a view
    /// 30° above the support, the object's lowest 1.3 mm are taken for the support).
    pub height_tol: f64,
    /// Neighbours belong to one object when their depths differ by at most this times the
    /// nearer one. Default 0.02.
    pub edge_tol: f64,
    /// The smallest fraction of the ring's valid pixels that makes a support. Default 0.2.
    pub min_support: f64,
    /// The smallest overlap (IoU) of the picked object's box with the prior box. Default 0.3.
    pub min_iou: f64,
    /// RANSAC hypotheses. Default 64.
    pub iterations: usize,
}

impl Default for SegmentConfig {
    fn default() -> Self {
        Self {
            reach: 0.5,
            ring_margin: 0.1,
            plane_tol: 0.002,
            height_tol: 0.005,
            edge_tol: 0.02,
            min_support: 0.2,
            min_iou: 0.3,
            iterations: 64,
        }
    }
}

impl SegmentConfig {
    /// Whether every tolerance is finite and in range (`None`), or what is wrong.
    #[must_use]
    pub fn problem(&self) -> Option<String> {
        let unit = |v: f64| v.is_finite() && (0.0..=1.0).contains(&v);
        let pos = |v: f64| v.is_finite() && v >= 0.0;
        if !(pos(self.reach) && pos(self.ring_margin) && self.ring_margin <= self.reach) {
            return Some(format!(
                "reach {} and ring_margin {} must be finite, ≥ 0, ring_margin ≤ reach",
                self.reach, self.ring_margin
            ));
        }
        let tols = [self.plane_tol, self.height_tol, self.edge_tol];
        if !tols.iter().all(|&t| unit(t) && t > 0.0) {
            return Some(format!(
                "plane_tol, height_tol and edge_tol {tols:?} must lie in (0, 1]"
            ));
        }
        if !(unit(self.min_support) && unit(self.min_iou)) || self.iterations == 0 {
            return Some(format!(
                "min_support {} and min_iou {} must lie in [0, 1], iterations {} ≥ 1",
                self.min_support, self.min_iou, self.iterations
            ));
        }
        None
    }
}

/// The object [`segment_box`] found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// `[x₀, y₀, x₁ + 1, y₁ + 1]` of its pixels (px, module doc).
    pub box_px: [f64; 4],
    /// Its pixels.
    pub pixels: usize,
    /// Median depth of its pixels (m).
    pub depth: f64,
    /// Whether a support plane was found (else every finite pixel was foreground).
    pub supported: bool,
}

/// Inverse depth `ρ(u, v) = a u + b v + c` of a plane (module doc).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Plane([f64; 3]);

impl Plane {
    fn rho(&self, u: f64, v: f64) -> f64 {
        self.0[0] * u + self.0[1] * v + self.0[2]
    }

    /// `1 − z ρ(u, v)`: > 0 in front of the plane.
    fn front(&self, u: f64, v: f64, z: f64) -> f64 {
        1.0 - z * self.rho(u, v)
    }

    /// The plane through three `(u, v, 1/z)` points, if they are not collinear.
    fn through(p: [[f64; 3]; 3]) -> Option<Self> {
        least_squares(&p)
    }
}

/// The least-squares `(a, b, c)` of `w = a u + b v + c` over `(u, v, w)` points.
fn least_squares(pts: &[[f64; 3]]) -> Option<Plane> {
    let n = pts.len() as f64;
    if pts.len() < 3 {
        return None;
    }
    // centred normal equations: better conditioned at pixel scales
    let (mu, mv, mw) = pts.iter().fold((0.0, 0.0, 0.0), |(a, b, c), p| {
        (a + p[0] / n, b + p[1] / n, c + p[2] / n)
    });
    let (mut suu, mut suv, mut svv, mut suw, mut svw) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for p in pts {
        let (u, v, w) = (p[0] - mu, p[1] - mv, p[2] - mw);
        suu += u * u;
        suv += u * v;
        svv += v * v;
        suw += u * w;
        svw += v * w;
    }
    let det = suu * svv - suv * suv;
    if !(det.is_finite() && det > 1e-9 * (suu * svv).max(f64::MIN_POSITIVE)) {
        return None;
    }
    let a = (suw * svv - svw * suv) / det;
    let b = (svw * suu - suw * suv) / det;
    Some(Plane([a, b, mw - a * mu - b * mv]))
}

/// A rectangle of pixels `x0..x1 × y0..y1` (half-open, integer).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Rect {
    x0: usize,
    y0: usize,
    x1: usize,
    y1: usize,
}

impl Rect {
    /// `b` grown by `k` times its size on each side, rounded outwards, inside `w × h`.
    fn grown(b: &[f64; 4], k: f64, w: usize, h: usize) -> Self {
        let (gw, gh) = ((b[2] - b[0]) * k, (b[3] - b[1]) * k);
        let clamp = |x: f64, n: usize| (x.max(0.0) as usize).min(n);
        Self {
            x0: clamp((b[0] - gw).floor(), w),
            y0: clamp((b[1] - gh).floor(), h),
            x1: clamp((b[2] + gw).ceil(), w),
            y1: clamp((b[3] + gh).ceil(), h),
        }
    }

    fn contains(&self, x: usize, y: usize) -> bool {
        (self.x0..self.x1).contains(&x) && (self.y0..self.y1).contains(&y)
    }
}

/// SplitMix64: the RANSAC's sample stream, fixed so that a frame always gives the same box.
fn splitmix(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The support plane of the ring of `win` around `inner` (stage 2), or `None`.
fn support(
    depth: &[f32],
    width: usize,
    win: &Rect,
    inner: &Rect,
    cfg: &SegmentConfig,
) -> Option<Plane> {
    let area = (win.x1 - win.x0) * (win.y1 - win.y0);
    // at most ~4,000 ring samples on a regular stride
    let stride = ((area as f64 / 4000.0).sqrt().floor() as usize).max(1);
    let mut ring = Vec::new();
    for y in (win.y0..win.y1).step_by(stride) {
        for x in (win.x0..win.x1).step_by(stride) {
            let z = f64::from(depth[y * width + x]);
            if !inner.contains(x, y) && z.is_finite() && z > 0.0 {
                ring.push([x as f64 + 0.5, y as f64 + 0.5, z]);
            }
        }
    }
    if ring.len() < 3 {
        return None;
    }
    let inliers = |p: &Plane| {
        ring.iter()
            .filter(|q| p.front(q[0], q[1], q[2]).abs() <= cfg.plane_tol)
            .count()
    };
    let mut state = (area as u64) ^ ((win.x0 as u64) << 20) ^ ((win.y0 as u64) << 40);
    let mut best: Option<(usize, Plane)> = None;
    for _ in 0..cfg.iterations {
        let mut pick = || {
            let q = ring[(splitmix(&mut state) % ring.len() as u64) as usize];
            [q[0], q[1], 1.0 / q[2]]
        };
        let Some(p) = Plane::through([pick(), pick(), pick()]) else {
            continue;
        };
        let n = inliers(&p);
        if best.is_none_or(|(m, _)| n > m) {
            best = Some((n, p));
        }
    }
    let (n, p) = best?;
    if (n as f64) < cfg.min_support * ring.len() as f64 || n < 3 {
        return None;
    }
    let fit: Vec<[f64; 3]> = ring
        .iter()
        .filter(|q| p.front(q[0], q[1], q[2]).abs() <= cfg.plane_tol)
        .map(|q| [q[0], q[1], 1.0 / q[2]])
        .collect();
    least_squares(&fit).or(Some(p))
}

/// The object `prior` points at in `depth` (module doc), or `None` when no component
/// qualifies. `depth` is `width × height`, row-major; `prior` is `[u0, v0, u1, v1]` (px).
#[must_use]
pub fn segment_box(
    depth: &[f32],
    width: usize,
    height: usize,
    prior: &[f64; 4],
    cfg: &SegmentConfig,
) -> Option<Segment> {
    let [u0, v0, u1, v1] = *prior;
    if depth.len() < width * height || !prior.iter().all(|v| v.is_finite()) || u1 <= u0 || v1 <= v0
    {
        return None;
    }
    let win = Rect::grown(prior, cfg.reach, width, height);
    let inner = Rect::grown(prior, cfg.ring_margin, width, height);
    if win.x1 <= win.x0 || win.y1 <= win.y0 {
        return None;
    }
    let plane = support(depth, width, &win, &inner, cfg);
    let (ww, wh) = (win.x1 - win.x0, win.y1 - win.y0);
    // stage 3: foreground depth per window pixel (NaN where not foreground)
    let mut fg = vec![f32::NAN; ww * wh];
    for y in 0..wh {
        for x in 0..ww {
            let z = depth[(y + win.y0) * width + x + win.x0];
            let zf = f64::from(z);
            let front = plane.is_none_or(|p| {
                let (u, v) = ((x + win.x0) as f64 + 0.5, (y + win.y0) as f64 + 0.5);
                p.front(u, v, zf) > cfg.height_tol
            });
            if zf.is_finite() && zf > 0.0 && front {
                fg[y * ww + x] = z;
            }
        }
    }
    // stage 4: components joined across small depth steps, by flood fill
    let (labels, comps) = components(&fg, ww, wh, cfg.edge_tol);
    pick(&labels, &comps, &fg, &win, (width, height), prior, cfg).map(|(box_px, pixels, depth)| {
        Segment {
            box_px,
            pixels,
            depth,
            supported: plane.is_some(),
        }
    })
}

/// The 4-connected components of the finite pixels of `fg` (`ww × wh`), neighbours joined when
/// their depths differ by at most `edge_tol` times the nearer one: each pixel's label (0: not
/// foreground, `k + 1`: component `k`) and each component's `[x0, y0, x1, y1, pixels]`.
fn components(fg: &[f32], ww: usize, wh: usize, edge_tol: f64) -> (Vec<u32>, Vec<[usize; 5]>) {
    let joined = |a: f32, b: f32| {
        b.is_finite() && f64::from((a - b).abs()) <= edge_tol * f64::from(a.min(b))
    };
    let mut labels = vec![0u32; fg.len()];
    let mut comps: Vec<[usize; 5]> = Vec::new();
    let mut stack = Vec::new();
    for start in 0..fg.len() {
        if labels[start] != 0 || !fg[start].is_finite() {
            continue;
        }
        let label = comps.len() as u32 + 1;
        let (sx, sy) = (start % ww, start / ww);
        let mut e = [sx, sy, sx, sy, 0];
        labels[start] = label;
        stack.push(start);
        while let Some(i) = stack.pop() {
            let (x, y) = (i % ww, i / ww);
            e[0] = e[0].min(x);
            e[1] = e[1].min(y);
            e[2] = e[2].max(x);
            e[3] = e[3].max(y);
            e[4] += 1;
            let z = fg[i];
            let mut visit = |j: usize| {
                if labels[j] == 0 && joined(z, fg[j]) {
                    labels[j] = label;
                    stack.push(j);
                }
            };
            if x > 0 {
                visit(i - 1);
            }
            if x + 1 < ww {
                visit(i + 1);
            }
            if y > 0 {
                visit(i - ww);
            }
            if y + 1 < wh {
                visit(i + ww);
            }
        }
        comps.push(e);
    }
    (labels, comps)
}

/// Stage 5: the component that best overlaps `prior`: its box, pixels and median depth.
fn pick(
    labels: &[u32],
    comps: &[[usize; 5]],
    fg: &[f32],
    win: &Rect,
    frame: (usize, usize),
    prior: &[f64; 4],
    cfg: &SegmentConfig,
) -> Option<([f64; 4], usize, f64)> {
    let (ww, wh) = (win.x1 - win.x0, win.y1 - win.y0);
    let (fw, fh) = frame;
    let frame_box = |e: &[usize; 5]| {
        [
            (e[0] + win.x0) as f64,
            (e[1] + win.y0) as f64,
            (e[2] + win.x0 + 1) as f64,
            (e[3] + win.y0 + 1) as f64,
        ]
    };
    // running into the window's edge where the image goes on: the object is cut by the window
    let cut = |e: &[usize; 5]| {
        (e[0] == 0 && win.x0 > 0)
            || (e[1] == 0 && win.y0 > 0)
            || (e[2] + 1 == ww && win.x1 < fw)
            || (e[3] + 1 == wh && win.y1 < fh)
    };
    let (k, e, _) = comps
        .iter()
        .enumerate()
        .filter(|(_, e)| !cut(e))
        .map(|(k, e)| (k, *e, box_iou(&frame_box(e), prior)))
        .filter(|(_, _, o)| *o >= cfg.min_iou)
        .max_by(|a, b| a.2.total_cmp(&b.2).then(b.0.cmp(&a.0)))?;
    let label = k as u32 + 1;
    let mut zs: Vec<f32> = labels
        .iter()
        .zip(fg)
        .filter(|(l, _)| **l == label)
        .map(|(_, z)| *z)
        .collect();
    let mid = zs.len() / 2;
    let (_, m, _) = zs.select_nth_unstable_by(mid, f32::total_cmp);
    Some((frame_box(&e), e[4], f64::from(*m)))
}

/// Intersection over union of two `[u0, v0, u1, v1]` boxes (continuous coordinates; 0 when
/// both are empty).
#[must_use]
pub fn box_iou(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    let w = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let h = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = w * h;
    let area = |r: &[f64; 4]| (r[2] - r[0]).max(0.0) * (r[3] - r[1]).max(0.0);
    let union = area(a) + area(b) - inter;
    if union > 0.0 { inter / union } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tilted floor `1/z = a u + b v + c` with a box-shaped object standing `lift` in front of
    /// it over columns `x0..x1`, rows `y0..y1`, and a second object far behind it elsewhere.
    fn scene(w: usize, h: usize, obj: [usize; 4], lift: f32) -> Vec<f32> {
        let plane = Plane([2e-4, 1.5e-3, 1.2]);
        let mut d = vec![0.0f32; w * h];
        for y in 0..h {
            for x in 0..w {
                let z = 1.0 / plane.rho(x as f64 + 0.5, y as f64 + 0.5);
                d[y * w + x] = z as f32;
            }
        }
        for y in obj[1]..obj[3] {
            for x in obj[0]..obj[2] {
                // a slanted face: depth varies smoothly inside the object
                d[y * w + x] = (d[y * w + x] - lift) + 1e-4 * (x - obj[0]) as f32;
            }
        }
        d
    }

    #[test]
    fn inverse_depth_is_affine_for_a_plane() {
        // the plane z = 2 - 0.5 Y seen by f = 500, c = (320, 240): 1/z affine in (u, v)
        let (f, cx, cy) = (500.0, 320.0, 240.0);
        let mut pts = Vec::new();
        for (u, v) in [(10.0, 20.0), (600.0, 50.0), (300.0, 400.0), (100.0, 300.0)] {
            // ray (xn, yn, 1) z: z = 2 - 0.5 yn z ⇒ z = 2 / (1 + 0.5 yn)
            let (_xn, yn) = ((u - cx) / f, (v - cy) / f);
            let z: f64 = 2.0 / (1.0 + 0.5 * yn);
            pts.push([u, v, 1.0 / z]);
        }
        let p = least_squares(&pts[..3]).unwrap();
        let q = pts[3];
        assert!((p.rho(q[0], q[1]) - q[2]).abs() < 1e-12);
    }

    #[test]
    fn the_object_box_is_exact_from_a_loose_prior() {
        let (w, h) = (160, 120);
        let obj = [50, 30, 81, 91]; // columns 50..=80, rows 30..=90
        let d = scene(w, h, obj, 0.05);
        let prior = [46.3, 36.9, 77.2, 95.5]; // a few px off on every edge
        let s = segment_box(&d, w, h, &prior, &SegmentConfig::default()).unwrap();
        assert_eq!(s.box_px, [50.0, 30.0, 81.0, 91.0]);
        assert_eq!(s.pixels, 31 * 61);
        assert!(s.supported);
    }

    #[test]
    fn a_neighbour_behind_is_split_off_at_its_depth_edge() {
        let (w, h) = (160, 120);
        let obj = [50, 30, 81, 91];
        let mut d = scene(w, h, obj, 0.05);
        // a neighbour touching the object's right side: 2 cm in front of the floor, 3 cm behind
        // the object
        for y in 10..100 {
            for x in 81..110 {
                d[y * w + x] -= 0.02;
            }
        }
        let prior = [48.0, 28.0, 84.0, 93.0];
        let s = segment_box(&d, w, h, &prior, &SegmentConfig::default()).unwrap();
        assert_eq!(s.box_px, [50.0, 30.0, 81.0, 91.0]);
    }

    #[test]
    fn nothing_qualifies_when_the_prior_misses_or_the_input_is_bad() {
        let (w, h) = (160, 120);
        let d = scene(w, h, [50, 30, 81, 91], 0.05);
        let cfg = SegmentConfig::default();
        // a prior on bare floor
        assert!(segment_box(&d, w, h, &[110.0, 10.0, 140.0, 40.0], &cfg).is_none());
        // non-finite, empty, and short buffers
        assert!(segment_box(&d, w, h, &[f64::NAN, 0.0, 10.0, 10.0], &cfg).is_none());
        assert!(segment_box(&d, w, h, &[60.0, 40.0, 60.0, 50.0], &cfg).is_none());
        assert!(segment_box(&d[..100], w, h, &[50.0, 30.0, 80.0, 90.0], &cfg).is_none());
        // an object that runs out of the window (prior far too small) is not cut to it
        assert!(segment_box(&d, w, h, &[60.0, 55.0, 66.0, 62.0], &cfg).is_none());
    }

    #[test]
    fn at_the_image_edge_the_object_is_cut_by_the_image() {
        let (w, h) = (160, 120);
        let d = scene(w, h, [0, 30, 31, 91], 0.05);
        let s = segment_box(
            &d,
            w,
            h,
            &[0.0, 33.0, 28.0, 88.0],
            &SegmentConfig::default(),
        )
        .unwrap();
        assert_eq!(s.box_px, [0.0, 30.0, 31.0, 91.0]);
    }

    #[test]
    fn without_a_support_a_floating_object_is_still_found() {
        let (w, h) = (100, 80);
        let mut d = vec![f32::INFINITY; w * h];
        for y in 20..50 {
            for x in 30..60 {
                d[y * w + x] = 0.8;
            }
        }
        let s = segment_box(
            &d,
            w,
            h,
            &[28.0, 22.0, 58.0, 51.0],
            &SegmentConfig::default(),
        )
        .unwrap();
        assert_eq!(s.box_px, [30.0, 20.0, 60.0, 50.0]);
        assert!(!s.supported);
        assert_eq!(s.depth, f64::from(0.8f32));
    }

    #[test]
    fn bad_tolerances_are_named() {
        let mut c = SegmentConfig::default();
        assert!(c.problem().is_none());
        c.edge_tol = f64::NAN;
        assert!(c.problem().unwrap().contains("edge_tol"));
        c = SegmentConfig {
            ring_margin: 2.0,
            ..SegmentConfig::default()
        };
        assert!(c.problem().unwrap().contains("ring_margin"));
        c = SegmentConfig {
            iterations: 0,
            ..SegmentConfig::default()
        };
        assert!(c.problem().is_some());
    }
}
