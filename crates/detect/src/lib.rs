//! # vservo-detect: DETR detection and VOC evaluation
//!
//! Object detection for the servo target (Hao et al., Electronics 2024, 13, 3487, §3.2 and
//! §4.2, Table 6, Figs. 21-33): PASCAL VOC data ([`voc`]), the VOC devkit metric ([`eval`]),
//! box algebra ([`boxes`]), an exact assignment solver ported from scipy ([`lsap`]) and DETR's
//! Hungarian matcher ([`matcher`]).
//!
//! Box conventions: inside the crate a box is `[x0, y0, x1, y1]` in continuous pixel
//! coordinates of the original image (origin at the top-left corner of the top-left pixel,
//! x right, y down, width `x1 − x0`), or normalised `(cx, cy, w, h)` in [0, 1] for DETR.
//! VOC files (annotations and devkit results) hold 1-based inclusive pixel indices; they are
//! converted at the file edge ([`voc::from_devkit`], [`voc::to_devkit`]), except by [`eval`],
//! which is the devkit metric and works on the files' own numbers.

pub mod boxes;
pub mod error;
pub mod eval;
pub mod lsap;
pub mod matcher;
pub mod voc;

pub use error::{Error, Result};
