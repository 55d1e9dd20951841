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
//!
//! The code follows those seams: [`Mesh`] and its builders in `mesh.rs`, the pipeline (vertices,
//! clipping, binning, depth raster, the shading pass over each pixel) and the [`Renderer`] in
//! `raster.rs`, lights, albedo and the Lambert term in `shading.rs`.

mod mesh;
mod raster;
mod shading;

pub use mesh::{Mesh, MeshError};
pub use raster::{BAND, Renderer};
pub use shading::{Albedo, DirectionalLight, Lighting, Texture};

use crate::pinhole::Intrinsics;
use vservo_robot::math::Pose;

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

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;
    use vservo_robot::math::Vec3;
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
        let (mut covered, mut compared, mut inside) = (0, 0, 0);
        for y in 0..frame.height {
            for x in 0..frame.width {
                let got = frame.ids[y * frame.width + x] == 7;
                covered += usize::from(got);
                // Pixel centres within 1e-6 px of an edge are left out (either answer is right).
                if let Some(want) = inside_convex(&hull, x as f64 + 0.5, y as f64 + 0.5, 1e-6) {
                    assert_eq!(got, want, "pixel ({x}, {y})");
                    compared += 1;
                    inside += usize::from(want);
                }
            }
        }
        // Every pixel but the few on an edge is compared, and the silhouette is large.
        let total = frame.width * frame.height;
        assert!(compared + 10 >= total, "{compared} of {total} compared");
        assert!(
            inside > 1000 && covered >= inside,
            "{inside} inside, {covered} covered"
        );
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
