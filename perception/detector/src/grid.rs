//! The bird's-eye grid and the pillar features the detector sees.
//!
//! The grid is a square of side `2 * range_m` centred on the site origin (the intersection
//! centre), `cells` cells a side; row = y, column = x, both increasing with the site axes. Every
//! cell is a pillar: hand-computed statistics of the points that fall in it, in structure of
//! arrays (one plane per feature), as rsu_perception computes everything (no learned point
//! encoder: PointPillars' PointNet costs more than this CPU can spend per frame, and the
//! statistics below carry what a BEV vehicle detector needs: occupancy, height, extent).
//!
//! A past frame's occupancy and top height are stacked on the current frame's planes, so the net
//! can see motion (CenterPoint stacks sweeps for the same reason): without it a single frame says
//! nothing about velocity.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use rsu_perception::sync::SyncFrame;

/// Feature planes per cell (see [`BevEncoder`]).
pub const FEATURES: usize = 8;

/// Height scale of the z planes: z / `Z_SCALE_M` (site frame; vehicles and the ground sit within
/// a few metres of z = 0 at every site seen so far).
const Z_SCALE_M: f32 = 4.0;
/// Count at which the log-count plane reaches 1.
const COUNT_SATURATION: f32 = 64.0;
/// Points higher than this above their cell's lowest point count as "above ground level".
const ABOVE_LOWEST_M: f32 = 0.3;

/// The bird's-eye grid.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridSpec {
    /// Half the side of the square, metres (the grid covers `-range_m..range_m` in x and y).
    pub range_m: f32,
    /// Cell side, metres.
    pub cell_m: f32,
    /// Past frame stacked on the current one, in frames before it (0: none; its planes stay 0).
    pub past_frames: usize,
}

impl Default for GridSpec {
    /// 51.2 m (the evaluation's 50 m range and a margin), 0.8 m cells (128 x 128), the frame
    /// 0.3 s earlier at 10 Hz.
    fn default() -> Self {
        Self {
            range_m: 51.2,
            cell_m: 0.8,
            past_frames: 3,
        }
    }
}

impl GridSpec {
    /// Cells along a side.
    pub fn cells(&self) -> usize {
        (2.0 * self.range_m / self.cell_m).round() as usize
    }

    /// Checks the values; the error names the key.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.range_m.is_finite() && self.range_m > 0.0) {
            return Err(format!("range_m must be > 0, got {}", self.range_m));
        }
        if !(self.cell_m.is_finite() && self.cell_m > 0.0) {
            return Err(format!("cell_m must be > 0, got {}", self.cell_m));
        }
        let n = self.cells();
        if !(8..=1024).contains(&n) || !n.is_multiple_of(8) {
            return Err(format!(
                "2 * range_m / cell_m must be a multiple of 8 in 8..=1024 (the net halves it three times), got {n}"
            ));
        }
        if self.past_frames > 50 {
            return Err(format!(
                "past_frames must be <= 50, got {}",
                self.past_frames
            ));
        }
        Ok(())
    }

    /// The cell of a site-frame point, `None` outside the grid.
    pub fn cell_of(&self, x_m: f32, y_m: f32) -> Option<(usize, usize)> {
        let n = self.cells();
        let c = ((x_m + self.range_m) / self.cell_m).floor();
        let r = ((y_m + self.range_m) / self.cell_m).floor();
        if c >= 0.0 && r >= 0.0 && (c as usize) < n && (r as usize) < n {
            Some((r as usize, c as usize))
        } else {
            None
        }
    }
}

/// Turns synchronized frames, in order, into feature grids `[FEATURES, cells, cells]` (row-major,
/// plane after plane):
/// 0 log count, 1 top z, 2 lowest z, 3 mean z, 4 extent (top - lowest), 5 log count of points
/// more than 0.3 m above the cell's lowest, 6 log count and 7 top z of the past frame. Empty cells
/// are 0 in every plane (the count planes tell them from z = 0).
#[derive(Debug, Clone)]
pub struct BevEncoder {
    grid: GridSpec,
    /// (log count, top z) planes of recent frames, newest last.
    history: VecDeque<(Vec<f32>, Vec<f32>)>,
}

impl BevEncoder {
    /// An encoder with no history.
    pub fn new(grid: GridSpec) -> Self {
        Self {
            grid,
            history: VecDeque::new(),
        }
    }

    /// The grid.
    pub fn grid(&self) -> &GridSpec {
        &self.grid
    }

    /// Forgets the past frames (a new recording starts).
    pub fn reset(&mut self) {
        self.history.clear();
    }

    /// The features of the next frame (and remembers it as a past frame for the ones after).
    pub fn encode(&mut self, frame: &SyncFrame) -> Vec<f32> {
        let points = frame.clouds.iter().flat_map(|c| c.xyz_site.iter().copied());
        self.encode_points(points)
    }

    /// [`Self::encode`] of bare site-frame points.
    pub fn encode_points(&mut self, points: impl Iterator<Item = [f32; 3]> + Clone) -> Vec<f32> {
        let n = self.grid.cells();
        let plane = n * n;
        let mut count = vec![0u32; plane];
        let mut top = vec![f32::NEG_INFINITY; plane];
        let mut low = vec![f32::INFINITY; plane];
        let mut sum = vec![0f32; plane];
        for [x, y, z] in points.clone() {
            if !(x.is_finite() && y.is_finite() && z.is_finite()) {
                continue;
            }
            if let Some((r, c)) = self.grid.cell_of(x, y) {
                let i = r * n + c;
                count[i] += 1;
                top[i] = top[i].max(z);
                low[i] = low[i].min(z);
                sum[i] += z;
            }
        }
        let mut above = vec![0u32; plane];
        for [x, y, z] in points {
            if let Some((r, c)) = self.grid.cell_of(x, y) {
                let i = r * n + c;
                if z.is_finite() && z > low[i] + ABOVE_LOWEST_M {
                    above[i] += 1;
                }
            }
        }
        let log_count = |k: u32| (1.0 + k as f32).ln() / (1.0 + COUNT_SATURATION).ln();
        let mut out = vec![0f32; FEATURES * plane];
        let mut past_count = vec![0f32; plane];
        let mut past_top = vec![0f32; plane];
        for i in 0..plane {
            if count[i] == 0 {
                continue;
            }
            out[i] = log_count(count[i]);
            out[plane + i] = top[i] / Z_SCALE_M;
            out[2 * plane + i] = low[i] / Z_SCALE_M;
            out[3 * plane + i] = sum[i] / count[i] as f32 / Z_SCALE_M;
            out[4 * plane + i] = (top[i] - low[i]) / Z_SCALE_M;
            out[5 * plane + i] = log_count(above[i]);
            past_count[i] = out[i];
            past_top[i] = out[plane + i];
        }
        let k = self.grid.past_frames;
        if k > 0 {
            if self.history.len() >= k
                && let Some((c, t)) = self.history.get(self.history.len() - k)
            {
                out[6 * plane..7 * plane].copy_from_slice(c);
                out[7 * plane..8 * plane].copy_from_slice(t);
            }
            self.history.push_back((past_count, past_top));
            while self.history.len() > k {
                self.history.pop_front();
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> GridSpec {
        GridSpec {
            range_m: 8.0,
            cell_m: 1.0,
            past_frames: 1,
        }
    }

    #[test]
    fn cells_map_site_axes_to_rows_and_columns() {
        let g = small();
        assert_eq!(g.cells(), 16);
        assert_eq!(g.cell_of(-8.0, -8.0), Some((0, 0)));
        assert_eq!(g.cell_of(7.5, -7.5), Some((0, 15)));
        assert_eq!(g.cell_of(0.5, 2.5), Some((10, 8)));
        assert_eq!(g.cell_of(8.0, 0.0), None);
        assert_eq!(g.cell_of(0.0, -8.01), None);
    }

    #[test]
    fn rejects_grids_the_net_cannot_halve_three_times() {
        let mut g = small();
        g.cell_m = 0.9;
        let e = g.validate().unwrap_err();
        assert!(e.contains("multiple of 8"), "{e}");
        assert!(small().validate().is_ok());
        g.cell_m = f32::NAN;
        assert!(g.validate().unwrap_err().contains("cell_m"));
    }

    #[test]
    fn planes_hold_count_heights_and_the_past_frame() {
        let g = small();
        let n = g.cells();
        let plane = n * n;
        let mut enc = BevEncoder::new(g);
        let first = [[0.5, 0.5, 0.0], [0.6, 0.4, 2.0], [0.2, 0.3, f32::NAN]];
        let f1 = enc.encode_points(first.iter().copied());
        let i = 8 * n + 8;
        assert!(
            (f1[i] - 3f32.ln() / 65f32.ln()).abs() < 1e-6,
            "two finite points"
        );
        assert!((f1[plane + i] - 0.5).abs() < 1e-6, "top z 2 m / 4");
        assert_eq!(f1[2 * plane + i], 0.0);
        assert!((f1[3 * plane + i] - 0.25).abs() < 1e-6);
        assert!((f1[4 * plane + i] - 0.5).abs() < 1e-6);
        assert!(
            (f1[5 * plane + i] - 2f32.ln() / 65f32.ln()).abs() < 1e-6,
            "one point above"
        );
        assert_eq!(f1[6 * plane + i], 0.0, "no past frame yet");
        assert_eq!(f1.iter().filter(|v| **v != 0.0).count(), 5);
        let f2 = enc.encode_points([[-3.5, 0.5, 1.0]].into_iter());
        assert_eq!(f2[i], 0.0);
        assert_eq!(f2[6 * plane + i], f1[i], "the past frame's count");
        assert_eq!(f2[7 * plane + i], f1[plane + i], "and its top z");
    }
}
