//! What one run is: a scenario and the choices the command line makes over it (the detector,
//! the predictor, the seed).

use crate::error::{Error, Result};
use crate::predictor::PredictorChoice;
use crate::scenario::Scenario;
use serde::Serialize;
use std::path::Path;

/// Which detector a run uses.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DetectorChoice {
    /// The renderer's ground truth, with the scenario's corruption.
    Oracle,
    /// A DETR folder (Hugging Face layout, see `vservo_detect::hf`): `small-detr` names
    /// `models/small-detr` of this repository, any other value is a folder.
    Detr(std::path::PathBuf),
}

impl DetectorChoice {
    /// Parses a detector name: `oracle`, `small-detr` (the committed model, found by
    /// `vservo_models::find` from `models` on) or the path of a DETR folder.
    pub fn parse(s: &str, models: Option<&Path>) -> Result<Self> {
        match s {
            "oracle" => Ok(Self::Oracle),
            "" => Err(Error::Detector {
                name: s.into(),
                message: "empty detector name (available: oracle, small-detr, a DETR folder)"
                    .into(),
            }),
            other => {
                let dir =
                    vservo_detect::resolve_weights(other, models).map_err(|e| Error::Detector {
                        name: other.into(),
                        message: e.to_string(),
                    })?;
                if dir.join("config.json").is_file() {
                    Ok(Self::Detr(dir))
                } else {
                    Err(Error::Detector {
                        name: other.into(),
                        message: format!(
                            "not a detector name (oracle, small-detr) nor a DETR folder ({} has no config.json)",
                            dir.display()
                        ),
                    })
                }
            }
        }
    }

    /// Short name for reports.
    #[must_use]
    pub fn label(&self) -> String {
        match self {
            Self::Oracle => "oracle".into(),
            Self::Detr(dir) => crate::folder_label(dir),
        }
    }
}

/// One run: a scenario and the choices the command line makes over it.
#[derive(Debug, Clone)]
pub struct RunSpec {
    /// The scenario.
    pub scenario: Scenario,
    /// Seed of the start configuration, the target's start offset and its trajectory.
    pub seed: u64,
    /// The detector.
    pub detector: DetectorChoice,
    /// The predictor.
    pub predictor: PredictorChoice,
    /// Keep the animation frames.
    pub animate: bool,
}
