//! Training: seeded shuffles, grid flips, Adam with a warm-up and a cosine decay, a validation
//! loss per epoch, a checkpoint after every epoch (so a stopped run resumes from the last one,
//! Adam's moments included).

use std::path::Path;
use std::time::Instant;

use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::calibrate::{Platt, match_frame};
use crate::checkpoint::{self, CheckpointError, EpochRecord, Manifest};
use crate::decode::DecodeOptions;
use crate::grid::FEATURES;
use crate::loss::{BatchTargets, loss};
use crate::model::Net;
use crate::target::{Flip, REGRESSION, TrainBox, assign};

/// Steps of linear learning-rate warm-up.
const WARMUP_STEPS: usize = 50;
/// The learning rate at the last step, as a fraction of the peak.
const FINAL_LR_FRACTION: f64 = 0.1;

/// One training frame: its feature grid and its boxes.
#[derive(Debug, Clone)]
pub struct Sample {
    /// `[FEATURES, n, n]` as [`crate::BevEncoder`] makes it.
    pub features: Vec<f32>,
    /// The boxes to learn.
    pub boxes: Vec<TrainBox>,
}

/// Where training is, for a progress display.
#[derive(Debug, Clone, Copy)]
pub struct Progress {
    /// 1-based epoch.
    pub epoch: usize,
    /// Steps done in this epoch.
    pub step: usize,
    /// Steps per epoch.
    pub steps: usize,
    /// The last step's loss.
    pub loss: f64,
}

/// The learning rate at optimizer step `step` of `total`.
fn learning_rate(peak: f64, step: usize, total: usize) -> f64 {
    if step < WARMUP_STEPS {
        return peak * (step + 1) as f64 / WARMUP_STEPS as f64;
    }
    let t = (step - WARMUP_STEPS) as f64 / (total.saturating_sub(WARMUP_STEPS).max(1)) as f64;
    let cos = 0.5 * (1.0 + (std::f64::consts::PI * t.min(1.0)).cos());
    peak * (FINAL_LR_FRACTION + (1.0 - FINAL_LR_FRACTION) * cos)
}

/// Inputs and targets of a batch as tensors.
fn batch(
    manifest: &Manifest,
    samples: &[&Sample],
    flips: &[Flip],
    device: &Device,
) -> (Tensor<4>, BatchTargets) {
    let n = manifest.grid.cells();
    let s = manifest.model.out_stride;
    let m = n / s;
    let b = samples.len();
    let mut x = Vec::with_capacity(b * FEATURES * n * n);
    let mut hm = Vec::with_capacity(b * m * m);
    let mut reg = Vec::with_capacity(b * REGRESSION * m * m);
    let mut mask = Vec::with_capacity(b * m * m);
    let mut objects = 0;
    for (sample, flip) in samples.iter().zip(flips) {
        x.extend(flip.apply_features(&sample.features, n));
        let boxes: Vec<TrainBox> = sample.boxes.iter().map(|bx| flip.apply_box(bx)).collect();
        let t = assign(&manifest.grid, s, &boxes);
        hm.extend(t.heatmap);
        reg.extend(t.regression);
        mask.extend(t.mask);
        objects += t.objects;
    }
    let t4 = |v: Vec<f32>, c: usize, side: usize| {
        Tensor::<4>::from_data(TensorData::new(v, [b, c, side, side]), device)
    };
    (
        t4(x, FEATURES, n),
        BatchTargets {
            heatmap: t4(hm, 1, m),
            regression: t4(reg, REGRESSION, m),
            mask: t4(mask, 1, m),
            objects,
        },
    )
}

/// Mean loss of `net` (inference mode) over `samples`, unflipped.
pub fn evaluate_loss(net: &Net, manifest: &Manifest, samples: &[Sample], device: &Device) -> f64 {
    let mut total = 0.0;
    for chunk in samples.chunks(manifest.train.batch_size.max(1)) {
        let refs: Vec<&Sample> = chunk.iter().collect();
        let flips = vec![Flip::default(); refs.len()];
        let (x, t) = batch(manifest, &refs, &flips, device);
        let l: f32 = loss(net.forward(x), &t).total.into_scalar();
        total += f64::from(l) * chunk.len() as f64;
    }
    total / samples.len().max(1) as f64
}

/// Trains `net` (on an autodiff `device`) from `manifest.epochs_done` to
/// `manifest.epochs_planned`, saving the checkpoint in `dir` after every epoch. `progress` is
/// called after every step. Returns the trained net.
pub fn train(
    net: Net,
    manifest: &mut Manifest,
    dir: &Path,
    samples: &[Sample],
    val: &[Sample],
    device: &Device,
    mut progress: impl FnMut(Progress),
) -> Result<Net, CheckpointError> {
    let cfg = manifest.train;
    let bs = cfg.batch_size.max(1);
    let steps_per_epoch = samples.len().div_ceil(bs);
    let total_steps = steps_per_epoch * manifest.epochs_planned;
    // A run resumed from the checkpoint in `dir` continues Adam's moments from where it stopped;
    // any other (a new run, one started from another checkpoint's weights) starts them afresh.
    let mut net = checkpoint::canonical_param_ids(net);
    let mut optim = checkpoint::resume_optimizer(dir, manifest, AdamConfig::new().init())?;
    for epoch in manifest.epochs_done + 1..=manifest.epochs_planned {
        let started = Instant::now();
        // The epoch's own seed: a resumed run shuffles and flips as the uninterrupted one.
        let mut rng =
            ChaCha8Rng::seed_from_u64(cfg.seed ^ (epoch as u64).wrapping_mul(0x9E37_79B9));
        let mut order: Vec<usize> = (0..samples.len()).collect();
        order.shuffle(&mut rng);
        let (mut sum, mut sum_hm, mut sum_reg) = (0.0, 0.0, 0.0);
        for (k, idx) in order.chunks(bs).enumerate() {
            let refs: Vec<&Sample> = idx.iter().map(|&i| &samples[i]).collect();
            let flips: Vec<Flip> = refs
                .iter()
                .map(|_| {
                    if cfg.augment {
                        Flip::nth(rng.gen_range(0..8))
                    } else {
                        Flip::default()
                    }
                })
                .collect();
            let (x, t) = batch(manifest, &refs, &flips, device);
            let l = loss(net.forward(x), &t);
            let grads = GradientsParams::from_grads(l.total.backward(), &net);
            let lr = learning_rate(cfg.learning_rate, manifest.steps_done, total_steps);
            net = optim.step(lr, net, grads);
            manifest.steps_done += 1;
            let total = f64::from(l.total.into_scalar::<f32>());
            sum += total;
            sum_hm += f64::from(l.heatmap.into_scalar::<f32>());
            sum_reg += f64::from(l.regression.into_scalar::<f32>());
            progress(Progress {
                epoch,
                step: k + 1,
                steps: steps_per_epoch,
                loss: total,
            });
        }
        let steps = steps_per_epoch.max(1) as f64;
        // The net in inference mode, for the held-out loss and (after the last epoch) calibration.
        let plain = net.valid();
        let plain_device = device.clone().without_autodiff();
        let val_loss =
            (!val.is_empty()).then(|| evaluate_loss(&plain, manifest, val, &plain_device));
        manifest.epochs_done = epoch;
        manifest.history.push(EpochRecord {
            epoch,
            train_loss: sum / steps,
            train_heatmap_loss: sum_hm / steps,
            train_regression_loss: sum_reg / steps,
            val_loss,
            seconds: started.elapsed().as_secs_f64(),
        });
        if epoch == manifest.epochs_planned {
            manifest.calibration = calibrate(&plain, manifest, val, &plain_device);
        }
        checkpoint::save_training(dir, &net, &optim, manifest)?;
    }
    Ok(net)
}

/// Lowest peak kept when fitting the calibration (below it boxes are noise either way).
const CALIBRATION_MIN_PEAK: f32 = 0.01;

/// The score calibration of `plain` (inference mode, on the plain `device`) on the held-out frames.
fn calibrate(plain: &Net, manifest: &Manifest, val: &[Sample], device: &Device) -> Option<Platt> {
    let options = DecodeOptions {
        score_threshold: CALIBRATION_MIN_PEAK,
        ..DecodeOptions::default()
    };
    let pairs: Vec<(f32, bool)> = val
        .iter()
        .flat_map(|s| {
            let d = crate::detect_raw(plain, manifest, &s.features, &options, device);
            match_frame(&d, &s.boxes)
        })
        .collect();
    Platt::fit(&pairs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn learning_rate_warms_up_then_decays_to_a_tenth() {
        let peak = 1e-3;
        assert!((learning_rate(peak, 0, 1000) - peak / 50.0).abs() < 1e-12);
        assert!((learning_rate(peak, 49, 1000) - peak).abs() < 1e-12);
        assert!((learning_rate(peak, 50, 1000) - peak).abs() < 1e-12);
        assert!((learning_rate(peak, 1000, 1000) - 0.1 * peak).abs() < 1e-12);
        assert!(
            learning_rate(peak, 500, 1000) < peak && learning_rate(peak, 500, 1000) > 0.1 * peak
        );
    }
}
