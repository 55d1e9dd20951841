//! A software rasteriser that forms the images the simulated cameras see: RGB8, metric depth
//! (f32) and an object-id buffer, exactly consistent with the pinhole model of [`crate::pinhole`].
//!
//! Pipeline, per frame:
//! 1. **Vertices** to the camera frame, `c_p = c_m_o · o_p` (in f64), normals rotated alike.
//! 2. **Triangles**: back faces of closed meshes culled (`n · c_p₀ ≥ 0`), then clipped against
//!    the near plane `Z = near` in the camera frame (Sutherland–Hodgman; attributes interpolate
//!    linearly there), and projected with the camera model `u = cx + fx·X/Z`, `v = cy + fy·Y/Z`.
//! 3. **Binning** of triangles into bands of [`BAND`] rows.
//! 4. **Raster**, bands in parallel (rayon): pixel `(i, j)` is sampled at its centre
//!    `(i + ½, j + ½)` (the pixel spans `[i, i+1) × [j, j+1)`, as in the camera model) with edge
//!    functions in f64; `1/Z` is affine in screen space for a planar triangle, so the depth written,
//!    `Z = 1 / Σ λ_k / Z_k`, is the exact camera-frame Z of the surface point on the pixel's ray,
//!    and attributes are perspective-correct: `a = Σ λ_k a_k / Z_k · Z`. A pixel is kept when it
//!    is nearer than the z-buffer and not beyond `far`.
//! 5. **Shading**: Lambert + ambient, `c = albedo · (ambient + Σ_l I_l · max(0, −n · d_l))`, with
//!    `d_l` a directional light's direction of travel; albedo from a colour or a texture (nearest
//!    texel, repeating).
//!
//! Hand-written because no crate rasterises to metric depth with exactly this camera model; there
//! is no allocation per pixel or per triangle: scratch buffers live in a reusable [`Renderer`].

use crate::pinhole::Intrinsics;
use rayon::prelude::*;
use std::sync::Arc;
use vservo_robot::math::{Pose, Vec3};

/// Rows per parallel band.
pub const BAND: usize = 16;

/// A triangle mesh in its object frame (m). Normals per vertex; uvs per vertex or none.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Mesh {
    /// Vertex positions (m).
    pub positions: Vec<[f64; 3]>,
    /// Unit vertex normals, one per position.
    pub normals: Vec<[f64; 3]>,
    /// Texture coordinates, one per position, or empty.
    pub uvs: Vec<[f64; 2]>,
    /// Counter-clockwise (seen from outside) vertex index triples.
    pub triangles: Vec<[u32; 3]>,
    /// Closed and consistently wound: back faces may be culled.
    pub closed: bool,
}

/// Why a mesh is unusable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum MeshError {
    /// A triangle refers to a vertex that does not exist.
    #[error("triangle {triangle} refers to vertex {index}, but the mesh has {vertices}")]
    IndexOutOfRange {
        /// The triangle.
        triangle: usize,
        /// The bad index.
        index: u32,
        /// Number of vertices.
        vertices: usize,
    },
    /// Normals or uvs do not match the positions.
    #[error("{what} has {got} entries for {vertices} vertices")]
    AttributeCount {
        /// Which attribute.
        what: &'static str,
        /// Its length.
        got: usize,
        /// Number of vertices.
        vertices: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("vertex {0} is not finite")]
    NonFinite(usize),
}

impl Mesh {
    /// Checks indices, attribute counts and finiteness.
    pub fn validate(&self) -> Result<(), MeshError> {
        let n = self.positions.len();
        if self.normals.len() != n {
            return Err(MeshError::AttributeCount {
                what: "normals",
                got: self.normals.len(),
                vertices: n,
            });
        }
        if !self.uvs.is_empty() && self.uvs.len() != n {
            return Err(MeshError::AttributeCount {
                what: "uvs",
                got: self.uvs.len(),
                vertices: n,
            });
        }
        if let Some(i) = self
            .positions
            .iter()
            .position(|p| !p.iter().all(|v| v.is_finite()))
        {
            return Err(MeshError::NonFinite(i));
        }
        for (t, tri) in self.triangles.iter().enumerate() {
            if let Some(&index) = tri.iter().find(|&&i| i as usize >= n) {
                return Err(MeshError::IndexOutOfRange {
                    triangle: t,
                    index,
                    vertices: n,
                });
            }
        }
        Ok(())
    }

    /// Fills in flat normals (each vertex gets the normal of the last triangle using it), for
    /// meshes loaded without normals.
    pub fn compute_normals(&mut self) {
        let mut normals = vec![[0.0; 3]; self.positions.len()];
        for tri in &self.triangles {
            let p = tri.map(|i| Vec3::from(self.positions[i as usize]));
            let n = (p[1] - p[0]).cross(&(p[2] - p[0]));
            for &i in tri {
                let acc = Vec3::from(normals[i as usize]) + n;
                normals[i as usize] = acc.into();
            }
        }
        for n in &mut normals {
            let v = Vec3::from(*n);
            let l = v.norm();
            *n = if l > 0.0 {
                (v / l).into()
            } else {
                [0.0, 0.0, 1.0]
            };
        }
        self.normals = normals;
    }

    fn push_quad(&mut self, corners: [Vec3; 4], normal: Vec3) {
        let base = self.positions.len() as u32;
        let uv = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
        for (c, t) in corners.iter().zip(uv) {
            self.positions.push((*c).into());
            self.normals.push(normal.into());
            self.uvs.push(t);
        }
        self.triangles.push([base, base + 1, base + 2]);
        self.triangles.push([base, base + 2, base + 3]);
    }

    /// A box of full sizes `(sx, sy, sz)` (m) centred on the origin.
    #[must_use]
    pub fn cuboid(sx: f64, sy: f64, sz: f64) -> Self {
        let h = Vec3::new(sx / 2.0, sy / 2.0, sz / 2.0);
        let mut m = Mesh {
            closed: true,
            ..Default::default()
        };
        // For each axis and sign: the face's normal and two in-plane axes (u × v = n).
        for axis in 0..3 {
            for sign in [1.0, -1.0] {
                let mut n = Vec3::zeros();
                n[axis] = sign;
                let mut u = Vec3::zeros();
                u[(axis + 1) % 3] = 1.0;
                let v = n.cross(&u);
                let c = n.component_mul(&h);
                let (du, dv) = (u.component_mul(&h), v.component_mul(&h));
                m.push_quad([c - du - dv, c + du - dv, c + du + dv, c - du + dv], n);
            }
        }
        m
    }

    /// A flat rectangle `sx × sy` (m) in the plane z = 0, facing +z, seen from both sides.
    #[must_use]
    pub fn plane(sx: f64, sy: f64) -> Self {
        let (a, b) = (sx / 2.0, sy / 2.0);
        let mut m = Mesh::default();
        m.push_quad(
            [
                Vec3::new(-a, -b, 0.0),
                Vec3::new(a, -b, 0.0),
                Vec3::new(a, b, 0.0),
                Vec3::new(-a, b, 0.0),
            ],
            Vec3::z(),
        );
        m
    }

    /// A closed cylinder of `radius` and `height` (m) about the z axis, z ∈ [−h/2, h/2].
    #[must_use]
    pub fn cylinder(radius: f64, height: f64, segments: usize) -> Self {
        let s = segments.max(3);
        let mut m = Mesh {
            closed: true,
            ..Default::default()
        };
        let hz = height / 2.0;
        for k in 0..=s {
            let a = std::f64::consts::TAU * k as f64 / s as f64;
            let (sn, cs) = a.sin_cos();
            for z in [-hz, hz] {
                m.positions.push([radius * cs, radius * sn, z]);
                m.normals.push([cs, sn, 0.0]);
                m.uvs
                    .push([k as f64 / s as f64, (z + hz) / height.max(1e-12)]);
            }
        }
        for k in 0..s as u32 {
            let (a, b, c, d) = (2 * k, 2 * k + 2, 2 * k + 3, 2 * k + 1);
            m.triangles.push([a, b, c]);
            m.triangles.push([a, c, d]);
        }
        for (z, nz) in [(hz, 1.0), (-hz, -1.0)] {
            let centre = m.positions.len() as u32;
            m.positions.push([0.0, 0.0, z]);
            m.normals.push([0.0, 0.0, nz]);
            m.uvs.push([0.5, 0.5]);
            for k in 0..=s {
                let a = std::f64::consts::TAU * k as f64 / s as f64;
                let (sn, cs) = a.sin_cos();
                m.positions.push([radius * cs, radius * sn, z]);
                m.normals.push([0.0, 0.0, nz]);
                m.uvs.push([0.5 + 0.5 * cs, 0.5 + 0.5 * sn]);
            }
            for k in 0..s as u32 {
                let (p, q) = (centre + 1 + k, centre + 2 + k);
                m.triangles.push(if nz > 0.0 {
                    [centre, p, q]
                } else {
                    [centre, q, p]
                });
            }
        }
        m
    }

    /// A UV sphere of `radius` (m) about the origin.
    #[must_use]
    pub fn sphere(radius: f64, rings: usize, segments: usize) -> Self {
        let (r, s) = (rings.max(2), segments.max(3));
        let mut m = Mesh {
            closed: true,
            ..Default::default()
        };
        for i in 0..=r {
            let th = std::f64::consts::PI * i as f64 / r as f64;
            for k in 0..=s {
                let ph = std::f64::consts::TAU * k as f64 / s as f64;
                let n = [th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()];
                m.positions.push(n.map(|v| v * radius));
                m.normals.push(n);
                m.uvs.push([k as f64 / s as f64, i as f64 / r as f64]);
            }
        }
        let w = s as u32 + 1;
        for i in 0..r as u32 {
            for k in 0..s as u32 {
                let (a, b, c, d) = (
                    i * w + k,
                    (i + 1) * w + k,
                    (i + 1) * w + k + 1,
                    i * w + k + 1,
                );
                if i != 0 {
                    m.triangles.push([a, b, d]);
                }
                if i + 1 != r as u32 {
                    m.triangles.push([b, c, d]);
                }
            }
        }
        m
    }
}

/// An RGB texture, linear values in [0, 1].
#[derive(Debug, Clone, PartialEq)]
pub struct Texture {
    /// Width (texels).
    pub width: usize,
    /// Height (texels).
    pub height: usize,
    /// Row-major texels, row 0 at v = 0.
    pub texels: Vec<[f32; 3]>,
}

impl Texture {
    /// A checkerboard of `n × n` squares of two colours.
    #[must_use]
    pub fn checker(n: usize, a: [f32; 3], b: [f32; 3]) -> Self {
        let n = n.max(1);
        let texels = (0..n * n)
            .map(|i| {
                if (i / n + i % n).is_multiple_of(2) {
                    a
                } else {
                    b
                }
            })
            .collect();
        Self {
            width: n,
            height: n,
            texels,
        }
    }

    #[inline]
    fn sample(&self, u: f64, v: f64) -> [f32; 3] {
        let x = ((u.rem_euclid(1.0)) * self.width as f64) as usize;
        let y = ((v.rem_euclid(1.0)) * self.height as f64) as usize;
        self.texels[y.min(self.height - 1) * self.width + x.min(self.width - 1)]
    }
}

/// Surface colour of an instance.
#[derive(Debug, Clone, PartialEq)]
pub enum Albedo {
    /// A uniform linear RGB colour in [0, 1].
    Color([f32; 3]),
    /// A texture over the mesh's uvs, repeated `scale` times.
    Texture {
        /// The texture.
        texture: Arc<Texture>,
        /// Repetitions across the uv range.
        scale: f64,
    },
}

/// One mesh placed in the world.
#[derive(Debug, Clone, Copy)]
pub struct Instance<'a> {
    /// The mesh.
    pub mesh: &'a Mesh,
    /// Pose of the mesh's frame in the world.
    pub w_m_o: Pose,
    /// Its colour or texture.
    pub albedo: &'a Albedo,
    /// Object id written to the id buffer (0 is reserved for the background).
    pub id: u16,
}

/// A directional light.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DirectionalLight {
    /// Direction the light travels, in the world frame (normalised when used).
    pub direction: [f64; 3],
    /// Intensity, 1 = full albedo on a surface facing the light.
    pub intensity: f64,
}

/// Lights and background.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct Lighting {
    /// Ambient term in [0, 1]. Default 0.35.
    pub ambient: f64,
    /// Directional lights. Default one from above, slightly in front.
    pub lights: Vec<DirectionalLight>,
    /// Background colour (sRGB bytes). Default a light grey-blue.
    pub background: [u8; 3],
}

impl Default for Lighting {
    fn default() -> Self {
        Self {
            ambient: 0.35,
            lights: vec![DirectionalLight {
                direction: [-0.3, 0.2, -1.0],
                intensity: 0.75,
            }],
            background: [200, 210, 225],
        }
    }
}

/// Depth range kept (m): Table 5 clips at 0.01 and 5 m.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Clip {
    /// Near plane (m), `> 0`.
    pub near: f64,
    /// Far plane (m), `> near`.
    pub far: f64,
}

impl Default for Clip {
    fn default() -> Self {
        Self {
            near: 0.01,
            far: 5.0,
        }
    }
}

/// A rendered frame: RGB8, depth and object ids, row-major, row 0 at the top (v = 0).
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Width (px).
    pub width: usize,
    /// Height (px).
    pub height: usize,
    /// RGB bytes, 3 per pixel.
    pub rgb: Vec<u8>,
    /// Camera-frame Z of the surface seen at each pixel (m); `f32::INFINITY` where nothing is.
    pub depth: Vec<f32>,
    /// Id of the instance seen at each pixel; 0 for the background.
    pub ids: Vec<u16>,
}

impl Frame {
    /// An empty frame of the camera's size.
    #[must_use]
    pub fn new(intrinsics: &Intrinsics) -> Self {
        let (w, h) = (intrinsics.width_px as usize, intrinsics.height_px as usize);
        Self {
            width: w,
            height: h,
            rgb: vec![0; w * h * 3],
            depth: vec![f32::INFINITY; w * h],
            ids: vec![0; w * h],
        }
    }

    /// Depth as 16-bit millimetres (0 = no return), the format of ROS depth images.
    #[must_use]
    pub fn depth_mm(&self) -> Vec<u16> {
        self.depth
            .iter()
            .map(|&z| {
                if z.is_finite() {
                    (z * 1000.0).round().clamp(0.0, 65535.0) as u16
                } else {
                    0
                }
            })
            .collect()
    }
}

/// A triangle in screen space, attributes premultiplied by `w = 1/Z`.
#[derive(Debug, Clone, Copy)]
struct ScreenTri {
    /// Edge functions scaled by 1/area: `λ_k = es[k]·(x, y, 1)`.
    es: [[f64; 3]; 3],
    w: [f64; 3],
    n: [[f64; 3]; 3],
    uv: [[f64; 2]; 3],
    inst: u32,
    bbox: [usize; 4],
    /// The camera-facing normal when all three vertex normals agree (planar faces).
    flat_normal: Option<Vec3>,
    /// Lighting factor of a flat triangle, and its colour when the albedo is uniform.
    flat_light: f64,
    flat_rgb: Option<[u8; 3]>,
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

struct Shade {
    /// Pixel centre to ray direction: `((u − cx)/fx, (v − cy)/fy, 1)`.
    ray: [f64; 4],
    ambient: f64,
    lights: Vec<(Vec3, f64)>,
    background: [u8; 3],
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

fn to_rgb(albedo: [f32; 3], light: f64) -> [u8; 3] {
    albedo.map(|a| (f64::from(a) * light * 255.0).round().clamp(0.0, 255.0) as u8)
}

impl Shade {
    /// `ambient + Σ_l I_l max(0, −n · d_l)` for a camera-facing unit normal.
    fn light(&self, n: &Vec3) -> f64 {
        let mut light = self.ambient;
        for (d, intensity) in &self.lights {
            light += intensity * (-n.dot(d)).max(0.0);
        }
        light
    }
}

/// Lambert + ambient shading of the surface of `t` seen at pixel centre `(x, y)`, depth `z`.
#[inline]
fn shade_pixel(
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

#[cfg(test)]
mod tests {
    use super::*;
    use vservo_robot::math::pose_from_tu;

    fn camera() -> Intrinsics {
        Intrinsics::paper()
    }

    fn render_one(mesh: &Mesh, w_m_o: Pose, w_m_c: Pose) -> Frame {
        let intr = camera();
        let albedo = Albedo::Color([0.8, 0.2, 0.2]);
        let mut frame = Frame::new(&intr);
        let scene = [Instance {
            mesh,
            w_m_o,
            albedo: &albedo,
            id: 7,
        }];
        Renderer::new().render(
            &intr,
            &w_m_c,
            Clip::default(),
            &scene,
            &Lighting::default(),
            &mut frame,
        );
        frame
    }

    /// Whether the pixel centre (x + ½, y + ½) lies strictly inside the convex polygon `hull`
    /// (counter-clockwise or clockwise), with a margin `eps` in pixels.
    fn inside_convex(hull: &[[f64; 2]], x: f64, y: f64, eps: f64) -> Option<bool> {
        let mut sign = 0.0;
        let mut min_margin = f64::INFINITY;
        for k in 0..hull.len() {
            let (a, b) = (hull[k], hull[(k + 1) % hull.len()]);
            let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
            let d = ((b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0])) / len;
            if sign == 0.0 && d.abs() > eps {
                sign = d.signum();
            }
            min_margin = min_margin.min(d * if sign == 0.0 { 1.0 } else { sign });
        }
        if min_margin.abs() < eps {
            None
        } else {
            Some(min_margin > 0.0)
        }
    }

    fn convex_hull(mut pts: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
        pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
        let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
            (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
        };
        let mut h: Vec<[f64; 2]> = Vec::new();
        for pass in 0..2 {
            let start = h.len();
            let iter: Box<dyn Iterator<Item = &[f64; 2]>> = if pass == 0 {
                Box::new(pts.iter())
            } else {
                Box::new(pts.iter().rev())
            };
            for &p in iter {
                while h.len() >= start + 2 && cross(h[h.len() - 2], h[h.len() - 1], p) <= 0.0 {
                    h.pop();
                }
                h.push(p);
            }
            h.pop();
        }
        h
    }

    #[test]
    fn box_silhouette_matches_the_camera_model() {
        let intr = camera();
        let (sx, sy, sz) = (0.3, 0.2, 0.25);
        let mesh = Mesh::cuboid(sx, sy, sz);
        let w_m_o = pose_from_tu(Vec3::new(0.05, -0.03, 1.2), Vec3::new(0.4, -0.3, 0.7));
        let frame = render_one(&mesh, w_m_o, Pose::identity());
        // Project the 8 corners with the camera model; the covered pixel centres must be exactly
        // those inside their convex hull (up to 1e-6 px from an edge).
        let mut proj = Vec::new();
        for i in 0..8 {
            let c = Vec3::new(
                if i & 1 == 0 { -sx } else { sx } / 2.0,
                if i & 2 == 0 { -sy } else { sy } / 2.0,
                if i & 4 == 0 { -sz } else { sz } / 2.0,
            );
            let p = w_m_o.transform_point(&nalgebra::Point3::from(c)).coords;
            let pr = intr.project(&p).unwrap();
            proj.push([pr.pixel.x, pr.pixel.y]);
        }
        let hull = convex_hull(proj);
        let mut covered = 0;
        for y in 0..frame.height {
            for x in 0..frame.width {
                let got = frame.ids[y * frame.width + x] == 7;
                covered += usize::from(got);
                if let Some(want) = inside_convex(&hull, x as f64 + 0.5, y as f64 + 0.5, 1e-6) {
                    assert_eq!(got, want, "pixel ({x}, {y})");
                }
            }
        }
        assert!(covered > 1000, "{covered}");
    }

    #[test]
    fn depth_is_the_camera_frame_z() {
        // A tilted plane: Z on the ray through each pixel centre, analytically.
        let mesh = Mesh::plane(2.0, 2.0);
        let w_m_o = pose_from_tu(Vec3::new(0.1, 0.0, 1.5), Vec3::new(0.5, 0.3, 0.0));
        let frame = render_one(&mesh, w_m_o, Pose::identity());
        let intr = camera();
        let n = w_m_o.rotation * Vec3::z();
        let p0 = w_m_o.translation.vector;
        let mut checked = 0;
        for y in (0..frame.height).step_by(7) {
            for x in (0..frame.width).step_by(7) {
                let z = frame.depth[y * frame.width + x];
                if z.is_finite() {
                    let ray = Vec3::new(
                        (x as f64 + 0.5 - intr.cx_px) / intr.fx_px,
                        (y as f64 + 0.5 - intr.cy_px) / intr.fy_px,
                        1.0,
                    );
                    let want = n.dot(&p0) / n.dot(&ray); // ray · t with ray.z = 1, so Z = t
                    assert!(
                        (f64::from(z) - want).abs() < 1e-3 * 0.1,
                        "({x},{y}): {z} vs {want}"
                    );
                    checked += 1;
                }
            }
        }
        assert!(checked > 1000);
    }

    #[test]
    fn near_clipping_and_occlusion() {
        let intr = camera();
        let near = Mesh::cuboid(0.2, 0.2, 0.2);
        let far = Mesh::plane(4.0, 4.0);
        let (a, b) = (
            Albedo::Color([1.0, 0.0, 0.0]),
            Albedo::Color([0.0, 1.0, 0.0]),
        );
        let scene = [
            Instance {
                mesh: &far,
                w_m_o: Pose::translation(0.0, 0.0, 3.0),
                albedo: &b,
                id: 1,
            },
            Instance {
                mesh: &near,
                w_m_o: Pose::translation(0.0, 0.0, 1.0),
                albedo: &a,
                id: 2,
            },
            // A box straddling the camera: clipped by the near plane, never a crash or NaN.
            Instance {
                mesh: &near,
                w_m_o: Pose::translation(0.5, 0.0, 0.0),
                albedo: &a,
                id: 3,
            },
        ];
        let mut f = Frame::new(&intr);
        Renderer::new().render(
            &intr,
            &Pose::identity(),
            Clip::default(),
            &scene,
            &Lighting::default(),
            &mut f,
        );
        let centre = 240 * 640 + 320;
        assert_eq!(f.ids[centre], 2, "the near box hides the plane");
        assert!((f.depth[centre] - 0.9).abs() < 1e-5);
        assert_eq!(f.ids[5 * 640 + 5], 1);
        assert!(f.depth.iter().all(|z| !z.is_nan()));
        // The far clip drops the plane.
        Renderer::new().render(
            &intr,
            &Pose::identity(),
            Clip {
                near: 0.01,
                far: 2.0,
            },
            &scene,
            &Lighting::default(),
            &mut f,
        );
        assert_eq!(f.ids[5 * 640 + 5], 0);
    }

    #[test]
    fn identical_frames_for_identical_input() {
        let mesh = Mesh::sphere(0.2, 16, 24);
        let cyl = Mesh::cylinder(0.1, 0.4, 24);
        let tex = Albedo::Texture {
            texture: Arc::new(Texture::checker(8, [1.0, 1.0, 1.0], [0.1, 0.1, 0.1])),
            scale: 2.0,
        };
        let intr = camera();
        let scene = [
            Instance {
                mesh: &mesh,
                w_m_o: Pose::translation(-0.2, 0.0, 1.0),
                albedo: &tex,
                id: 1,
            },
            Instance {
                mesh: &cyl,
                w_m_o: pose_from_tu(Vec3::new(0.25, 0.05, 1.1), Vec3::new(1.2, 0.0, 0.0)),
                albedo: &tex,
                id: 2,
            },
        ];
        let mut a = Frame::new(&intr);
        let mut b = Frame::new(&intr);
        Renderer::new().render(
            &intr,
            &Pose::identity(),
            Clip::default(),
            &scene,
            &Lighting::default(),
            &mut a,
        );
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        pool.install(|| {
            Renderer::new().render(
                &intr,
                &Pose::identity(),
                Clip::default(),
                &scene,
                &Lighting::default(),
                &mut b,
            )
        });
        assert_eq!(a, b);
        assert!(a.ids.iter().filter(|&&i| i == 1).count() > 500);
    }

    #[test]
    fn meshes_validate() {
        for m in [
            Mesh::cuboid(1.0, 2.0, 3.0),
            Mesh::cylinder(0.1, 0.2, 12),
            Mesh::sphere(0.3, 8, 12),
            Mesh::plane(1.0, 1.0),
        ] {
            m.validate().unwrap();
        }
        let mut bad = Mesh::cuboid(1.0, 1.0, 1.0);
        bad.triangles.push([0, 1, 99]);
        assert!(matches!(
            bad.validate(),
            Err(MeshError::IndexOutOfRange { index: 99, .. })
        ));
    }
}
