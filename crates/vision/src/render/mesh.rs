//! Triangle meshes in their object frame: the [`Mesh`] type, its validation, and the primitive
//! builders (box, cylinder, sphere, …) the simulator places in its scenes.

use vservo_robot::math::Vec3;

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
