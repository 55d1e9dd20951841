//! Monte Carlo workspace (the paper's Fig. 34): `N` configurations drawn uniformly within the
//! joint limits, each mapped by FK to a point of the chosen frame (flange by default).
//!
//! Sampling runs in parallel (rayon) in fixed chunks of [`CHUNK`] samples, chunk `k` drawing from
//! ChaCha8 stream `k` of the seed, so the cloud is identical for any thread count. Continuous
//! joints (infinite limits) are drawn in [−π, π).

use crate::chain::{Chain, DOF};
use crate::error::{Error, Result};
use crate::kinematics::Frame;
use crate::math::{JointVec, Real, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::fmt::Write as _;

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
