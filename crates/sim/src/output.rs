//! Image files: RGB PNG, RGB JPEG (baseline, quality [`JPEG_QUALITY`] by default), 16-bit depth PNG (millimetres, 0 = no return, as ROS depth images),
//! a colour-mapped depth preview, and animated PNG (APNG) for `sim play`. All written atomically.

use crate::error::{Error, Result};
use std::path::Path;
use vservo_vision::render::Frame;

fn fail(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Output {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

fn encode(
    path: &Path,
    w: usize,
    h: usize,
    color: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, w as u32, h as u32);
        enc.set_color(color);
        enc.set_depth(depth);
        let mut wr = enc.write_header().map_err(|e| fail(path, e))?;
        wr.write_image_data(data).map_err(|e| fail(path, e))?;
    }
    Ok(out)
}

/// Writes the frame's colour image as an 8-bit RGB PNG.
pub fn write_rgb_png(path: &Path, frame: &Frame) -> Result<()> {
    let bytes = encode(
        path,
        frame.width,
        frame.height,
        png::ColorType::Rgb,
        png::BitDepth::Eight,
        &frame.rgb,
    )?;
    vservo_io::write_atomic(path, &bytes)?;
    Ok(())
}

/// Default JPEG quality of written colour images (1–100; 95 keeps the renderer's flat shading
/// and edges free of visible blocking).
pub const JPEG_QUALITY: u8 = 95;

/// Writes the frame's colour image as an 8-bit RGB baseline JPEG of `quality` (1–100).
pub fn write_rgb_jpeg(path: &Path, frame: &Frame, quality: u8) -> Result<()> {
    if !(1..=100).contains(&quality) {
        return Err(Error::Invalid(format!(
            "JPEG quality {quality} lies outside 1..=100"
        )));
    }
    let mut bytes = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, quality)
        .encode(
            &frame.rgb,
            frame.width as u32,
            frame.height as u32,
            image::ExtendedColorType::Rgb8,
        )
        .map_err(|e| fail(path, e))?;
    vservo_io::write_atomic(path, &bytes)?;
    Ok(())
}

/// Writes the frame's depth as a 16-bit grey PNG in millimetres (0 = no return).
pub fn write_depth_png(path: &Path, frame: &Frame) -> Result<()> {
    let be: Vec<u8> = frame
        .depth_mm()
        .iter()
        .flat_map(|v| v.to_be_bytes())
        .collect();
    let bytes = encode(
        path,
        frame.width,
        frame.height,
        png::ColorType::Grayscale,
        png::BitDepth::Sixteen,
        &be,
    )?;
    vservo_io::write_atomic(path, &bytes)?;
    Ok(())
}

/// Two frames side by side (heights must match), with a 4-px dark gap, as RGB bytes.
#[must_use]
pub fn side_by_side(a: &Frame, b: &Frame) -> (usize, usize, Vec<u8>) {
    let gap = 4;
    let (w, h) = (a.width + gap + b.width, a.height.max(b.height));
    let mut out = vec![30u8; w * h * 3];
    for (f, x0) in [(a, 0), (b, a.width + gap)] {
        for y in 0..f.height {
            let src = &f.rgb[y * f.width * 3..(y + 1) * f.width * 3];
            out[(y * w + x0) * 3..(y * w + x0 + f.width) * 3].copy_from_slice(src);
        }
    }
    (w, h, out)
}

/// Writes an animated PNG of RGB frames of size `w × h` at `fps`, looping forever.
pub fn write_apng(path: &Path, w: usize, h: usize, frames: &[Vec<u8>], fps: u16) -> Result<()> {
    if frames.is_empty() {
        return Err(Error::Invalid("no frame to animate".into()));
    }
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, w as u32, h as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_animated(frames.len() as u32, 0)
            .map_err(|e| fail(path, e))?;
        enc.set_frame_delay(1, fps.max(1))
            .map_err(|e| fail(path, e))?;
        let mut wr = enc.write_header().map_err(|e| fail(path, e))?;
        for f in frames {
            wr.write_image_data(f).map_err(|e| fail(path, e))?;
        }
        wr.finish().map_err(|e| fail(path, e))?;
    }
    vservo_io::write_atomic(path, &out)?;
    Ok(())
}

/// Halves an RGB image in both directions (2×2 box filter), for compact animations.
#[must_use]
pub fn half(w: usize, h: usize, rgb: &[u8]) -> (usize, usize, Vec<u8>) {
    let (hw, hh) = (w / 2, h / 2);
    let mut out = vec![0u8; hw * hh * 3];
    for y in 0..hh {
        for x in 0..hw {
            for c in 0..3 {
                let s: u32 = [(0, 0), (1, 0), (0, 1), (1, 1)]
                    .iter()
                    .map(|(dx, dy)| u32::from(rgb[((2 * y + dy) * w + 2 * x + dx) * 3 + c]))
                    .sum();
                out[(y * hw + x) * 3 + c] = ((s + 2) / 4) as u8;
            }
        }
    }
    (hw, hh, out)
}
