//! The train / validation / test split, by trajectory and never by row.
//!
//! Each trajectory's part is a function of its `traj_id` and the seed alone: with
//! `u = splitmix64(seed ⊕ splitmix64(id)) / 2⁶⁴ ∈ [0, 1)`, the trajectory is train when
//! `u < train`, validation when `u < train + val`, test otherwise. So a model trained on the
//! first N trajectories of a file evaluates honestly on any file that contains them: a
//! trajectory never changes part when others are added or removed. Part sizes are binomial
//! around the fractions (700 ± 14 of 1000 for 70 %).

use serde::{Deserialize, Serialize};

use super::Dataset;
use crate::error::{Error, Result};

/// Fractions of a by-trajectory split; the rest is test.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SplitConfig {
    /// Train fraction (default 0.7).
    pub train: f64,
    /// Validation fraction (default 0.1).
    pub val: f64,
    /// Seed of the hash (default 0).
    pub seed: u64,
}

impl Default for SplitConfig {
    fn default() -> Self {
        Self {
            train: 0.7,
            val: 0.1,
            seed: 0,
        }
    }
}

/// Which part a trajectory belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Part {
    /// Training.
    Train,
    /// Validation (early stopping, baseline tuning).
    Val,
    /// Test (reported numbers only).
    Test,
}

/// Trajectory indices (into [`Dataset::trajectories`]) of each part; saved with every model.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Split {
    /// Training trajectories.
    pub train: Vec<usize>,
    /// Validation trajectories (early stopping, baseline tuning).
    pub val: Vec<usize>,
    /// Test trajectories (reported numbers only).
    pub test: Vec<usize>,
}

fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl SplitConfig {
    /// Range checks: `train > 0`, `val ≥ 0`, `train + val < 1`.
    pub fn validate(&self) -> Result<()> {
        let ok = |f: f64| (0.0..1.0).contains(&f) && f.is_finite();
        if !ok(self.train) || !ok(self.val) || self.train + self.val >= 1.0 || self.train <= 0.0 {
            return Err(Error::InvalidConfig {
                field: "split",
                value: format!("{}/{}", self.train, self.val),
                expected: "train > 0, val >= 0, train + val < 1",
            });
        }
        Ok(())
    }

    /// The part of trajectory `id` (module doc).
    #[must_use]
    pub fn part(&self, id: i64) -> Part {
        let h = splitmix64(self.seed ^ splitmix64(id as u64));
        let u = (h >> 11) as f64 / (1u64 << 53) as f64;
        if u < self.train {
            Part::Train
        } else if u < self.train + self.val {
            Part::Val
        } else {
            Part::Test
        }
    }
}

/// Splits the trajectories of `ds` by id (module doc); every part must get at least one.
pub fn split_by_trajectory(ds: &Dataset, cfg: &SplitConfig) -> Result<Split> {
    cfg.validate()?;
    let mut s = Split {
        train: Vec::new(),
        val: Vec::new(),
        test: Vec::new(),
    };
    for (i, tr) in ds.trajectories.iter().enumerate() {
        match cfg.part(tr.id) {
            Part::Train => s.train.push(i),
            Part::Val => s.val.push(i),
            Part::Test => s.test.push(i),
        }
    }
    for (name, part) in [
        ("train", &s.train),
        ("validation", &s.val),
        ("test", &s.test),
    ] {
        if part.is_empty() {
            return Err(Error::Dataset(format!(
                "the {name} part is empty: {} trajectories are too few for a {}/{}/{} split \
                 (seed {})",
                ds.trajectories.len(),
                cfg.train,
                cfg.val,
                1.0 - cfg.train - cfg.val,
                cfg.seed
            )));
        }
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::synthetic;

    #[test]
    fn split_is_by_id_disjoint_seeded_and_stable_under_subsets() {
        let ds = synthetic(1000, 3, 0.05, 0);
        let s = split_by_trajectory(&ds, &SplitConfig::default()).unwrap();
        let n = |v: &Vec<usize>| v.len() as f64;
        assert!((n(&s.train) - 700.0).abs() < 50.0, "{}", s.train.len());
        assert!((n(&s.val) - 100.0).abs() < 30.0, "{}", s.val.len());
        let mut all: Vec<usize> = [s.train.clone(), s.val.clone(), s.test.clone()].concat();
        all.sort_unstable();
        assert_eq!(all, (0..1000).collect::<Vec<_>>());
        assert_eq!(
            s,
            split_by_trajectory(&ds, &SplitConfig::default()).unwrap()
        );
        let other = SplitConfig {
            seed: 1,
            ..SplitConfig::default()
        };
        assert_ne!(s, split_by_trajectory(&ds, &other).unwrap());
        // The first 300 trajectories keep their parts.
        let mut head = ds.clone();
        head.trajectories.truncate(300);
        let h = split_by_trajectory(&head, &SplitConfig::default()).unwrap();
        let below = |v: &Vec<usize>| v.iter().copied().filter(|&i| i < 300).collect::<Vec<_>>();
        assert_eq!(h.train, below(&s.train));
        assert_eq!(h.val, below(&s.val));
        assert_eq!(h.test, below(&s.test));
    }

    #[test]
    fn too_few_trajectories_is_a_clear_error() {
        let ds = synthetic(2, 30, 0.05, 0);
        let e = split_by_trajectory(&ds, &SplitConfig::default()).unwrap_err();
        assert!(e.to_string().contains("too few"), "{e}");
    }
}
