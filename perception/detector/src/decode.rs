//! From the net's output to boxes: heatmap peaks (a cell at least as high as its 8 neighbours,
//! CenterPoint's max-pool NMS), their regression decoded, then rotated BEV NMS.

use rsu_perception::geom::iou::{RotatedBox, bev_iou};

use crate::grid::GridSpec;
use crate::target::REGRESSION;

/// How boxes are read off the output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DecodeOptions {
    /// Peaks below this heatmap score are dropped.
    pub score_threshold: f32,
    /// At most this many peaks per frame are decoded (highest first).
    pub max_peaks: usize,
    /// A box overlapping a higher-scored kept box by more than this BEV IoU is dropped.
    pub nms_iou: f64,
}

impl Default for DecodeOptions {
    /// 0.05 (low: mAP wants the ranking, a consumer filters by score), 200 peaks, NMS at 0.2.
    fn default() -> Self {
        Self {
            score_threshold: 0.05,
            max_peaks: 200,
            nms_iou: 0.2,
        }
    }
}

/// One detected box (site frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    /// Centre, metres.
    pub center_m: [f32; 3],
    /// Length, width, height, metres.
    pub size_m: [f32; 3],
    /// Heading about +z, radians.
    pub yaw_rad: f32,
    /// Velocity, m/s.
    pub velocity_mps: [f32; 2],
    /// Heatmap score in 0..1.
    pub score: f32,
}

impl Detection {
    /// The box as a prior for discovery's point gathering (the velocity stays behind: the
    /// tracker estimates its own).
    pub fn prior(&self) -> rsu_perception::discovery::BoxPrior {
        rsu_perception::discovery::BoxPrior {
            centre: self.center_m.map(f64::from),
            length_m: self.size_m[0].into(),
            width_m: self.size_m[1].into(),
            height_m: self.size_m[2].into(),
            yaw: self.yaw_rad.into(),
            score: self.score.into(),
        }
    }

    fn rotated(&self) -> RotatedBox {
        RotatedBox {
            center_m: self.center_m.map(f64::from),
            length_m: self.size_m[0].into(),
            width_m: self.size_m[1].into(),
            height_m: self.size_m[2].into(),
            yaw_rad: self.yaw_rad.into(),
        }
    }
}

/// Decodes one frame: `heatmap` holds probabilities `[m, m]`, `regression` `[REGRESSION, m, m]`.
pub fn decode(
    grid: &GridSpec,
    stride: usize,
    heatmap: &[f32],
    regression: &[f32],
    options: &DecodeOptions,
) -> Vec<Detection> {
    let m = grid.cells() / stride;
    let cell = grid.cell_m * stride as f32;
    debug_assert_eq!(heatmap.len(), m * m);
    debug_assert_eq!(regression.len(), REGRESSION * m * m);
    let mut peaks = Vec::new();
    for r in 0..m {
        for c in 0..m {
            let v = heatmap[r * m + c];
            if v < options.score_threshold {
                continue;
            }
            let mut is_peak = true;
            'n: for dr in -1i64..=1 {
                for dc in -1i64..=1 {
                    let (rr, cc) = (r as i64 + dr, c as i64 + dc);
                    if (dr, dc) == (0, 0) || rr < 0 || cc < 0 || rr >= m as i64 || cc >= m as i64 {
                        continue;
                    }
                    let w = heatmap[rr as usize * m + cc as usize];
                    // Ties go to the first cell in row-major order, so a plateau gives one peak.
                    if w > v || (w == v && (rr, cc) < (r as i64, c as i64)) {
                        is_peak = false;
                        break 'n;
                    }
                }
            }
            if is_peak {
                peaks.push((v, r, c));
            }
        }
    }
    peaks.sort_by(|a, b| b.0.total_cmp(&a.0).then((a.1, a.2).cmp(&(b.1, b.2))));
    peaks.truncate(options.max_peaks);
    let reg = |k: usize, i: usize| regression[k * m * m + i];
    let mut kept: Vec<Detection> = Vec::new();
    for (score, r, c) in peaks {
        let i = r * m + c;
        let d = Detection {
            center_m: [
                (c as f32 + reg(0, i)) * cell - grid.range_m,
                (r as f32 + reg(1, i)) * cell - grid.range_m,
                reg(2, i),
            ],
            size_m: [
                reg(3, i).clamp(-3.0, 4.0).exp(),
                reg(4, i).clamp(-3.0, 4.0).exp(),
                reg(5, i).clamp(-3.0, 4.0).exp(),
            ],
            yaw_rad: reg(6, i).atan2(reg(7, i)),
            velocity_mps: [reg(8, i), reg(9, i)],
            score,
        };
        if !d
            .center_m
            .iter()
            .chain(&d.velocity_mps)
            .all(|v| v.is_finite())
        {
            continue;
        }
        let rb = d.rotated();
        if kept
            .iter()
            .all(|k| bev_iou(&k.rotated(), &rb) <= options.nms_iou)
        {
            kept.push(d);
        }
    }
    kept
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::target::{TrainBox, assign};

    #[test]
    fn decodes_assigned_targets_back_to_their_boxes() {
        let grid = GridSpec {
            range_m: 16.0,
            cell_m: 0.5,
            past_frames: 0,
        };
        let boxes = [
            TrainBox {
                center_m: [1.3, -2.2, 0.8],
                size_m: [4.5, 1.8, 1.6],
                yaw_rad: 0.4,
                velocity_mps: [3.0, -1.0],
            },
            TrainBox {
                center_m: [-9.0, 7.7, 1.5],
                size_m: [12.0, 2.5, 3.2],
                yaw_rad: -2.0,
                velocity_mps: [0.0, 0.0],
            },
        ];
        let t = assign(&grid, 2, &boxes);
        let d = decode(
            &grid,
            2,
            &t.heatmap,
            &t.regression,
            &DecodeOptions::default(),
        );
        assert_eq!(d.len(), 2, "{d:?}");
        for b in &boxes {
            let got = d
                .iter()
                .find(|x| (x.center_m[0] - b.center_m[0]).abs() < 1e-3)
                .expect("box decoded");
            assert!((got.center_m[1] - b.center_m[1]).abs() < 1e-3);
            assert!((got.size_m[0] - b.size_m[0]).abs() < 1e-3);
            assert!((got.yaw_rad - b.yaw_rad).abs() < 1e-4);
            assert_eq!(got.score, 1.0);
        }
    }

    #[test]
    fn rotated_nms_keeps_the_higher_of_two_overlapping_boxes() {
        let grid = GridSpec {
            range_m: 8.0,
            cell_m: 1.0,
            past_frames: 0,
        };
        let m = 16;
        let mut hm = vec![0f32; m * m];
        let mut reg = vec![0f32; REGRESSION * m * m];
        // Two peaks two cells apart, both decoding to long boxes along x: they overlap.
        for (c, s) in [(5, 0.9), (7, 0.6)] {
            let i = 8 * m + c;
            hm[i] = s;
            reg[3 * m * m + i] = 6f32.ln();
            reg[4 * m * m + i] = 2f32.ln();
            reg[5 * m * m + i] = 1.5f32.ln();
            reg[7 * m * m + i] = 1.0;
        }
        let d = decode(&grid, 1, &hm, &reg, &DecodeOptions::default());
        assert_eq!(d.len(), 1);
        assert_eq!(d[0].score, 0.9);
        let apart = DecodeOptions {
            nms_iou: 0.9,
            ..DecodeOptions::default()
        };
        assert_eq!(decode(&grid, 1, &hm, &reg, &apart).len(), 2);
    }
}
