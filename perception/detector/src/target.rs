//! Training targets on the output grid (CenterPoint's): a Gaussian heatmap of box centres and,
//! at each centre cell, the box regressed as offsets and logs; plus the flips that augment a frame.

use rsu_perception::labels::DetectionBox;

use crate::grid::{FEATURES, GridSpec};

/// Regression channels at a centre cell: sub-cell offset x, y; centre z; ln length, ln width,
/// ln height; sin yaw, cos yaw; vx, vy.
pub const REGRESSION: usize = 10;

/// Heatmap overlap CenterPoint uses to size a centre's Gaussian (a box shifted by the radius
/// keeps at least this IoU with the true one).
const MIN_OVERLAP: f32 = 0.1;
/// Smallest Gaussian radius, output cells.
const MIN_RADIUS: f32 = 1.0;

/// A box as the detector sees it (site frame, metres, radians, m/s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrainBox {
    /// Centre.
    pub center_m: [f32; 3],
    /// Length (along the heading), width, height.
    pub size_m: [f32; 3],
    /// Heading about +z.
    pub yaw_rad: f32,
    /// Velocity in the site frame.
    pub velocity_mps: [f32; 2],
}

impl TrainBox {
    /// The box of a nuScenes detection box (`size` is `[w, l, h]`).
    pub fn from_detection(b: &DetectionBox) -> Self {
        Self {
            center_m: b.translation.map(|v| v as f32),
            size_m: [b.size[1] as f32, b.size[0] as f32, b.size[2] as f32],
            yaw_rad: b.yaw() as f32,
            velocity_mps: b.velocity.map(|v| v as f32),
        }
    }
}

/// One of the eight symmetries of the square grid (a flip of x, of y, and a swap of the axes,
/// applied in that order); exact on the grid because it is centred on the site origin.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Flip {
    /// x -> -x.
    pub x: bool,
    /// y -> -y.
    pub y: bool,
    /// x <-> y.
    pub swap: bool,
}

impl Flip {
    /// The flip numbered `k` (0..8; 0 is the identity).
    pub fn nth(k: u8) -> Self {
        Self {
            x: k & 1 != 0,
            y: k & 2 != 0,
            swap: k & 4 != 0,
        }
    }

    /// The box after the flip.
    pub fn apply_box(&self, b: &TrainBox) -> TrainBox {
        let [mut x, mut y, z] = b.center_m;
        let [mut vx, mut vy] = b.velocity_mps;
        let (mut s, mut c) = b.yaw_rad.sin_cos();
        if self.x {
            x = -x;
            vx = -vx;
            c = -c;
        }
        if self.y {
            y = -y;
            vy = -vy;
            s = -s;
        }
        if self.swap {
            std::mem::swap(&mut x, &mut y);
            std::mem::swap(&mut vx, &mut vy);
            std::mem::swap(&mut s, &mut c);
        }
        TrainBox {
            center_m: [x, y, z],
            size_m: b.size_m,
            yaw_rad: s.atan2(c),
            velocity_mps: [vx, vy],
        }
    }

    /// The feature planes `[FEATURES, n, n]` after the flip (cells move as their centres do).
    pub fn apply_features(&self, features: &[f32], n: usize) -> Vec<f32> {
        if *self == Self::default() {
            return features.to_vec();
        }
        let plane = n * n;
        let mut out = vec![0f32; features.len()];
        for f in 0..FEATURES {
            let src = &features[f * plane..(f + 1) * plane];
            let dst = &mut out[f * plane..(f + 1) * plane];
            for r in 0..n {
                for c in 0..n {
                    let (mut r2, mut c2) = (r, c);
                    if self.x {
                        c2 = n - 1 - c2;
                    }
                    if self.y {
                        r2 = n - 1 - r2;
                    }
                    if self.swap {
                        std::mem::swap(&mut r2, &mut c2);
                    }
                    dst[r2 * n + c2] = src[r * n + c];
                }
            }
        }
        out
    }
}

/// Targets of one frame on the output grid (`m` cells a side).
#[derive(Debug, Clone, PartialEq)]
pub struct Targets {
    /// Heatmap `[m, m]`: 1 at centre cells, a Gaussian around them.
    pub heatmap: Vec<f32>,
    /// Regression `[REGRESSION, m, m]`, meaningful where `mask` is 1.
    pub regression: Vec<f32>,
    /// 1 at centre cells, else 0, `[m, m]`.
    pub mask: Vec<f32>,
    /// Boxes whose centre is on the grid.
    pub objects: usize,
}

/// CornerNet's radius (the one CenterPoint uses) for a box of `l` x `w` output cells.
fn gaussian_radius(l: f32, w: f32) -> f32 {
    let o = MIN_OVERLAP;
    let b1 = l + w;
    let c1 = w * l * (1.0 - o) / (1.0 + o);
    let r1 = (b1 + (b1 * b1 - 4.0 * c1).max(0.0).sqrt()) / 2.0;
    let b2 = 2.0 * (l + w);
    let c2 = (1.0 - o) * w * l;
    let r2 = (b2 + (b2 * b2 - 16.0 * c2).max(0.0).sqrt()) / 2.0;
    let a3 = 4.0 * o;
    let b3 = -2.0 * o * (l + w);
    let c3 = (o - 1.0) * w * l;
    let r3 = (b3 + (b3 * b3 - 4.0 * a3 * c3).max(0.0).sqrt()) / 2.0;
    r1.min(r2).min(r3)
}

/// The targets of `boxes` on the output grid of `grid` at `stride` input cells per output cell.
pub fn assign(grid: &GridSpec, stride: usize, boxes: &[TrainBox]) -> Targets {
    let m = grid.cells() / stride;
    let cell = grid.cell_m * stride as f32;
    let mut t = Targets {
        heatmap: vec![0.0; m * m],
        regression: vec![0.0; REGRESSION * m * m],
        mask: vec![0.0; m * m],
        objects: 0,
    };
    for b in boxes {
        let cx = (b.center_m[0] + grid.range_m) / cell;
        let cy = (b.center_m[1] + grid.range_m) / cell;
        if !(cx >= 0.0 && cy >= 0.0 && (cx as usize) < m && (cy as usize) < m) {
            continue;
        }
        let (ix, iy) = (cx as usize, cy as usize);
        let radius = gaussian_radius(b.size_m[0] / cell, b.size_m[1] / cell).max(MIN_RADIUS);
        let sigma = (2.0 * radius + 1.0) / 6.0;
        let r = radius.ceil() as i64;
        for dy in -r..=r {
            for dx in -r..=r {
                let (x, y) = (ix as i64 + dx, iy as i64 + dy);
                if x < 0 || y < 0 || x >= m as i64 || y >= m as i64 {
                    continue;
                }
                let g = (-((dx * dx + dy * dy) as f32) / (2.0 * sigma * sigma)).exp();
                let i = y as usize * m + x as usize;
                t.heatmap[i] = t.heatmap[i].max(g);
            }
        }
        let i = iy * m + ix;
        t.heatmap[i] = 1.0;
        t.mask[i] = 1.0;
        let (s, c) = b.yaw_rad.sin_cos();
        let values = [
            cx - ix as f32,
            cy - iy as f32,
            b.center_m[2],
            b.size_m[0].max(0.1).ln(),
            b.size_m[1].max(0.1).ln(),
            b.size_m[2].max(0.1).ln(),
            s,
            c,
            b.velocity_mps[0],
            b.velocity_mps[1],
        ];
        for (k, v) in values.into_iter().enumerate() {
            t.regression[k * m * m + i] = v;
        }
        t.objects += 1;
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    fn car(x: f32, y: f32, yaw: f32) -> TrainBox {
        TrainBox {
            center_m: [x, y, 0.8],
            size_m: [4.5, 1.8, 1.6],
            yaw_rad: yaw,
            velocity_mps: [3.0, -1.0],
        }
    }

    fn grid() -> GridSpec {
        GridSpec {
            range_m: 16.0,
            cell_m: 0.5,
            past_frames: 0,
        }
    }

    #[test]
    fn a_centre_gets_a_peak_of_one_and_its_box_in_the_regression() {
        let g = grid();
        let t = assign(&g, 2, &[car(1.3, -2.2, 0.4), car(40.0, 0.0, 0.0)]);
        let m = 32;
        assert_eq!(t.objects, 1, "the box off the grid is skipped");
        // (1.3 + 16) / 1.0 = 17.3 -> column 17; (-2.2 + 16) = 13.8 -> row 13.
        let i = 13 * m + 17;
        assert_eq!(t.heatmap[i], 1.0);
        assert_eq!(t.mask.iter().sum::<f32>(), 1.0);
        assert!(t.heatmap[i + 1] > 0.0 && t.heatmap[i + 1] < 1.0);
        let reg = |k: usize| t.regression[k * m * m + i];
        assert!((reg(0) - 0.3).abs() < 1e-4 && (reg(1) - 0.8).abs() < 1e-4);
        assert!((reg(3).exp() - 4.5).abs() < 1e-4);
        assert!((reg(6).atan2(reg(7)) - 0.4).abs() < 1e-5);
        assert_eq!((reg(8), reg(9)), (3.0, -1.0));
    }

    #[test]
    fn flips_move_boxes_and_cells_alike() {
        let g = grid();
        let n = g.cells();
        let b = car(3.2, -5.7, 0.3);
        let mut feats = vec![0f32; FEATURES * n * n];
        let (r, c) = g.cell_of(b.center_m[0], b.center_m[1]).unwrap();
        feats[r * n + c] = 1.0;
        for k in 0..8 {
            let f = Flip::nth(k);
            let fb = f.apply_box(&b);
            let ff = f.apply_features(&feats, n);
            let (r2, c2) = g.cell_of(fb.center_m[0], fb.center_m[1]).unwrap();
            assert_eq!(ff[r2 * n + c2], 1.0, "flip {f:?}");
            assert_eq!(ff.iter().sum::<f32>(), 1.0);
            let speed = |v: [f32; 2]| (v[0] * v[0] + v[1] * v[1]).sqrt();
            assert!((speed(fb.velocity_mps) - speed(b.velocity_mps)).abs() < 1e-5);
            // The heading still points along the velocity's image when it did before.
            let along = |bb: &TrainBox| {
                let (s, c) = bb.yaw_rad.sin_cos();
                c * bb.velocity_mps[0] + s * bb.velocity_mps[1]
            };
            assert!((along(&fb) - along(&b)).abs() < 1e-4, "flip {f:?}");
        }
    }
}
