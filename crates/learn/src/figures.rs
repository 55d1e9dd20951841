//! The prediction figures: training curves (the paper's Figs. 38-44), predicted against true
//! position (Fig. 45), which the bench's figures ([`crate::bench`]) reuse. Drawn with `vservo-plot`; every file
//! is written atomically by it.

use crate::error::Result;
use crate::eval::EvalReport;
use crate::train::EpochStats;
use std::path::Path;
use vservo_plot::{Panel, Series, figure};

/// Training curves of one or more runs into `path`: MSE (standardised, log scale) and
/// validation R² per epoch, train and validation.
pub fn training_curves(path: &Path, title: &str, runs: &[(String, Vec<EpochStats>)]) -> Result<()> {
    let mut mse = Panel::new("MSE (standardised) per epoch", "epoch", "MSE").log_y();
    let mut r2 = Panel::new("validation R² per epoch", "epoch", "R²");
    for (name, h) in runs {
        mse = mse
            .with(Series::line(
                format!("{name} train"),
                h.iter()
                    .map(|s| (s.epoch as f64 + 1.0, s.train_mse))
                    .collect(),
            ))
            .with(Series::line(
                format!("{name} val"),
                h.iter()
                    .map(|s| (s.epoch as f64 + 1.0, s.val_mse))
                    .collect(),
            ));
        r2 = r2
            .with(Series::line(
                format!("{name} R² displacement"),
                h.iter()
                    .map(|s| (s.epoch as f64 + 1.0, s.val_r2_disp))
                    .collect(),
            ))
            .with(Series::line(
                format!("{name} R² position"),
                h.iter()
                    .map(|s| (s.epoch as f64 + 1.0, s.val_r2_pos))
                    .collect(),
            ));
    }
    figure(path, title, &[mse, r2], 2, (620, 420))?;
    Ok(())
}

/// Predicted against true position at the last horizon step, per axis, for the report's
/// example trajectory (nothing is written when the report has no series).
pub fn prediction_plot(path: &Path, report: &EvalReport) -> Result<()> {
    let Some(s) = &report.series else {
        return Ok(());
    };
    let h = s.truth.len();
    let dt = if s.t.len() > 1 { s.t[1] - s.t[0] } else { 0.05 };
    let axes = ["x", "y", "z"];
    let panels: Vec<Panel> = (0..3)
        .map(|k| {
            Panel::new(
                format!(
                    "{} of trajectory {}, {:.2} s ahead",
                    axes[k],
                    s.traj_id,
                    h as f64 * dt
                ),
                "t (s)",
                format!("{} (m)", axes[k]),
            )
            .with(Series::line(
                "true",
                s.t.iter()
                    .zip(&s.truth[h - 1])
                    .map(|(t, p)| (t + h as f64 * dt, p[k]))
                    .collect(),
            ))
            .with(Series::line(
                "predicted",
                s.t.iter()
                    .zip(&s.pred[h - 1])
                    .map(|(t, p)| (t + h as f64 * dt, p[k]))
                    .collect(),
            ))
        })
        .collect();
    figure(
        path,
        &format!("{}: predicted vs true position (Fig. 45)", report.name),
        &panels,
        3,
        (520, 380),
    )?;
    Ok(())
}
