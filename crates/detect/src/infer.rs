//! One image through a detector, as `vservo detect infer` does it: read the file (PNG or
//! JPEG, converted to RGB8), detect, and optionally write a copy with the boxes drawn.
//!
//! The JSON form of [`InferReport`] is `{"width": W, "height": H, "detections": [{"query": q,
//! "label": id, "class": "name", "score": s, "box": [x0, y0, x1, y1]}, …]}`, detections in
//! query order, boxes in pixels of the original image.

use std::path::Path;

use serde::Serialize;

use crate::Detr;
use crate::error::{Error, Result};
use crate::postprocess::Detection;

/// Detections of one image.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct InferReport {
    /// Image width, px.
    pub width: usize,
    /// Image height, px.
    pub height: usize,
    /// Kept detections in query order.
    pub detections: Vec<Detection>,
}

/// Read an image file as RGB8: `(pixels, width, height)`.
pub fn read_rgb(path: &Path) -> Result<(Vec<u8>, usize, usize)> {
    let img = image::open(path).map_err(|e| Error::Image {
        what: path.display().to_string(),
        msg: e.to_string(),
    })?;
    let rgb = img.to_rgb8();
    let (w, h) = rgb.dimensions();
    Ok((rgb.into_raw(), w as usize, h as usize))
}

/// A distinct colour per class id.
fn colour(label: usize) -> [u8; 3] {
    const P: [[u8; 3]; 8] = [
        [230, 25, 75],
        [60, 180, 75],
        [255, 225, 25],
        [0, 130, 200],
        [245, 130, 48],
        [145, 30, 180],
        [70, 240, 240],
        [240, 50, 230],
    ];
    P[label % P.len()]
}

/// Draw 2-px rectangles of the detections onto an RGB8 image (clipped to the image).
pub fn draw_boxes(rgb: &mut [u8], width: usize, height: usize, dets: &[Detection]) {
    for d in dets {
        let c = colour(d.label);
        let [x0, y0, x1, y1] = d.box_xyxy;
        let cl = |v: f32, n: usize| -> i64 { (v.round() as i64).clamp(0, n as i64 - 1) };
        let (x0, x1) = (cl(x0, width), cl(x1, width));
        let (y0, y1) = (cl(y0, height), cl(y1, height));
        let mut put = |x: i64, y: i64| {
            if x >= 0 && y >= 0 && (x as usize) < width && (y as usize) < height {
                let i = (y as usize * width + x as usize) * 3;
                rgb[i..i + 3].copy_from_slice(&c);
            }
        };
        for t in 0..2 {
            for x in x0..=x1 {
                put(x, y0 + t);
                put(x, y1 - t);
            }
            for y in y0..=y1 {
                put(x0 + t, y);
                put(x1 - t, y);
            }
        }
    }
}

/// Write an RGB8 image as PNG, atomically.
pub fn write_png(path: &Path, rgb: &[u8], width: usize, height: usize) -> Result<()> {
    let mut bytes = Vec::new();
    image::ImageEncoder::write_image(
        image::codecs::png::PngEncoder::new(&mut bytes),
        rgb,
        width as u32,
        height as u32,
        image::ExtendedColorType::Rgb8,
    )
    .map_err(|e| Error::Image {
        what: path.display().to_string(),
        msg: e.to_string(),
    })?;
    Ok(vservo_io::write_atomic(path, &bytes)?)
}

/// Detect objects in the image file `image` with `detr`; with `annotated`, also write a PNG
/// copy with the boxes drawn.
pub fn infer_file(
    detr: &Detr,
    image: &Path,
    threshold: f32,
    annotated: Option<&Path>,
) -> Result<InferReport> {
    let (mut rgb, w, h) = read_rgb(image)?;
    let detections = detr.detect(&rgb, w, h, threshold)?;
    if let Some(out) = annotated {
        draw_boxes(&mut rgb, w, h, &detections);
        write_png(out, &rgb, w, h)?;
    }
    Ok(InferReport {
        width: w,
        height: h,
        detections,
    })
}
