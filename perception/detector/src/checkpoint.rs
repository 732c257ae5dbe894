//! A checkpoint: a directory with the weights (`model.safetensors`, readable by any SafeTensors
//! tool), `checkpoint.json` (what the net is, what it was trained on, how far, its curves) and,
//! written by training, Adam's state (`optimizer.bpk`, burn's burnpack format: the moments of
//! every parameter and the step count), so a resumed run continues the optimisation where it
//! stopped rather than with fresh moments. Each is written to a temporary name and renamed,
//! the manifest last.
//!
//! Adam's state is keyed by parameter id, which SafeTensors does not store: every net this crate
//! trains or loads has its parameters numbered 1, 2, ... in module order
//! ([`canonical_param_ids`]), so the ids of a reloaded net are those the state was saved with.

use std::path::{Path, PathBuf};

use burn::module::{ModuleMapper, Param, ParamId};
use burn::optim::ModuleOptimizer;
use burn::prelude::*;
use burn::store::{ModuleSnapshot, SafetensorsStore};
use serde::{Deserialize, Serialize};

use crate::calibrate::Platt;
use crate::grid::GridSpec;
use crate::model::{ModelConfig, Net};

/// `checkpoint.json`'s format tag.
pub const FORMAT: &str = "rsu-detector/1";
const WEIGHTS: &str = "model.safetensors";
const MANIFEST: &str = "checkpoint.json";
const OPTIMIZER: &str = "optimizer.bpk";

/// What went wrong with a checkpoint.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// `checkpoint.json` is not one of ours.
    #[error("{path}: not an rsu detector checkpoint: {reason}")]
    Manifest {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The weights do not fit the network the manifest describes.
    #[error("{path}: weights do not match the network: {reason}")]
    Weights {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The optimizer's state could not be written or read.
    #[error("{path}: optimizer state: {reason}")]
    Optimizer {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
}

/// One bag a checkpoint was trained on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainedOn {
    /// The bag, as given.
    pub bag: String,
    /// Its labels file, as given.
    pub labels: String,
    /// Frames used for training.
    pub train_frames: usize,
    /// Frames held out for the validation loss.
    pub val_frames: usize,
    /// Boxes in the training frames (after the score filter).
    pub boxes: usize,
}

/// One epoch's figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpochRecord {
    /// 1-based epoch.
    pub epoch: usize,
    /// Mean training loss over the epoch's steps.
    pub train_loss: f64,
    /// Its heatmap (focal) part.
    pub train_heatmap_loss: f64,
    /// Its regression part.
    pub train_regression_loss: f64,
    /// Mean loss on the held-out frames (no augmentation), `None` without them.
    pub val_loss: Option<f64>,
    /// Wall time of the epoch, seconds.
    pub seconds: f64,
}

/// How a checkpoint was trained (kept so a resumed run trains the same way).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Frames per step.
    pub batch_size: usize,
    /// Peak learning rate (Adam), reached after the warm-up, decayed by a cosine to 10 %.
    pub learning_rate: f64,
    /// Labels below this score are not trained on.
    pub min_score: f64,
    /// Random flips and axis swaps of the grid.
    pub augment: bool,
    /// Seed of the shuffles and flips.
    pub seed: u64,
}

/// `checkpoint.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// [`FORMAT`].
    pub format: String,
    /// The input grid.
    pub grid: GridSpec,
    /// The network's shape.
    pub model: ModelConfig,
    /// How it is trained.
    pub train: TrainConfig,
    /// Epochs the run was asked for.
    pub epochs_planned: usize,
    /// Epochs done (the weights are those after this many).
    pub epochs_done: usize,
    /// Optimizer steps done.
    pub steps_done: usize,
    /// The bags and labels trained on.
    pub trained_on: Vec<TrainedOn>,
    /// One record per epoch done.
    pub history: Vec<EpochRecord>,
    /// The score calibration fitted on the held-out frames after the last epoch (`None`: too
    /// few held-out detections, or none held out; scores are then the heatmap peaks).
    #[serde(default)]
    pub calibration: Option<Platt>,
    /// The checkpoint whose weights training started from (`rsu train --init`, a self-training
    /// round warm-started from the one before, fine-tuning), `None` for random weights.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub initialized_from: Option<String>,
    /// The optimizer steps `optimizer.bpk` holds Adam's state after; a run resumed at exactly
    /// that many steps continues from it, any other starts fresh moments. `None`: no state
    /// saved (a checkpoint written before the state was, or by [`save`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub optimizer_steps: Option<usize>,
}

impl Manifest {
    /// Reads `DIR/checkpoint.json`.
    pub fn read(dir: &Path) -> Result<Self, CheckpointError> {
        let path = dir.join(MANIFEST);
        let text = std::fs::read_to_string(&path).map_err(|source| CheckpointError::Io {
            path: path.clone(),
            source,
        })?;
        let m: Self = serde_json::from_str(&text).map_err(|e| CheckpointError::Manifest {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        if m.format != FORMAT {
            return Err(CheckpointError::Manifest {
                path,
                reason: format!("format {:?}, expected {FORMAT:?}", m.format),
            });
        }
        m.grid
            .validate()
            .and_then(|()| m.model.validate())
            .map_err(|reason| CheckpointError::Manifest { path, reason })?;
        Ok(m)
    }

    /// Whether `DIR` holds a checkpoint (its manifest exists).
    pub fn exists(dir: &Path) -> bool {
        dir.join(MANIFEST).is_file()
    }
}

/// `path`'s I/O error mapper.
fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + use<> {
    let path = path.to_path_buf();
    move |source| CheckpointError::Io { path, source }
}

/// Writes the weights and the manifest into `dir` (created if needed).
pub fn save(dir: &Path, net: &Net, manifest: &Manifest) -> Result<(), CheckpointError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    write_weights(dir, net)?;
    write_manifest(dir, manifest)
}

/// Writes the weights, Adam's state `optim` and the manifest (its `optimizer_steps` set to its
/// `steps_done`) into `dir` (created if needed): a checkpoint a resumed run continues exactly.
pub fn save_training(
    dir: &Path,
    net: &Net,
    optim: &ModuleOptimizer,
    manifest: &mut Manifest,
) -> Result<(), CheckpointError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    write_weights(dir, net)?;
    let tmp = dir.join("optimizer.bpk.tmp");
    optim.save(&tmp).map_err(|e| CheckpointError::Optimizer {
        path: tmp.clone(),
        reason: e.to_string(),
    })?;
    let path = dir.join(OPTIMIZER);
    std::fs::rename(&tmp, &path).map_err(io(&path))?;
    manifest.optimizer_steps = Some(manifest.steps_done);
    write_manifest(dir, manifest)
}

/// `fresh` with Adam's state saved in `dir` loaded into it when `manifest` (read from `dir`) says
/// that state is after exactly its `steps_done` steps; else `fresh` as it is (no state saved, or
/// from another point of the run). The net it applies to must have [`canonical_param_ids`].
pub fn resume_optimizer(
    dir: &Path,
    manifest: &Manifest,
    fresh: ModuleOptimizer,
) -> Result<ModuleOptimizer, CheckpointError> {
    let path = dir.join(OPTIMIZER);
    if manifest.optimizer_steps != Some(manifest.steps_done) || !path.is_file() {
        return Ok(fresh);
    }
    fresh.load(&path).map_err(|e| CheckpointError::Optimizer {
        path,
        reason: e.to_string(),
    })
}

fn write_weights(dir: &Path, net: &Net) -> Result<(), CheckpointError> {
    let tmp = dir.join("model.safetensors.tmp");
    let mut store = SafetensorsStore::from_file(&tmp).overwrite(true);
    net.save_into(&mut store)
        .map_err(|e| CheckpointError::Weights {
            path: tmp.clone(),
            reason: format!("{e:?}"),
        })?;
    let weights = dir.join(WEIGHTS);
    std::fs::rename(&tmp, &weights).map_err(io(&weights))
}

fn write_manifest(dir: &Path, manifest: &Manifest) -> Result<(), CheckpointError> {
    let text = serde_json::to_string_pretty(manifest).map_err(|e| CheckpointError::Manifest {
        path: dir.join(MANIFEST),
        reason: e.to_string(),
    })?;
    let tmp = dir.join("checkpoint.json.tmp");
    std::fs::write(&tmp, text).map_err(io(&tmp))?;
    let path = dir.join(MANIFEST);
    std::fs::rename(&tmp, &path).map_err(io(&path))
}

/// Numbers `net`'s parameters 1, 2, ... in module order: the ids Adam's saved state is keyed by
/// (SafeTensors keeps names, not ids; a net built or loaded anew draws fresh ones).
pub fn canonical_param_ids(net: Net) -> Net {
    struct Numbering(u64);
    impl ModuleMapper for Numbering {
        fn map_float<const D: usize>(&mut self, mut param: Param<Tensor<D>>) -> Param<Tensor<D>> {
            self.0 += 1;
            param.id = ParamId::from(self.0);
            param
        }
    }
    net.map(&mut Numbering(0))
}

/// Loads a checkpoint's network onto `device` with its manifest.
pub fn load(dir: &Path, device: &Device) -> Result<(Net, Manifest), CheckpointError> {
    let manifest = Manifest::read(dir)?;
    let mut net = Net::new(&manifest.model, device);
    let path = dir.join(WEIGHTS);
    if !path.is_file() {
        return Err(CheckpointError::Io {
            path,
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "no weights file"),
        });
    }
    let mut store = SafetensorsStore::from_file(&path);
    let applied = net
        .load_from(&mut store)
        .map_err(|e| CheckpointError::Weights {
            path: path.clone(),
            reason: format!("{e:?}"),
        })?;
    let net = canonical_param_ids(net);
    if !applied.errors.is_empty() || !applied.missing.is_empty() || !applied.unused.is_empty() {
        return Err(CheckpointError::Weights {
            path,
            reason: format!(
                "{} errors, {} missing, {} unused tensors (first missing: {:?})",
                applied.errors.len(),
                applied.missing.len(),
                applied.unused.len(),
                applied.missing.first().map(|m| &m.0)
            ),
        });
    }
    Ok((net, manifest))
}
