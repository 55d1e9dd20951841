//! Visual features and their interaction matrices `L_s`, with `ṡ = L_s v_c` for the camera
//! twist `v_c = (v, ω)` in the camera frame (m/s, rad/s).
//!
//! Each feature type gives its value `s`, its `interaction()` and its error `s − s*`:
//! [`PointFeature`] (2 rows), [`BoundingBox`] as corners (8 rows) or compact (4 rows),
//! [`LogDepth`] (1 row) and [`ThetaU`] (3 rows). [`Feature`] wraps them so that a
//! [`crate::task::Task`] can stack several kinds.

pub mod bounding_box;
pub mod depth;
pub mod point;
pub mod theta_u;

pub use bounding_box::BoundingBox;
pub use depth::LogDepth;
pub use point::{PointFeature, points_from_camera, square_points};
pub use theta_u::ThetaU;

use nalgebra::{DMatrix, DVector};

/// One feature of a task.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Feature {
    /// An image point `(x, y)` (2 rows).
    Point(PointFeature),
    /// A bounding box as its four corner points (8 rows).
    BoxCorners(BoundingBox),
    /// A bounding box as centre, log-area and aspect (4 rows).
    BoxCompact(BoundingBox),
    /// `ln(Z/Z*)` (1 row).
    LogDepth(LogDepth),
    /// θu of `c*_R_c` (3 rows).
    ThetaU(ThetaU),
}

impl From<PointFeature> for Feature {
    fn from(p: PointFeature) -> Self {
        Self::Point(p)
    }
}

impl Feature {
    /// The kind's name, for messages.
    #[must_use]
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Point(_) => "point",
            Self::BoxCorners(_) => "box corners",
            Self::BoxCompact(_) => "compact box",
            Self::LogDepth(_) => "log depth",
            Self::ThetaU(_) => "theta-u",
        }
    }

    /// Number of rows of `s` and `L_s`.
    #[must_use]
    pub fn dim(&self) -> usize {
        match self {
            Self::Point(_) => 2,
            Self::BoxCorners(_) => 8,
            Self::BoxCompact(_) => 4,
            Self::LogDepth(_) => 1,
            Self::ThetaU(_) => 3,
        }
    }

    /// Writes `s` into `s[row..row + dim]` and `L_s` into rows `row..row + dim` of `l` (`· × 6`).
    pub fn write(&self, s: &mut [f64], l: &mut DMatrix<f64>, row: usize) {
        let mut put = |vals: &[f64], mat: &dyn Fn(usize, usize) -> f64| {
            for (i, v) in vals.iter().enumerate() {
                s[row + i] = *v;
                for j in 0..6 {
                    l[(row + i, j)] = mat(i, j);
                }
            }
        };
        match self {
            Self::Point(p) => {
                let m = p.interaction();
                put(p.value().as_slice(), &|i, j| m[(i, j)]);
            }
            Self::BoxCorners(b) => {
                let m = b.corners_interaction();
                put(b.corners_value().as_slice(), &|i, j| m[(i, j)]);
            }
            Self::BoxCompact(b) => {
                let m = b.compact_interaction();
                put(b.compact_value().as_slice(), &|i, j| m[(i, j)]);
            }
            Self::LogDepth(d) => {
                let m = d.interaction();
                put(&[d.value()], &|_, j| m[j]);
            }
            Self::ThetaU(t) => {
                let m = t.interaction();
                put(t.value().as_slice(), &|i, j| m[(i, j)]);
            }
        }
    }

    /// The value `s` (allocates; the task uses [`Feature::write`]).
    #[must_use]
    pub fn value(&self) -> DVector<f64> {
        let (s, _) = self.stacked();
        s
    }

    /// The interaction matrix `L_s` (`dim × 6`, allocates).
    #[must_use]
    pub fn interaction(&self) -> DMatrix<f64> {
        let (_, l) = self.stacked();
        l
    }

    /// The error `s − s*`; errors when `desired` is of another kind.
    pub fn error(&self, desired: &Self) -> crate::Result<DVector<f64>> {
        if std::mem::discriminant(self) != std::mem::discriminant(desired) {
            return Err(crate::Error::FeatureMismatch {
                index: 0,
                current: self.kind(),
                desired: desired.kind(),
            });
        }
        Ok(self.value() - desired.value())
    }

    fn stacked(&self) -> (DVector<f64>, DMatrix<f64>) {
        let mut s = DVector::zeros(self.dim());
        let mut l = DMatrix::zeros(self.dim(), 6);
        self.write(s.as_mut_slice(), &mut l, 0);
        (s, l)
    }
}
