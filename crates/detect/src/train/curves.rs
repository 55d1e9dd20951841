//! Training curves: validation mAP and the last decoder layer's losses against training time,
//! for one run or several side by side (`vservo detect history`, and `history.png` beside every
//! `history.json` that [`super::train`] writes).
//!
//! The x axis is training time in minutes, the epochs' own clocks summed (the training passes;
//! start-up and the validation after each epoch excluded), each point at the end of its epoch.
//! Runs that continue one another (a whole-frame run, then a fine-tuning from it) can be
//! *chained*: each starts where the one before it ended, so the figure is mAP against the total
//! time spent.

use super::EpochStats;
use crate::error::{Error, Result};
use std::path::{Path, PathBuf};
use vservo_plot::{Panel, Series, figure};

/// One run's per-epoch statistics and the name its curves are labelled with.
#[derive(Debug, Clone, PartialEq)]
pub struct History {
    /// Legend label.
    pub name: String,
    /// The epochs, in order.
    pub epochs: Vec<EpochStats>,
}

impl History {
    /// Reads a run's history from `path`: a `history.json` file, a training output folder
    /// (its `history.json`, else its `checkpoint/state.json`, which an unfinished run has), or
    /// a checkpoint folder (its `state.json`). Named by the folder (or file stem).
    ///
    /// # Errors
    /// No history there, an unreadable or malformed file, or a history without epochs.
    pub fn read(path: &Path) -> Result<Self> {
        let file = Self::locate(path).ok_or_else(|| Error::Invalid {
            what: "training history".into(),
            value: path.display().to_string(),
            expected: "a history.json, or a folder with history.json or checkpoint/state.json"
                .into(),
        })?;
        let text = std::fs::read_to_string(&file).map_err(Error::io(&file))?;
        let bad = |e: String| Error::Invalid {
            what: "training history".into(),
            value: format!("{}: {e}", file.display()),
            expected: "a JSON list of epochs (history.json) or a checkpoint state".into(),
        };
        let value: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
        let list = match value {
            serde_json::Value::Object(mut m) => m.remove("history").unwrap_or_default(),
            v => v,
        };
        let epochs: Vec<EpochStats> =
            serde_json::from_value(list).map_err(|e| bad(e.to_string()))?;
        if epochs.is_empty() {
            return Err(bad("no epoch".into()));
        }
        if let Some(e) = epochs
            .iter()
            .find(|e| !(e.seconds.is_finite() && e.seconds >= 0.0))
        {
            return Err(bad(format!("epoch {} lasted {} s", e.epoch, e.seconds)));
        }
        Ok(Self {
            name: Self::name_of(path),
            epochs,
        })
    }

    fn locate(path: &Path) -> Option<PathBuf> {
        if path.is_file() {
            return Some(path.to_path_buf());
        }
        [
            path.join("history.json"),
            path.join("checkpoint").join("state.json"),
            path.join("state.json"),
        ]
        .into_iter()
        .find(|p| p.is_file())
    }

    fn name_of(path: &Path) -> String {
        let p = if path.is_file() {
            path.with_extension("")
        } else {
            path.to_path_buf()
        };
        let name = p.file_name().map(|n| n.to_string_lossy().into_owned());
        match (name.as_deref(), p.parent().and_then(Path::file_name)) {
            // models/small-detr/history.json → "small-detr"; a stem of its own otherwise.
            (Some("history" | "state" | "checkpoint"), Some(parent)) => {
                parent.to_string_lossy().into_owned()
            }
            (Some(n), _) => n.to_string(),
            (None, _) => path.display().to_string(),
        }
    }

    /// Training minutes at the end of each epoch, starting from `start_min`.
    #[must_use]
    pub fn end_minutes(&self, start_min: f64) -> Vec<f64> {
        let mut t = start_min * 60.0;
        self.epochs
            .iter()
            .map(|e| {
                t += e.seconds;
                t / 60.0
            })
            .collect()
    }

    /// Total training minutes.
    #[must_use]
    pub fn minutes(&self) -> f64 {
        self.epochs.iter().map(|e| e.seconds).sum::<f64>() / 60.0
    }

    /// The best validation mAP and its epoch; `None` without validation.
    #[must_use]
    pub fn best_val_map(&self) -> Option<(usize, f64)> {
        self.epochs
            .iter()
            .filter_map(|e| e.val_map.map(|v| (e.epoch, v)))
            .max_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// The run in a few numbers (what `vservo detect history` prints).
    #[must_use]
    pub fn summary(&self) -> HistorySummary {
        let best = self.best_val_map();
        let last = self.epochs.last();
        HistorySummary {
            name: self.name.clone(),
            epochs: self.epochs.len(),
            minutes: self.minutes(),
            best_val_map: best.map(|b| b.1),
            best_epoch: best.map(|b| b.0),
            final_val_map: last.and_then(|e| e.val_map),
            final_loss_ce: last.map(|e| e.loss_ce),
        }
    }
}

/// A run's [`History::summary`].
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct HistorySummary {
    /// Legend label.
    pub name: String,
    /// Epochs recorded.
    pub epochs: usize,
    /// Training minutes.
    pub minutes: f64,
    /// The best validation mAP, when validated.
    pub best_val_map: Option<f64>,
    /// Its epoch (0-based).
    pub best_epoch: Option<usize>,
    /// The last epoch's validation mAP.
    pub final_val_map: Option<f64>,
    /// The last epoch's class loss.
    pub final_loss_ce: Option<f64>,
}

/// Draws validation mAP, class loss, L1 box loss and GIoU loss against training minutes for
/// `runs` (one series per run in every panel; chained when `chain`, see the module doc) and
/// writes the PNG to `path` atomically. A run without validation has no mAP curve.
///
/// # Errors
/// No run, or drawing or writing fails.
pub fn plot_history(runs: &[History], chain: bool, path: &Path) -> Result<()> {
    if runs.is_empty() {
        return Err(Error::Plot(vservo_plot::Error::Empty(format!(
            "{}: no run to draw",
            path.display()
        ))));
    }
    type Pick = fn(&EpochStats) -> Option<f64>;
    let panels: [(&str, &str, Pick); 4] = [
        ("validation mAP@0.5 (VOC07)", "mAP", |e| e.val_map),
        ("class loss, last layer", "cross-entropy", |e| {
            Some(e.loss_ce)
        }),
        ("box L1 loss, last layer", "L1", |e| Some(e.loss_bbox)),
        ("GIoU loss, last layer", "1 − GIoU", |e| Some(e.loss_giou)),
    ];
    let mut start = 0.0;
    let mut times = Vec::with_capacity(runs.len());
    for r in runs {
        times.push(r.end_minutes(start));
        if chain {
            start += r.minutes();
        }
    }
    let panels: Vec<Panel> = panels
        .iter()
        .map(|(title, y, pick)| {
            runs.iter().zip(&times).fold(
                Panel::new(*title, "training time (min)", *y),
                |p, (r, t)| {
                    let pts: Vec<(f64, f64)> = r
                        .epochs
                        .iter()
                        .zip(t)
                        .filter_map(|(e, &t)| pick(e).map(|v| (t, v)))
                        .collect();
                    p.with(Series::line(r.name.clone(), pts))
                },
            )
        })
        .collect();
    let best = runs
        .iter()
        .filter_map(|r| r.best_val_map().map(|b| b.1))
        .reduce(f64::max);
    let total: f64 = if chain {
        start
    } else {
        runs.iter().map(History::minutes).fold(0.0, f64::max)
    };
    let title = match best {
        Some(b) => format!("training curves: best validation mAP {b:.3}, {total:.0} min"),
        None => format!("training curves: {total:.0} min (no validation set)"),
    };
    figure(path, &title, &panels, 2, (560, 380))?;
    Ok(())
}

/// Reads each of `paths` ([`History::read`]), names them `names` (when given, one per path),
/// draws them into `out` ([`plot_history`]) and returns them (`vservo detect history`).
///
/// # Errors
/// As [`History::read`] and [`plot_history`]; names given but not one per path.
pub fn history_figure(
    paths: &[PathBuf],
    names: &[String],
    chain: bool,
    out: &Path,
) -> Result<Vec<History>> {
    if !names.is_empty() && names.len() != paths.len() {
        return Err(Error::Invalid {
            what: "run names".into(),
            value: format!("{} names for {} runs", names.len(), paths.len()),
            expected: "one name per run, or none".into(),
        });
    }
    let mut runs = paths
        .iter()
        .map(|p| History::read(p))
        .collect::<Result<Vec<_>>>()?;
    for (r, n) in runs.iter_mut().zip(names) {
        r.name.clone_from(n);
    }
    plot_history(&runs, chain, out)?;
    Ok(runs)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn epoch(i: usize, seconds: f64, val: Option<f64>) -> EpochStats {
        EpochStats {
            epoch: i,
            loss: 10.0 - i as f64,
            loss_ce: 2.0 - 0.1 * i as f64,
            loss_bbox: 0.3,
            loss_giou: 0.9,
            seconds,
            val_map: val,
        }
    }

    #[test]
    fn reads_folders_files_and_checkpoints_and_chains_time() {
        let dir = std::env::temp_dir().join(format!("vservo-curves-{}", std::process::id()));
        let run = dir.join("my-run");
        std::fs::create_dir_all(run.join("checkpoint")).unwrap();
        let h = vec![epoch(0, 60.0, Some(0.1)), epoch(1, 120.0, Some(0.3))];
        let state = serde_json::json!({"epoch": 2, "history": h, "seconds": 180.0});
        std::fs::write(run.join("checkpoint/state.json"), state.to_string()).unwrap();
        // An unfinished run: its checkpoint's state.
        let a = History::read(&run).unwrap();
        assert_eq!(a.name, "my-run");
        assert_eq!(a.epochs, h);
        assert_eq!(a.end_minutes(0.0), [1.0, 3.0]);
        assert_eq!(a.minutes(), 3.0);
        assert_eq!(a.best_val_map(), Some((1, 0.3)));
        assert_eq!(a.summary().final_val_map, Some(0.3));
        // A finished one: history.json wins, and the file names its folder.
        let h2 = vec![epoch(0, 30.0, None)];
        std::fs::write(
            run.join("history.json"),
            serde_json::to_string(&h2).unwrap(),
        )
        .unwrap();
        assert_eq!(History::read(&run).unwrap().epochs, h2);
        let f = History::read(&run.join("history.json")).unwrap();
        assert_eq!(f.name, "my-run");
        assert_eq!(f.end_minutes(3.0), [3.5]);
        let png = dir.join("c.png");
        plot_history(&[a.clone(), f.clone()], true, &png).unwrap();
        assert_eq!(&std::fs::read(&png).unwrap()[1..4], b"PNG");
        plot_history(&[f], false, &png).unwrap();
        assert!(plot_history(&[], false, &png).is_err());
        // Bad input: nothing there, not JSON, no epoch, a negative clock.
        assert!(History::read(&dir.join("nowhere")).is_err());
        let bad = dir.join("bad.json");
        for text in ["{", "[]", r#"{"history": []}"#] {
            std::fs::write(&bad, text).unwrap();
            assert!(History::read(&bad).is_err(), "{text}");
        }
        let neg = vec![epoch(0, -1.0, None)];
        std::fs::write(&bad, serde_json::to_string(&neg).unwrap()).unwrap();
        let e = History::read(&bad).unwrap_err().to_string();
        assert!(e.contains("epoch 0 lasted -1 s"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
