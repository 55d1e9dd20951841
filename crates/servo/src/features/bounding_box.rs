//! The features of a detected bounding box: its four corners as image points, or the compact
//! set centre, log-area and aspect.
//!
//! The box is given by its corners in normalized coordinates, ordered as the image reads them
//! (x right, y down): `P0 = (x_min, y_min)`, `P1 = (x_max, y_min)`, `P2 = (x_max, y_max)`,
//! `P3 = (x_min, y_max)`, each with a depth (a detector gives one depth for the box, so usually
//! all four share it: a fronto-parallel rectangle). With the corner point features `P_i`:
//!
//! - **corners**: `s = (x0, y0, …, x3, y3)`, `L` the four [`PointFeature`] matrices stacked (8 × 6);
//! - **compact**: `s = (x_c, y_c, a, ρ)` with `x_c = ¼ Σ x_i`, `y_c = ¼ Σ y_i`,
//!   width `w = ½(x1 + x2 − x0 − x3)`, height `h = ½(y2 + y3 − y0 − y1)`, log-area `a = ln(w h)` and
//!   aspect `ρ = w / h`. By the chain rule on the corner matrices `L_{x_i}`, `L_{y_i}`:
//!   `L_{x_c} = ¼ Σ L_{x_i}`, `L_{y_c} = ¼ Σ L_{y_i}`, `L_w = ½(L_{x1} + L_{x2} − L_{x0} − L_{x3})`,
//!   `L_h = ½(L_{y2} + L_{y3} − L_{y0} − L_{y1})`, `L_a = L_w / w + L_h / h`,
//!   `L_ρ = ρ (L_w / w − L_h / h)` (4 × 6). The log-area mostly controls depth (`L_a ≈ [0, 0, 2/Z, …]`
//!   at the centre), the aspect the rotation about the axes parallel to the image.
//!
//! The compact set has 4 rows: a 6-DOF camera keeps a 2-dimensional null space.

use crate::error::{Error, Result};
use crate::features::point::PointFeature;
use nalgebra::{Matrix4x6, Point2, RowVector6, SMatrix, SVector, Vector4};

/// A bounding box as its four corner points (module doc for the order).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BoundingBox {
    corners: [PointFeature; 4],
}

impl BoundingBox {
    /// A box from its corners `P0…P3` (module doc); errors when its width or height is not `> 0`.
    pub fn from_points(corners: [PointFeature; 4]) -> Result<Self> {
        let b = Self { corners };
        let (w, h) = b.size();
        if !(w > 0.0 && h > 0.0) {
            return Err(Error::DegenerateBox {
                width: w,
                height: h,
            });
        }
        Ok(b)
    }

    /// An axis-aligned box from its extreme normalized coordinates, all corners at depth `z` (m).
    pub fn from_extent(x_min: f64, y_min: f64, x_max: f64, y_max: f64, z: f64) -> Result<Self> {
        Self::from_points([
            PointFeature::try_new(x_min, y_min, z)?,
            PointFeature::try_new(x_max, y_min, z)?,
            PointFeature::try_new(x_max, y_max, z)?,
            PointFeature::try_new(x_min, y_max, z)?,
        ])
    }

    /// A detector's pixel box `[u_min, v_min, u_max, v_max]` (px) seen by `camera`, at depth `z`
    /// (m); each corner is undistorted to normalized coordinates.
    pub fn from_pixels(camera: &vservo_vision::Camera, box_px: [f64; 4], z: f64) -> Result<Self> {
        let [u0, v0, u1, v1] = box_px;
        let n = |u, v| camera.pixel_to_normalized(&Point2::new(u, v));
        let corners = [n(u0, v0)?, n(u1, v0)?, n(u1, v1)?, n(u0, v1)?];
        let mut pts = [PointFeature::try_new(0.0, 0.0, 1.0)?; 4];
        for (p, c) in pts.iter_mut().zip(corners) {
            *p = PointFeature::try_new(c.x, c.y, z)?;
        }
        Self::from_points(pts)
    }

    /// The corners `P0…P3`.
    #[must_use]
    pub fn corners(&self) -> &[PointFeature; 4] {
        &self.corners
    }

    /// `(w, h)`: the mean width and height (normalized units).
    #[must_use]
    pub fn size(&self) -> (f64, f64) {
        let c = &self.corners;
        (
            0.5 * (c[1].x() + c[2].x() - c[0].x() - c[3].x()),
            0.5 * (c[2].y() + c[3].y() - c[0].y() - c[1].y()),
        )
    }

    /// The corner features `(x0, y0, …, x3, y3)`.
    #[must_use]
    pub fn corners_value(&self) -> SVector<f64, 8> {
        SVector::<f64, 8>::from_fn(|i, _| {
            let p = &self.corners[i / 2];
            if i % 2 == 0 { p.x() } else { p.y() }
        })
    }

    /// The stacked corner interaction matrices (8 × 6).
    #[must_use]
    pub fn corners_interaction(&self) -> SMatrix<f64, 8, 6> {
        let mut l = SMatrix::<f64, 8, 6>::zeros();
        for (i, p) in self.corners.iter().enumerate() {
            l.fixed_view_mut::<2, 6>(2 * i, 0)
                .copy_from(&p.interaction());
        }
        l
    }

    /// The compact features `(x_c, y_c, ln(w h), w/h)`.
    #[must_use]
    pub fn compact_value(&self) -> Vector4<f64> {
        let c = &self.corners;
        let (w, h) = self.size();
        Vector4::new(
            0.25 * (c[0].x() + c[1].x() + c[2].x() + c[3].x()),
            0.25 * (c[0].y() + c[1].y() + c[2].y() + c[3].y()),
            (w * h).ln(),
            w / h,
        )
    }

    /// The compact interaction matrix (4 × 6, module doc).
    #[must_use]
    pub fn compact_interaction(&self) -> Matrix4x6<f64> {
        let l: [nalgebra::Matrix2x6<f64>; 4] =
            std::array::from_fn(|i| self.corners[i].interaction());
        let lx = |i: usize| -> RowVector6<f64> { l[i].row(0).into_owned() };
        let ly = |i: usize| -> RowVector6<f64> { l[i].row(1).into_owned() };
        let (w, h) = self.size();
        let rho = w / h;
        let l_xc = (lx(0) + lx(1) + lx(2) + lx(3)) * 0.25;
        let l_yc = (ly(0) + ly(1) + ly(2) + ly(3)) * 0.25;
        let l_w = (lx(1) + lx(2) - lx(0) - lx(3)) * 0.5;
        let l_h = (ly(2) + ly(3) - ly(0) - ly(1)) * 0.5;
        let l_a = l_w / w + l_h / h;
        let l_rho = (l_w / w - l_h / h) * rho;
        Matrix4x6::from_rows(&[l_xc, l_yc, l_a, l_rho])
    }
}
