//! CenterPoint's losses: the penalty-reduced focal loss on the heatmap and a masked, weighted L1
//! on the regression at centre cells, both normalised by the number of objects.

use burn::prelude::*;
use burn::tensor::activation::sigmoid;

use crate::target::REGRESSION;

/// Weight of the regression loss against the heatmap's (CenterPoint: 0.25).
const REGRESSION_WEIGHT: f32 = 0.25;
/// Per-channel regression weights: offsets, z, sizes and yaw 1, velocity 0.2 (CenterPoint's
/// code weights).
const CHANNEL_WEIGHTS: [f32; REGRESSION] = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.2, 0.2];
/// Heatmap probabilities are clamped away from 0 and 1 before the logs.
const EPS: f32 = 1e-4;

/// A batch's loss and its two parts.
#[derive(Debug)]
pub struct Loss {
    /// The total, to back-propagate.
    pub total: Tensor<1>,
    /// The heatmap's focal loss.
    pub heatmap: Tensor<1>,
    /// The weighted regression loss (already scaled by its weight in the total).
    pub regression: Tensor<1>,
}

/// Targets of a batch as tensors: heatmap and mask `[B, 1, m, m]`, regression `[B, R, m, m]`.
#[derive(Debug, Clone)]
pub struct BatchTargets {
    /// Heatmap.
    pub heatmap: Tensor<4>,
    /// Regression.
    pub regression: Tensor<4>,
    /// Centre cells.
    pub mask: Tensor<4>,
    /// Objects in the batch.
    pub objects: usize,
}

/// The loss of the net's raw output `[B, 1 + R, m, m]` against `t`.
pub fn loss(output: Tensor<4>, t: &BatchTargets) -> Loss {
    let device = output.device();
    let norm = t.objects.max(1) as f32;
    let p = sigmoid(output.clone().narrow(1, 0, 1)).clamp(EPS, 1.0 - EPS);
    let pos = t.heatmap.clone().equal_elem(1.0).float();
    let neg_weight = t.heatmap.clone().neg().add_scalar(1.0).powi_scalar(4);
    let one_minus_p = p.clone().neg().add_scalar(1.0);
    let pos_loss = one_minus_p.clone().powi_scalar(2) * p.clone().log() * pos.clone();
    let neg_loss = p.powi_scalar(2) * one_minus_p.log() * neg_weight * pos.neg().add_scalar(1.0);
    let focal = (pos_loss + neg_loss).sum().neg().div_scalar(norm);

    let weights = Tensor::<1>::from_floats(CHANNEL_WEIGHTS, &device).reshape([1, REGRESSION, 1, 1]);
    let reg = output.narrow(1, 1, REGRESSION);
    let l1 = (reg - t.regression.clone()).abs() * t.mask.clone() * weights;
    let regression = l1.sum().div_scalar(norm).mul_scalar(REGRESSION_WEIGHT);
    Loss {
        total: focal.clone() + regression.clone(),
        heatmap: focal,
        regression,
    }
}
