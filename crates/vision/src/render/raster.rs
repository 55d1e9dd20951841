//! The rasteriser proper (steps 1–4 of the [module docs](super)): vertices to the camera frame,
//! back-face culling, near-plane clipping, projection, binning into bands of [`BAND`] rows, and
//! the per-band depth raster with exact `1/Z` interpolation; then the shading pass of
//! [`super::shading`].

use super::shading::{Shade, to_rgb};
use super::{Albedo, Clip, Frame, Instance, Lighting, Mesh};
use crate::pinhole::Intrinsics;
use rayon::prelude::*;
use vservo_robot::math::{Pose, Vec3};

/// Rows per parallel band.
pub const BAND: usize = 16;

/// A triangle in screen space, attributes premultiplied by `w = 1/Z`.
#[derive(Debug, Clone, Copy)]
pub(super) struct ScreenTri {
    /// Edge functions scaled by 1/area: `λ_k = es[k]·(x, y, 1)`.
    pub(super) es: [[f64; 3]; 3],
    pub(super) w: [f64; 3],
    pub(super) n: [[f64; 3]; 3],
    pub(super) uv: [[f64; 2]; 3],
    pub(super) inst: u32,
    pub(super) bbox: [usize; 4],
    /// The camera-facing normal when all three vertex normals agree (planar faces).
    pub(super) flat_normal: Option<Vec3>,
    /// Lighting factor of a flat triangle, and its colour when the albedo is uniform.
    pub(super) flat_light: f64,
    pub(super) flat_rgb: Option<[u8; 3]>,
}

/// A camera-frame vertex with its attributes.
#[derive(Debug, Clone, Copy)]
struct ClipVert {
    p: Vec3,
    n: Vec3,
    uv: [f64; 2],
}

impl ClipVert {
    fn lerp(&self, o: &ClipVert, t: f64) -> ClipVert {
        ClipVert {
            p: self.p + (o.p - self.p) * t,
            n: self.n + (o.n - self.n) * t,
            uv: [
                self.uv[0] + (o.uv[0] - self.uv[0]) * t,
                self.uv[1] + (o.uv[1] - self.uv[1]) * t,
            ],
        }
    }
}

/// The rasteriser, with scratch buffers reused across frames.
#[derive(Debug, Default)]
pub struct Renderer {
    tri_of: Vec<u32>,
    verts: Vec<ClipVert>,
    tris: Vec<ScreenTri>,
    bins: Vec<Vec<u32>>,
}

impl Renderer {
    /// A renderer with empty scratch buffers.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// Renders `scene` seen from the camera at `w_m_c` (optical axis +z, x right, y down) into
    /// `frame`, which must have the camera's size.
    pub fn render(
        &mut self,
        intrinsics: &Intrinsics,
        w_m_c: &Pose,
        clip: Clip,
        scene: &[Instance<'_>],
        lighting: &Lighting,
        frame: &mut Frame,
    ) {
        let (width, height) = (intrinsics.width_px as usize, intrinsics.height_px as usize);
        if frame.width != width || frame.height != height {
            *frame = Frame::new(intrinsics);
        }
        let c_m_w = w_m_c.inverse();
        self.tris.clear();
        for (k, inst) in scene.iter().enumerate() {
            self.setup_instance(
                intrinsics,
                &(c_m_w * inst.w_m_o),
                clip.near,
                k as u32,
                inst.mesh,
            );
        }
        let shade = Shade {
            ray: [
                intrinsics.cx_px,
                intrinsics.cy_px,
                1.0 / intrinsics.fx_px,
                1.0 / intrinsics.fy_px,
            ],
            ambient: lighting.ambient,
            lights: lighting
                .lights
                .iter()
                .map(|l| {
                    let d = c_m_w.rotation * Vec3::from(l.direction);
                    (d.try_normalize(1e-12).unwrap_or_else(Vec3::z), l.intensity)
                })
                .collect(),
            background: lighting.background,
        };
        for t in &mut self.tris {
            if let Some(n) = t.flat_normal {
                t.flat_light = shade.light(&n);
                if let Albedo::Color(c) = scene[t.inst as usize].albedo {
                    t.flat_rgb = Some(to_rgb(*c, t.flat_light));
                }
            }
        }
        let bands = height.div_ceil(BAND);
        self.bins.resize_with(bands, Vec::new);
        for b in &mut self.bins {
            b.clear();
        }
        for (i, t) in self.tris.iter().enumerate() {
            for b in t.bbox[2] / BAND..=(t.bbox[3] / BAND).min(bands - 1) {
                self.bins[b].push(i as u32);
            }
        }
        let tris = &self.tris;
        let bins = &self.bins;
        let far = clip.far;
        self.tri_of.resize(width * height, u32::MAX);
        frame
            .rgb
            .par_chunks_mut(BAND * width * 3)
            .zip(frame.depth.par_chunks_mut(BAND * width))
            .zip(frame.ids.par_chunks_mut(BAND * width))
            .zip(self.tri_of.par_chunks_mut(BAND * width))
            .enumerate()
            .for_each(|(b, (((rgb, depth), ids), tri_of))| {
                // Visibility first (depth and the nearest triangle per pixel), then one shading
                // per pixel: overdraw costs only the depth test.
                depth.fill(f32::INFINITY);
                tri_of.fill(u32::MAX);
                let y0 = b * BAND;
                let rows = depth.len() / width;
                for &ti in &bins[b] {
                    raster_depth(&tris[ti as usize], ti, width, y0, rows, far, depth, tri_of);
                }
                for (i, (&ti, px)) in tri_of.iter().zip(rgb.chunks_exact_mut(3)).enumerate() {
                    if ti == u32::MAX {
                        px.copy_from_slice(&shade.background);
                        ids[i] = 0;
                        continue;
                    }
                    let t = &tris[ti as usize];
                    let inst = &scene[t.inst as usize];
                    ids[i] = inst.id;
                    let (x, y) = ((i % width) as f64 + 0.5, (y0 + i / width) as f64 + 0.5);
                    shade_pixel(t, inst, &shade, x, y, f64::from(depth[i]), px);
                }
            });
    }

    fn setup_instance(
        &mut self,
        intr: &Intrinsics,
        c_m_o: &Pose,
        near: f64,
        inst: u32,
        mesh: &Mesh,
    ) {
        let r = c_m_o.rotation;
        self.verts.clear();
        self.verts
            .extend(mesh.positions.iter().enumerate().map(|(i, p)| {
                ClipVert {
                    p: c_m_o
                        .transform_point(&nalgebra::Point3::from(Vec3::from(*p)))
                        .coords,
                    n: r * Vec3::from(mesh.normals[i]),
                    uv: mesh.uvs.get(i).copied().unwrap_or([0.0, 0.0]),
                }
            }));
        for tri in &mesh.triangles {
            let v = tri.map(|i| self.verts[i as usize]);
            if mesh.closed {
                let n = (v[1].p - v[0].p).cross(&(v[2].p - v[0].p));
                if n.dot(&v[0].p) >= 0.0 {
                    continue;
                }
            }
            let inside = v.map(|x| x.p.z >= near);
            match inside.iter().filter(|&&b| b).count() {
                0 => {}
                3 => self.emit(intr, &v, inst),
                _ => {
                    // Sutherland–Hodgman against Z = near: at most a quad.
                    let mut poly: [ClipVert; 4] = [v[0]; 4];
                    let mut n = 0;
                    for k in 0..3 {
                        let (a, b) = (v[k], v[(k + 1) % 3]);
                        let (ia, ib) = (a.p.z >= near, b.p.z >= near);
                        if ia {
                            poly[n] = a;
                            n += 1;
                        }
                        if ia != ib {
                            poly[n] = a.lerp(&b, (near - a.p.z) / (b.p.z - a.p.z));
                            n += 1;
                        }
                    }
                    for k in 1..n - 1 {
                        self.emit(intr, &[poly[0], poly[k], poly[k + 1]], inst);
                    }
                }
            }
        }
    }

    fn emit(&mut self, intr: &Intrinsics, v: &[ClipVert; 3], inst: u32) {
        let (w, h) = (intr.width_px as f64, intr.height_px as f64);
        let mut p = [[0.0; 2]; 3];
        let mut ws = [0.0; 3];
        let mut n = [[0.0; 3]; 3];
        let mut uv = [[0.0; 2]; 3];
        for k in 0..3 {
            let iz = 1.0 / v[k].p.z;
            p[k] = [
                intr.cx_px + intr.fx_px * (v[k].p.x * iz),
                intr.cy_px + intr.fy_px * (v[k].p.y * iz),
            ];
            ws[k] = iz;
            n[k] = (v[k].n * iz).into();
            uv[k] = [v[k].uv[0] * iz, v[k].uv[1] * iz];
        }
        let (mut x0, mut x1, mut y0, mut y1) = (p[0][0], p[0][0], p[0][1], p[0][1]);
        for q in &p[1..] {
            x0 = x0.min(q[0]);
            x1 = x1.max(q[0]);
            y0 = y0.min(q[1]);
            y1 = y1.max(q[1]);
        }
        // Pixel i is sampled at i + ½: the covered columns are ⌈x0 − ½⌉ … ⌊x1 − ½⌋.
        if x1 < 0.5
            || y1 < 0.5
            || x0 > w - 0.5
            || y0 > h - 0.5
            || !(x0.is_finite() && y0.is_finite() && x1.is_finite() && y1.is_finite())
        {
            return;
        }
        let cx0 = (x0 - 0.5).ceil().max(0.0) as usize;
        let cy0 = (y0 - 0.5).ceil().max(0.0) as usize;
        let cx1 = ((x1 - 0.5).floor().min(w - 1.0)) as isize;
        let cy1 = ((y1 - 0.5).floor().min(h - 1.0)) as isize;
        if cx1 < cx0 as isize || cy1 < cy0 as isize {
            return;
        }
        let Some(es) = edges(&p) else { return };
        let flat_normal = ((v[0].n - v[1].n).norm_squared() < 1e-18
            && (v[0].n - v[2].n).norm_squared() < 1e-18)
            .then(|| v[0].n.try_normalize(1e-300))
            .flatten()
            .map(|n| if n.dot(&v[0].p) > 0.0 { -n } else { n });
        self.tris.push(ScreenTri {
            es,
            w: ws,
            n,
            uv,
            inst,
            bbox: [cx0, cx1 as usize, cy0, cy1 as usize],
            flat_normal,
            flat_light: 0.0,
            flat_rgb: None,
        });
    }
}

/// Edge functions of a screen triangle, scaled by 1/area: `λ_k(x, y) = A_k x + B_k y + C_k`.
#[inline]
fn edges(p: &[[f64; 2]; 3]) -> Option<[[f64; 3]; 3]> {
    let [a, b, c] = *p;
    let area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
    if area == 0.0 || !area.is_finite() {
        return None;
    }
    let inv = 1.0 / area;
    // Edge k is opposite vertex k.
    let edge = |p: [f64; 2], q: [f64; 2]| {
        [
            (p[1] - q[1]) * inv,
            (q[0] - p[0]) * inv,
            (p[0] * q[1] - p[1] * q[0]) * inv,
        ]
    };
    Some([edge(b, c), edge(c, a), edge(a, b)])
}

#[allow(clippy::too_many_arguments)]
#[inline]
fn raster_depth(
    t: &ScreenTri,
    ti: u32,
    width: usize,
    y0: usize,
    rows: usize,
    far: f64,
    depth: &mut [f32],
    tri_of: &mut [u32],
) {
    let es = &t.es;
    let row_lo = t.bbox[2].max(y0);
    let row_hi = t.bbox[3].min(y0 + rows - 1);
    // 1/Z = Σ λ_k w_k is affine in x along a row: W(x) = W0 + x dW.
    let dw = es[0][0] * t.w[0] + es[1][0] * t.w[1] + es[2][0] * t.w[2];
    for y in row_lo..=row_hi {
        let py = y as f64 + 0.5;
        // The span of pixel centres x + ½ where every λ_k ≥ 0.
        let (mut lo, mut hi) = (t.bbox[0] as f64, t.bbox[1] as f64);
        for e in es {
            let c = e[1] * py + e[2];
            if e[0] > 0.0 {
                lo = lo.max((-c / e[0] - 0.5).ceil());
            } else if e[0] < 0.0 {
                hi = hi.min((-c / e[0] - 0.5).floor());
            } else if c < 0.0 {
                hi = -1.0;
            }
        }
        if hi < lo {
            continue;
        }
        let (lo, hi) = (lo as usize, hi as usize);
        let mut e0 = es.map(|[a, b, c]| a * (lo as f64 + 0.5) + b * py + c);
        let step = [es[0][0], es[1][0], es[2][0]];
        let mut w = e0[0] * t.w[0] + e0[1] * t.w[1] + e0[2] * t.w[2];
        let row = (y - y0) * width;
        for x in lo..=hi {
            // Re-check the edges: the span bounds are exact up to rounding.
            if e0[0] >= 0.0 && e0[1] >= 0.0 && e0[2] >= 0.0 {
                let z = 1.0 / w;
                let i = row + x;
                if (z as f32) < depth[i] && z <= far {
                    depth[i] = z as f32;
                    tri_of[i] = ti;
                }
            }
            e0[0] += step[0];
            e0[1] += step[1];
            e0[2] += step[2];
            w += dw;
        }
    }
}

/// Lambert + ambient shading of the surface of `t` seen at pixel centre `(x, y)`, depth `z`.
#[inline]
pub(super) fn shade_pixel(
    t: &ScreenTri,
    inst: &Instance<'_>,
    shade: &Shade,
    x: f64,
    y: f64,
    z: f64,
    out: &mut [u8],
) {
    if let Some(rgb) = t.flat_rgb {
        out.copy_from_slice(&rgb);
        return;
    }
    let e = t.es.map(|[ea, eb, ec]| ea * x + eb * y + ec);
    let albedo = match inst.albedo {
        Albedo::Color(c) => *c,
        Albedo::Texture { texture, scale } => {
            let u = (e[0] * t.uv[0][0] + e[1] * t.uv[1][0] + e[2] * t.uv[2][0]) * z;
            let v = (e[0] * t.uv[0][1] + e[1] * t.uv[1][1] + e[2] * t.uv[2][1]) * z;
            texture.sample(u * scale, v * scale)
        }
    };
    let light = if t.flat_normal.is_some() {
        t.flat_light
    } else {
        let n = (Vec3::from(t.n[0]) * e[0] + Vec3::from(t.n[1]) * e[1] + Vec3::from(t.n[2]) * e[2])
            .try_normalize(1e-300)
            .unwrap_or_else(Vec3::z);
        // Two-sided: shade the face the camera sees (normal against the pixel's ray).
        let ray = Vec3::new(
            (x - shade.ray[0]) * shade.ray[2],
            (y - shade.ray[1]) * shade.ray[3],
            1.0,
        );
        shade.light(&if n.dot(&ray) > 0.0 { -n } else { n })
    };
    out.copy_from_slice(&to_rgb(albedo, light));
}
