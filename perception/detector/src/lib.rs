//! rsu_detector: a CenterPoint-style bird's-eye-view vehicle detector, trained on the labels
//! `rsu label` writes (self-training) and run on new recordings (`rsu infer`).
//!
//! ```text
//! SyncFrame --BevEncoder--> [8, n, n] pillar planes --Net--> heatmap + regression [11, m, m]
//!        (this frame + a past frame)            (burn, CPU)          |
//!                                                       peaks, decode, rotated NMS -> boxes
//! ```
//! Dense pillars on a fixed grid around the site origin (no sparse convolutions: none exist in
//! Rust, and at an RSU's 50 m range a dense 128 x 128 grid is cheap). The backend is burn's
//! pure-Rust CPU backend (flex), so nothing here needs a GPU or a C++ library.
//! ROS-free, like rsu_perception: time and frames come in as arguments.

mod calibrate;
mod checkpoint;
mod decode;
mod grid;
mod loss;
mod model;
mod select;
mod target;
mod train;

pub use burn::prelude::Device;
pub use calibrate::{MATCH_DISTANCE_M, Platt, match_frame};
pub use checkpoint::{
    CheckpointError, EpochRecord, FORMAT, Manifest, TrainConfig, TrainedOn, load, save,
};
pub use decode::{DecodeOptions, Detection, decode};
pub use grid::{BevEncoder, FEATURES, GridSpec};
pub use model::{ModelConfig, Net};
pub use select::{CONFIDENT_SCORE, Candidate, FOUND_SCORE, least_confident, uncertainty};
pub use target::{Flip, REGRESSION, Targets, TrainBox, assign};
pub use train::{Progress, Sample, evaluate_loss, train};

use burn::prelude::*;
use burn::tensor::activation::sigmoid;

/// The CPU device the detector runs on (burn's flex backend).
pub fn cpu() -> Device {
    Device::flex()
}

/// A trained network ready to run on frames (inference mode).
#[derive(Debug)]
pub struct Detector {
    net: Net,
    manifest: Manifest,
    device: Device,
}

impl Detector {
    /// Loads the checkpoint in `dir` onto the CPU.
    pub fn load(dir: &std::path::Path) -> Result<Self, CheckpointError> {
        let device = cpu();
        let (net, manifest) = checkpoint::load(dir, &device)?;
        Ok(Self {
            net,
            manifest,
            device,
        })
    }

    /// A detector from a network in memory (e.g. just trained), in inference mode.
    pub fn from_net(net: &Net, manifest: Manifest) -> Self {
        Self {
            net: net.valid(),
            manifest,
            device: cpu(),
        }
    }

    /// The checkpoint's manifest.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// An encoder for this detector's grid (one per recording, fed every frame in order).
    pub fn encoder(&self) -> BevEncoder {
        BevEncoder::new(self.manifest.grid)
    }

    /// The boxes of one frame's feature grid (from [`Self::encoder`]), scored by the checkpoint's
    /// calibration when it has one; `options.score_threshold` applies to that score.
    pub fn detect(&self, features: &[f32], options: &DecodeOptions) -> Vec<Detection> {
        let Some(platt) = self.manifest.calibration else {
            return detect_raw(&self.net, &self.manifest, features, options, &self.device);
        };
        let raw = DecodeOptions {
            score_threshold: platt.inverse(options.score_threshold),
            ..*options
        };
        let mut d = detect_raw(&self.net, &self.manifest, features, &raw, &self.device);
        for x in &mut d {
            x.score = platt.apply(x.score);
        }
        d
    }
}

/// A detector run on a stream of frames: its encoder (which keeps the previous frame) and the
/// decoding options, as the box source of a detector-sourced pipeline (`source: detector` in
/// the discovery node and `rsu label`).
#[derive(Debug)]
pub struct FrameDetector {
    detector: Detector,
    encoder: BevEncoder,
    options: DecodeOptions,
    boxes: u64,
}

impl FrameDetector {
    /// Runs `detector` on every frame given, keeping boxes scored `options.score_threshold` and
    /// up (calibrated scores where the checkpoint has a calibration).
    pub fn new(detector: Detector, options: DecodeOptions) -> Self {
        Self {
            encoder: detector.encoder(),
            detector,
            options,
            boxes: 0,
        }
    }

    /// Loads the checkpoint in `dir` (as [`Detector::load`]) to keep boxes scored
    /// `score_threshold` and up, the other decoding options at their defaults.
    pub fn load(dir: &std::path::Path, score_threshold: f32) -> Result<Self, CheckpointError> {
        let options = DecodeOptions {
            score_threshold,
            ..DecodeOptions::default()
        };
        Ok(Self::new(Detector::load(dir)?, options))
    }

    /// The detector.
    pub fn detector(&self) -> &Detector {
        &self.detector
    }

    /// The boxes found so far, over every frame.
    pub fn boxes_found(&self) -> u64 {
        self.boxes
    }

    /// The detections of the next frame in stamp order.
    pub fn detect(&mut self, frame: &rsu_perception::sync::SyncFrame) -> Vec<Detection> {
        let features = self.encoder.encode(frame);
        let d = self.detector.detect(&features, &self.options);
        self.boxes += d.len() as u64;
        d
    }
}

impl rsu_perception::discovery::BoxSource for FrameDetector {
    fn boxes(
        &mut self,
        frame: &rsu_perception::sync::SyncFrame,
    ) -> Vec<rsu_perception::discovery::BoxPrior> {
        self.detect(frame).iter().map(Detection::prior).collect()
    }
}

/// The boxes of one frame with the heatmap peak as their score.
pub(crate) fn detect_raw(
    net: &Net,
    manifest: &Manifest,
    features: &[f32],
    options: &DecodeOptions,
    device: &Device,
) -> Vec<Detection> {
    let n = manifest.grid.cells();
    let s = manifest.model.out_stride;
    let m = n / s;
    let x = Tensor::<4>::from_data(
        TensorData::new(features.to_vec(), [1, FEATURES, n, n]),
        device,
    );
    let y = net.forward(x);
    let hm: Vec<f32> = sigmoid(y.clone().narrow(1, 0, 1))
        .into_data()
        .try_to_vec::<f32>()
        .unwrap_or_default();
    let reg: Vec<f32> = y
        .narrow(1, 1, REGRESSION)
        .into_data()
        .try_to_vec::<f32>()
        .unwrap_or_default();
    if hm.len() != m * m || reg.len() != REGRESSION * m * m {
        return Vec::new();
    }
    decode(&manifest.grid, s, &hm, &reg, options)
}
