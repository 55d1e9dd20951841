//! Surface colour and light (step 5 of the [module docs](super)): textures and albedo, the
//! directional lights and ambient term, and the Lambert shading of one pixel,
//! `c = albedo · (ambient + Σ_l I_l · max(0, −n · d_l))`.

use std::sync::Arc;
use vservo_robot::math::Vec3;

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
    pub(super) fn sample(&self, u: f64, v: f64) -> [f32; 3] {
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

pub(super) struct Shade {
    /// Pixel centre to ray direction: `((u − cx)/fx, (v − cy)/fy, 1)`.
    pub(super) ray: [f64; 4],
    pub(super) ambient: f64,
    pub(super) lights: Vec<(Vec3, f64)>,
    pub(super) background: [u8; 3],
}

pub(super) fn to_rgb(albedo: [f32; 3], light: f64) -> [u8; 3] {
    albedo.map(|a| (f64::from(a) * light * 255.0).round().clamp(0.0, 255.0) as u8)
}

impl Shade {
    /// `ambient + Σ_l I_l max(0, −n · d_l)` for a camera-facing unit normal.
    pub(super) fn light(&self, n: &Vec3) -> f64 {
        let mut light = self.ambient;
        for (d, intensity) in &self.lights {
            light += intensity * (-n.dot(d)).max(0.0);
        }
        light
    }
}
