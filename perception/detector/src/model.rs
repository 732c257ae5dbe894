//! The network: a small CenterPoint-style BEV backbone (three stages at strides 2, 4, 8), a neck
//! that brings every stage back to the output stride and concatenates them, and one shared head
//! producing the heatmap logit and the regression channels.

use burn::nn::conv::{Conv2d, Conv2dConfig, ConvTranspose2d, ConvTranspose2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, PaddingConfig2d};
use burn::prelude::*;
use burn::tensor::activation::relu;
use serde::{Deserialize, Serialize};

use crate::grid::FEATURES;
use crate::target::REGRESSION;

/// The heatmap bias at start: sigmoid(-2.19) = 0.1, CenterPoint's prior for a rare positive.
const HEATMAP_PRIOR_BIAS: f32 = -2.19;

/// Shape of the network.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// Channels of the first stage (the second has 2x, the third 4x).
    pub width: usize,
    /// Output cells per input cell along a side: 1 (full resolution) or 2.
    pub out_stride: usize,
}

impl Default for ModelConfig {
    /// Width 32 at output stride 2: on a 128 x 128 grid a 1-frame forward pass measured 31-43 ms
    /// on this 2-core CPU (burn's flex backend), under the 50 ms a frame may take.
    fn default() -> Self {
        Self {
            width: 32,
            out_stride: 2,
        }
    }
}

impl ModelConfig {
    /// Checks the values; the error names the key.
    pub fn validate(&self) -> Result<(), String> {
        if !(4..=256).contains(&self.width) {
            return Err(format!("width must be in 4..=256, got {}", self.width));
        }
        if !matches!(self.out_stride, 1 | 2) {
            return Err(format!(
                "out_stride must be 1 or 2, got {}",
                self.out_stride
            ));
        }
        Ok(())
    }
}

/// Conv 3x3, batch norm, ReLU.
#[derive(Module, Debug)]
struct ConvBnRelu {
    conv: Conv2d,
    bn: BatchNorm,
}

impl ConvBnRelu {
    fn new(input: usize, output: usize, stride: usize, device: &Device) -> Self {
        Self {
            conv: Conv2dConfig::new([input, output], [3, 3])
                .with_stride([stride, stride])
                .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                .with_bias(false)
                .init(device),
            bn: BatchNormConfig::new(output).init(device),
        }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        relu(self.bn.forward(self.conv.forward(x)))
    }
}

/// Transposed conv (upsampling by `factor`), batch norm, ReLU.
#[derive(Module, Debug)]
struct UpBnRelu {
    up: ConvTranspose2d,
    bn: BatchNorm,
}

impl UpBnRelu {
    fn new(input: usize, output: usize, factor: usize, device: &Device) -> Self {
        Self {
            up: ConvTranspose2dConfig::new([input, output], [factor, factor])
                .with_stride([factor, factor])
                .with_bias(false)
                .init(device),
            bn: BatchNormConfig::new(output).init(device),
        }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        relu(self.bn.forward(self.up.forward(x)))
    }
}

/// The detector network: `[B, FEATURES, n, n]` -> `[B, 1 + REGRESSION, n/s, n/s]` (channel 0 the
/// heatmap logit, then the regression channels of [`crate::target::REGRESSION`]).
#[derive(Module, Debug)]
pub struct Net {
    stem: ConvBnRelu,
    stage1: Vec<ConvBnRelu>,
    stage2: Vec<ConvBnRelu>,
    stage3: Vec<ConvBnRelu>,
    up1: Option<UpBnRelu>,
    up2: UpBnRelu,
    up3: UpBnRelu,
    shared: ConvBnRelu,
    heatmap: Conv2d,
    regression: Conv2d,
}

impl Net {
    /// A freshly initialised network.
    pub fn new(config: &ModelConfig, device: &Device) -> Self {
        let w = config.width;
        let s = config.out_stride;
        let stage = |input: usize, output: usize| {
            vec![
                ConvBnRelu::new(input, output, 2, device),
                ConvBnRelu::new(output, output, 1, device),
            ]
        };
        let heatmap = Conv2dConfig::new([2 * w, 1], [1, 1]).init(device);
        let bias = heatmap
            .bias
            .clone()
            .map(|b| b.map(|t| t.zeros_like().add_scalar(HEATMAP_PRIOR_BIAS)));
        Self {
            stem: ConvBnRelu::new(FEATURES, w, 1, device),
            stage1: stage(w, w),
            stage2: stage(w, 2 * w),
            stage3: stage(2 * w, 4 * w),
            // Stage 1 is at stride 2: at output stride 1 it is upsampled too.
            up1: (s == 1).then(|| UpBnRelu::new(w, w, 2, device)),
            up2: UpBnRelu::new(2 * w, w, 4 / s, device),
            up3: UpBnRelu::new(4 * w, w, 8 / s, device),
            shared: ConvBnRelu::new(3 * w, 2 * w, 1, device),
            heatmap: Conv2d { bias, ..heatmap },
            regression: Conv2dConfig::new([2 * w, REGRESSION], [1, 1]).init(device),
        }
    }

    /// The raw outputs `[B, 1 + REGRESSION, m, m]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let x = self.stem.forward(x);
        let f1 = self.stage1.iter().fold(x, |x, l| l.forward(x));
        let f2 = self.stage2.iter().fold(f1.clone(), |x, l| l.forward(x));
        let f3 = self.stage3.iter().fold(f2.clone(), |x, l| l.forward(x));
        let f1 = match &self.up1 {
            Some(up) => up.forward(f1),
            None => f1,
        };
        let neck = Tensor::cat(vec![f1, self.up2.forward(f2), self.up3.forward(f3)], 1);
        let h = self.shared.forward(neck);
        Tensor::cat(
            vec![self.heatmap.forward(h.clone()), self.regression.forward(h)],
            1,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn output_is_at_the_configured_stride_with_the_prior_heatmap() {
        let device = Device::flex();
        for out_stride in [1, 2] {
            let net = Net::new(
                &ModelConfig {
                    width: 4,
                    out_stride,
                },
                &device,
            );
            let y = net.forward(Tensor::zeros([2, FEATURES, 32, 32], &device));
            assert_eq!(
                y.dims(),
                [2, 1 + REGRESSION, 32 / out_stride, 32 / out_stride]
            );
            let hm: Vec<f32> = y
                .narrow(1, 0, 1)
                .into_data()
                .try_to_vec::<f32>()
                .expect("f32");
            // Zero input: batch norm (training statistics) zeroes the features, the bias remains.
            assert!(
                hm.iter().all(|v| (v - HEATMAP_PRIOR_BIAS).abs() < 1e-3),
                "{:?}",
                &hm[..4]
            );
        }
    }
}
