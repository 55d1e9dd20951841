//! Object classes as assemblies of primitive parts, each a mesh at a pose in the object frame
//! (z up, origin at the centre of the bottom face, m) with an albedo. Sizes follow real objects
//! of a workbench: a 26 cm bottle, a 40 cm monitor, a 30 cm potted plant, a full-size chair.

use crate::error::{Error, Result};
use crate::scene::{ObjectClass, ObjectConfig};
use std::path::Path;
use std::sync::Arc;
use vservo_robot::math::Pose;
use vservo_vision::render::{Albedo, Mesh, Texture};

/// One rigid part of an object.
#[derive(Debug, Clone)]
pub struct Part {
    /// Its mesh.
    pub mesh: Arc<Mesh>,
    /// Pose of the part in the object frame.
    pub o_m_p: Pose,
    /// Its surface.
    pub albedo: Albedo,
}

fn part(mesh: Mesh, x: f64, y: f64, z: f64, albedo: Albedo) -> Part {
    Part {
        mesh: Arc::new(mesh),
        o_m_p: Pose::translation(x, y, z),
        albedo,
    }
}

/// The parts of an object of `cfg.class`, scaled by `cfg.scale`; `scene_path` anchors mesh files.
pub fn build(cfg: &ObjectConfig, scene_path: &Path) -> Result<Vec<Part>> {
    let s = cfg.scale;
    let image = match cfg.texture.as_deref() {
        Some(t) if t != "checker" => {
            let path = if Path::new(t).is_absolute() {
                t.into()
            } else {
                scene_path.parent().unwrap_or(Path::new(".")).join(t)
            };
            Some(Arc::new(load_texture(&path)?))
        }
        _ => None,
    };
    let main = |default: [f32; 3]| -> Albedo {
        let c = cfg.colour.unwrap_or(default);
        match (cfg.texture.as_deref(), &image) {
            (_, Some(tex)) => Albedo::Texture {
                texture: tex.clone(),
                scale: 1.0,
            },
            (Some("checker"), _) => Albedo::Texture {
                texture: Arc::new(Texture::checker(8, c, c.map(|v| v * 0.35))),
                scale: 1.0,
            },
            _ => Albedo::Color(c),
        }
    };
    let col = |c: [f32; 3]| Albedo::Color(c);
    let size = cfg.size;
    let class = cfg.class;
    let parts = match class {
        ObjectClass::Bottle => vec![
            part(
                Mesh::cylinder(0.035 * s, 0.18 * s, 32),
                0.0,
                0.0,
                0.09 * s,
                main([0.15, 0.55, 0.3]),
            ),
            part(
                Mesh::cylinder(0.022 * s, 0.03 * s, 24),
                0.0,
                0.0,
                0.195 * s,
                main([0.15, 0.55, 0.3]),
            ),
            part(
                Mesh::cylinder(0.013 * s, 0.045 * s, 20),
                0.0,
                0.0,
                0.2325 * s,
                main([0.15, 0.55, 0.3]),
            ),
            part(
                Mesh::cylinder(0.015 * s, 0.02 * s, 20),
                0.0,
                0.0,
                0.265 * s,
                col([0.9, 0.9, 0.9]),
            ),
        ],
        ObjectClass::TvMonitor => vec![
            part(
                Mesh::cuboid(0.18 * s, 0.12 * s, 0.015 * s),
                0.0,
                0.0,
                0.0075 * s,
                col([0.12, 0.12, 0.13]),
            ),
            part(
                Mesh::cuboid(0.04 * s, 0.03 * s, 0.1 * s),
                0.0,
                0.0,
                0.065 * s,
                col([0.12, 0.12, 0.13]),
            ),
            part(
                Mesh::cuboid(0.42 * s, 0.03 * s, 0.27 * s),
                0.0,
                0.0,
                0.245 * s,
                main([0.18, 0.18, 0.2]),
            ),
            part(
                Mesh::cuboid(0.39 * s, 0.005 * s, 0.24 * s),
                0.0,
                -0.0175 * s,
                0.245 * s,
                col([0.05, 0.08, 0.2]),
            ),
        ],
        ObjectClass::Chair => {
            let wood = main([0.45, 0.28, 0.15]);
            let mut p = vec![
                part(
                    Mesh::cuboid(0.44 * s, 0.42 * s, 0.04 * s),
                    0.0,
                    0.0,
                    0.45 * s,
                    wood.clone(),
                ),
                part(
                    Mesh::cuboid(0.44 * s, 0.04 * s, 0.45 * s),
                    0.0,
                    0.19 * s,
                    0.695 * s,
                    wood.clone(),
                ),
            ];
            for (x, y) in [(-0.19, -0.18), (0.19, -0.18), (-0.19, 0.18), (0.19, 0.18)] {
                p.push(part(
                    Mesh::cuboid(0.04 * s, 0.04 * s, 0.43 * s),
                    x * s,
                    y * s,
                    0.215 * s,
                    wood.clone(),
                ));
            }
            p
        }
        ObjectClass::PottedPlant => vec![
            part(
                Mesh::cylinder(0.06 * s, 0.11 * s, 28),
                0.0,
                0.0,
                0.055 * s,
                main([0.7, 0.33, 0.18]),
            ),
            part(
                Mesh::sphere(0.095 * s, 12, 18),
                0.0,
                0.0,
                0.19 * s,
                col([0.13, 0.45, 0.12]),
            ),
            part(
                Mesh::sphere(0.06 * s, 10, 14),
                0.04 * s,
                -0.03 * s,
                0.27 * s,
                col([0.18, 0.55, 0.15]),
            ),
        ],
        ObjectClass::Box => {
            let [x, y, z] = size.unwrap_or([0.12, 0.12, 0.12]).map(|v| v * s);
            vec![part(
                Mesh::cuboid(x, y, z),
                0.0,
                0.0,
                z / 2.0,
                main([0.8, 0.3, 0.2]),
            )]
        }
        ObjectClass::Cylinder => {
            let [r, _, h] = size.unwrap_or([0.05, 0.05, 0.15]).map(|v| v * s);
            vec![part(
                Mesh::cylinder(r, h, 32),
                0.0,
                0.0,
                h / 2.0,
                main([0.2, 0.6, 0.8]),
            )]
        }
        ObjectClass::Sphere => {
            let r = size.map_or(0.06, |v| v[0]) * s;
            vec![part(
                Mesh::sphere(r, 16, 24),
                0.0,
                0.0,
                r,
                main([0.85, 0.75, 0.2]),
            )]
        }
        ObjectClass::Mesh => {
            let file = cfg
                .mesh
                .as_deref()
                .ok_or_else(|| Error::Invalid(format!("object `{}` has no mesh file", cfg.name)))?;
            let path = if Path::new(file).is_absolute() {
                file.into()
            } else {
                scene_path.parent().unwrap_or(Path::new(".")).join(file)
            };
            let mut mesh = load_obj(&path)?;
            for p in &mut mesh.positions {
                *p = p.map(|v| v * s);
            }
            vec![Part {
                mesh: Arc::new(mesh),
                o_m_p: Pose::identity(),
                albedo: main([0.7, 0.7, 0.7]),
            }]
        }
    };
    Ok(parts)
}

/// Loads an image file (PNG, JPEG) as a texture, 8-bit values mapped to [0, 1].
pub fn load_texture(path: &Path) -> Result<Texture> {
    let img = image::open(path)
        .map_err(|e| Error::Mesh {
            path: path.to_path_buf(),
            message: format!("texture: {e}"),
        })?
        .to_rgb8();
    let (width, height) = (img.width() as usize, img.height() as usize);
    if width == 0 || height == 0 {
        return Err(Error::Mesh {
            path: path.to_path_buf(),
            message: "texture is empty".into(),
        });
    }
    let texels = img
        .pixels()
        .map(|p| p.0.map(|v| f32::from(v) / 255.0))
        .collect();
    Ok(Texture {
        width,
        height,
        texels,
    })
}

/// Loads a triangulated OBJ file (all its models merged; normals computed when absent).
pub fn load_obj(path: &Path) -> Result<Mesh> {
    let fail = |message: String| Error::Mesh {
        path: path.to_path_buf(),
        message,
    };
    let opts = tobj::LoadOptions {
        triangulate: true,
        single_index: true,
        ..Default::default()
    };
    let (models, _) = tobj::load_obj(path, &opts).map_err(|e| fail(e.to_string()))?;
    let mut mesh = Mesh::default();
    let mut have_normals = true;
    for m in models {
        let base = mesh.positions.len() as u32;
        let g = &m.mesh;
        mesh.positions.extend(
            g.positions
                .chunks_exact(3)
                .map(|p| [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])]),
        );
        if g.normals.len() == g.positions.len() {
            mesh.normals.extend(
                g.normals
                    .chunks_exact(3)
                    .map(|p| [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])]),
            );
        } else {
            have_normals = false;
        }
        mesh.triangles.extend(
            g.indices
                .chunks_exact(3)
                .map(|t| [t[0] + base, t[1] + base, t[2] + base]),
        );
    }
    if mesh.triangles.is_empty() {
        return Err(fail("no triangles".into()));
    }
    if !have_normals {
        mesh.compute_normals();
    }
    mesh.validate().map_err(|e| fail(e.to_string()))?;
    Ok(mesh)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_class_builds() {
        for class in [
            "bottle",
            "tvmonitor",
            "chair",
            "pottedplant",
            "box",
            "cylinder",
            "sphere",
        ] {
            let cfg = ObjectConfig {
                class: ObjectClass::from_name(class).unwrap(),
                ..ObjectConfig::default()
            };
            let parts = build(&cfg, Path::new("x.toml")).unwrap();
            assert!(!parts.is_empty());
            for p in parts {
                p.mesh.validate().unwrap();
            }
        }
    }

    #[test]
    fn obj_files_load_and_fail_clearly() {
        let dir = std::env::temp_dir().join(format!("vservo-obj-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("tri.obj");
        std::fs::write(&f, "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\n").unwrap();
        let m = load_obj(&f).unwrap();
        assert_eq!(m.triangles.len(), 2);
        let png = dir.join("t.png");
        image::RgbImage::from_pixel(4, 2, image::Rgb([255, 0, 0]))
            .save(&png)
            .unwrap();
        let t = load_texture(&png).unwrap();
        assert_eq!((t.width, t.height), (4, 2));
        assert_eq!(t.texels[0], [1.0, 0.0, 0.0]);
        let cfg = ObjectConfig {
            class: ObjectClass::Box,
            texture: Some(png.to_string_lossy().into_owned()),
            ..ObjectConfig::default()
        };
        assert!(matches!(
            build(&cfg, Path::new("x.toml")).unwrap()[0].albedo,
            Albedo::Texture { .. }
        ));
        let e = load_obj(&dir.join("none.obj")).unwrap_err();
        assert!(e.to_string().contains("none.obj"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
