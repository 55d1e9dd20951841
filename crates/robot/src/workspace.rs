//! Monte Carlo workspace (the paper's Fig. 34): `N` configurations drawn uniformly within the
//! joint limits, each mapped by FK to a point of the chosen frame (flange by default).
//!
//! Sampling runs in parallel (rayon) in fixed chunks of [`CHUNK`] samples, chunk `k` drawing from
//! ChaCha8 stream `k` of the seed, so the cloud is identical for any thread count. Continuous
//! joints (infinite limits) are drawn in [−π, π).
//!
//! Output folder ([`Cloud::write_folder`], [`FILES`]): the points as CSV (`x,y,z`, m) and binary
//! PLY, a [`Summary`] as JSON, and beside them a PNG of three projections that the caller draws
//! from [`Cloud::thinned`] (plotting lives in `vservo-plot`, above this crate).

use crate::chain::{Chain, DOF};
use crate::error::{Error, Result};
use crate::kinematics::Frame;
use crate::math::{JointVec, Real, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;
use std::fmt::{self, Write as _};
use std::path::Path;

/// Points the projections' PNG shows at most ([`Cloud::for_plot`]): enough to see the shape,
/// fast to draw.
pub const PLOT_POINTS: usize = 50_000;

/// The files of a workspace folder: CSV, PLY, the projections' PNG and the JSON summary.
pub const FILES: [&str; 4] = [
    "workspace.csv",
    "workspace.ply",
    "workspace.png",
    "workspace.json",
];

/// What a sampled workspace amounts to: its bounds and reach, and the files of its folder.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// The robot's name.
    pub robot: String,
    /// The sampled frame.
    pub frame: Frame,
    /// Number of samples.
    pub samples: usize,
    /// The random seed.
    pub seed: u64,
    /// Component-wise minimum (m).
    pub min: [Real; 3],
    /// Component-wise maximum (m).
    pub max: [Real; 3],
    /// Largest distance from the base origin (m).
    pub max_reach: Real,
    /// Largest distance from the base z axis (m).
    pub max_radius: Real,
    /// The folder's files ([`FILES`] under the folder).
    pub files: Vec<String>,
}

impl Summary {
    /// The title of the projections' PNG.
    #[must_use]
    pub fn plot_title(&self) -> String {
        format!(
            "{} workspace of the {} ({} samples)",
            self.robot,
            self.frame.name(),
            self.samples
        )
    }
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{} samples of the {} of {}",
            self.samples,
            self.frame.name(),
            self.robot
        )?;
        for (axis, (lo, hi)) in ["x", "y", "z"].iter().zip(self.min.iter().zip(&self.max)) {
            writeln!(f, "  {axis} {lo:+.4} … {hi:+.4} m")?;
        }
        writeln!(
            f,
            "  max reach from the base origin {:.4} m, from the base axis {:.4} m",
            self.max_reach, self.max_radius
        )?;
        writeln!(f, "wrote {}", self.files.join(", "))
    }
}

/// Samples per parallel chunk (and per random stream).
pub const CHUNK: usize = 4096;

/// A sampled workspace.
#[derive(Debug, Clone, PartialEq)]
pub struct Cloud {
    /// Sampled points in the base frame (m).
    pub points: Vec<Vec3>,
    /// Component-wise minimum of the points (m).
    pub min: Vec3,
    /// Component-wise maximum of the points (m).
    pub max: Vec3,
    /// Largest distance from the base origin (m).
    pub max_reach: Real,
    /// Largest distance from joint 1's axis, the base z axis (m).
    pub max_radius: Real,
}

/// Draws `samples` configurations with `seed` and maps them through FK of `frame`.
pub fn sample(chain: &Chain, samples: usize, seed: u64, frame: Frame) -> Result<Cloud> {
    if samples == 0 {
        return Err(Error::InvalidModel(
            "the workspace needs at least one sample".into(),
        ));
    }
    let lim = chain.limits();
    let ranges: [(Real, Real); DOF] = std::array::from_fn(|i| {
        let l = lim[i];
        if l.min.is_finite() && l.max.is_finite() {
            (l.min, l.max)
        } else {
            (-std::f64::consts::PI, std::f64::consts::PI)
        }
    });
    let e_m_f = chain.e_m(frame);
    let mut points = vec![Vec3::zeros(); samples];
    points
        .par_chunks_mut(CHUNK)
        .enumerate()
        .for_each(|(k, chunk)| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            rng.set_stream(k as u64);
            for p in chunk {
                let q = JointVec::from_fn(|i, _| rng.random_range(ranges[i].0..ranges[i].1));
                *p = (chain.fk(&q) * e_m_f).translation.vector;
            }
        });
    let mut min = Vec3::repeat(Real::INFINITY);
    let mut max = Vec3::repeat(Real::NEG_INFINITY);
    let (mut max_reach, mut max_radius) = (0.0, 0.0);
    for p in &points {
        min = min.inf(p);
        max = max.sup(p);
        max_reach = p.norm().max(max_reach);
        max_radius = p.x.hypot(p.y).max(max_radius);
    }
    Ok(Cloud {
        points,
        min,
        max,
        max_reach,
        max_radius,
    })
}

impl Cloud {
    /// The summary of this cloud, sampled from `robot`'s `frame` with `seed`, for the folder `dir`.
    #[must_use]
    pub fn summary(&self, robot: &str, frame: Frame, seed: u64, dir: &Path) -> Summary {
        Summary {
            robot: robot.into(),
            frame,
            samples: self.points.len(),
            seed,
            min: [self.min.x, self.min.y, self.min.z],
            max: [self.max.x, self.max.y, self.max.z],
            max_reach: self.max_reach,
            max_radius: self.max_radius,
            files: FILES.map(|f| dir.join(f).display().to_string()).to_vec(),
        }
    }

    /// The points the projections' PNG draws: [`Cloud::thinned`] to [`PLOT_POINTS`].
    #[must_use]
    pub fn for_plot(&self) -> Vec<[Real; 3]> {
        self.thinned(PLOT_POINTS)
    }

    /// Every `⌈n / max⌉`-th point (at most about `max`, the first always), e.g. for a scatter plot
    /// that shows the shape without drawing every sample.
    #[must_use]
    pub fn thinned(&self, max: usize) -> Vec<[Real; 3]> {
        let step = self.points.len().div_ceil(max.max(1)).max(1);
        self.points
            .iter()
            .step_by(step)
            .map(|p| [p.x, p.y, p.z])
            .collect()
    }

    /// Writes `workspace.csv`, `workspace.ply` and `summary` as `workspace.json` into `dir`
    /// (created if needed), each atomically; the PNG of [`FILES`] is the caller's.
    ///
    /// # Errors
    /// [`Error::Write`] naming the file that could not be written.
    pub fn write_folder(&self, summary: &Summary, dir: &Path) -> Result<()> {
        vservo_io::write_atomic(&dir.join(FILES[0]), self.to_csv().as_bytes())?;
        vservo_io::write_atomic(&dir.join(FILES[1]), &self.to_ply())?;
        vservo_io::write_atomic_with(&dir.join(FILES[3]), |w| {
            serde_json::to_writer_pretty(w, summary)
        })?;
        Ok(())
    }

    /// The points as CSV with header `x,y,z` (m), shortest round-trip decimals.
    #[must_use]
    pub fn to_csv(&self) -> String {
        let mut s = String::with_capacity(self.points.len() * 60 + 8);
        s.push_str("x,y,z\n");
        for p in &self.points {
            let _ = writeln!(s, "{},{},{}", p.x, p.y, p.z);
        }
        s
    }

    /// The points as a binary little-endian PLY point cloud (`double x, y, z`).
    #[must_use]
    pub fn to_ply(&self) -> Vec<u8> {
        let header = format!(
            "ply\nformat binary_little_endian 1.0\ncomment vservo Monte Carlo workspace, metres, base frame\nelement vertex {}\nproperty double x\nproperty double y\nproperty double z\nend_header\n",
            self.points.len()
        );
        let mut out = Vec::with_capacity(header.len() + self.points.len() * 24);
        out.extend_from_slice(header.as_bytes());
        for p in &self.points {
            for v in [p.x, p.y, p.z] {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_folder_holds_the_cloud_and_its_summary() {
        let c = Chain::er20_1780(0.104).unwrap();
        let cloud = sample(&c, 1000, 7, Frame::Camera).unwrap();
        let dir = std::env::temp_dir().join(format!("vservo-ws-{}", std::process::id()));
        let summary = cloud.summary(c.name(), Frame::Camera, 7, &dir);
        cloud.write_folder(&summary, &dir).unwrap();
        let csv = std::fs::read_to_string(dir.join("workspace.csv")).unwrap();
        assert_eq!(csv.lines().count(), 1001);
        let ply = std::fs::read(dir.join("workspace.ply")).unwrap();
        assert!(ply.starts_with(b"ply\n") && ply.len() > 1000 * 24);
        let json: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.join("workspace.json")).unwrap()).unwrap();
        assert_eq!(json["frame"], "camera");
        assert_eq!(json["samples"], 1000);
        assert_eq!(json["max_reach"], cloud.max_reach);
        assert_eq!(
            json["files"][2],
            dir.join("workspace.png").display().to_string()
        );
        let text = summary.to_string();
        assert!(text.starts_with("1000 samples of the camera of "), "{text}");
        assert!(text.contains("workspace.json"), "{text}");
        // Thinning keeps at most about `max` points, the first one first.
        assert_eq!(cloud.thinned(250).len(), 250);
        assert_eq!(cloud.thinned(300).len(), 250);
        assert_eq!(cloud.thinned(5000).len(), 1000);
        assert_eq!(cloud.thinned(0).len(), 1);
        assert_eq!(
            cloud.thinned(10)[0],
            [cloud.points[0].x, cloud.points[0].y, cloud.points[0].z]
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bounds_and_determinism() {
        let c = Chain::er20_1780(0.104).unwrap();
        let a = sample(&c, 10_000, 3, Frame::Flange).unwrap();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let b = pool.install(|| sample(&c, 10_000, 3, Frame::Flange).unwrap());
        assert_eq!(a, b, "one thread and many give the same cloud");
        // Nothing beyond the geometric reach: shoulder at (0.2, 0.5) plus a2 + L3 + d6.
        let bound = 0.2 + 0.5f64.hypot(0.2) + 0.79 + 0.14f64.hypot(0.78) + 0.104;
        assert!(a.max_reach < bound, "{}", a.max_reach);
        assert!(
            a.max_radius > 1.6 && a.max_radius < 0.2 + 0.79 + 0.14f64.hypot(0.78) + 0.104 + 1e-9
        );
        assert!(a.min.z < 0.0 && a.max.z > 2.0);
        assert_eq!(a.to_csv().lines().count(), 10_001);
        let ply = a.to_ply();
        assert!(ply.starts_with(b"ply\n") && ply.len() > 240_000);
        assert!(sample(&c, 0, 1, Frame::Flange).is_err());
    }
}
