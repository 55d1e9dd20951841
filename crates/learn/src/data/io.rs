//! Reading the planner's dataset files: CSV (plain, header first) or Parquet with the columns
//! `traj_id, step, t, x, y, z`. The schema, the checks (finite values, consecutive steps) and
//! the reader itself belong to [`vservo_plan::dataset`], the one owner of the plan → learn
//! contract; this module only turns its tracks into [`Dataset`].

use std::path::Path;

use super::{Dataset, Trajectory};
use crate::error::{Error, Result};

/// Loads a dataset by extension: `.parquet`/`.pq` as Parquet, anything else as CSV (see
/// [`vservo_plan::dataset::read`]).
pub fn load_dataset(path: &Path) -> Result<Dataset> {
    Ok(from_file(vservo_plan::dataset::read(path)?))
}

/// Parses dataset CSV text; `path` is only used in error messages.
pub fn parse_csv(text: &str, path: &Path) -> Result<Dataset> {
    Ok(from_file(vservo_plan::dataset::parse_csv(text, path)?))
}

fn from_file(f: vservo_plan::dataset::DatasetFile) -> Dataset {
    Dataset {
        trajectories: f
            .tracks
            .into_iter()
            .map(|t| Trajectory {
                id: t.id,
                t: t.t,
                p: t.xyz,
            })
            .collect(),
    }
}

/// Checks that `ds` is usable: at least one trajectory, unique ids, finite values (a dataset
/// built in code skips the file reader's checks).
pub fn check(ds: &Dataset) -> Result<()> {
    if ds.trajectories.is_empty() {
        return Err(Error::Dataset("no trajectories".into()));
    }
    let mut ids = std::collections::HashSet::new();
    for tr in &ds.trajectories {
        if !ids.insert(tr.id) {
            return Err(Error::Dataset(format!(
                "trajectory id {} appears twice",
                tr.id
            )));
        }
        if let Some(k) = tr.p.iter().position(|p| p.iter().any(|v| !v.is_finite())) {
            return Err(Error::Dataset(format!(
                "trajectory {} sample {k}: non-finite position {:?}",
                tr.id, tr.p[k]
            )));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_roundtrip_with_extra_columns() {
        let text = "traj_id,step,t,x,y,z,q1\n1,1,0.05,1,2,3,9\n1,0,0,0,0,0,9\n0,0,0,5,5,5,9\n";
        let ds = parse_csv(text, Path::new("x.csv")).unwrap();
        assert_eq!(ds.trajectories.len(), 2);
        assert_eq!(ds.trajectories[0].id, 1);
        assert_eq!(ds.trajectories[0].p, vec![[0.0; 3], [1.0, 2.0, 3.0]]);
        assert_eq!(ds.rows(), 3);
        assert!(check(&ds).is_ok());
    }

    #[test]
    fn csv_errors_name_file_line_and_column() {
        let e = parse_csv("traj_id,step,t,x,y\n", Path::new("d.csv")).unwrap_err();
        assert!(e.to_string().contains("missing column `z`"), "{e}");
        let e = parse_csv("traj_id,step,t,x,y,z\n0,0,0,1,zz,3\n", Path::new("d.csv")).unwrap_err();
        assert!(
            e.to_string().contains("d.csv:2") && e.to_string().contains("column y"),
            "{e}"
        );
        let e = parse_csv(
            "traj_id,step,t,x,y,z\n0,0,0,1,1,1\n0,2,0,1,1,1\n",
            Path::new("d.csv"),
        )
        .unwrap_err();
        assert!(e.to_string().contains("step 1 is missing"), "{e}");
    }
}
