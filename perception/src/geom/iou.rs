//! Intersection over union of yaw-rotated boxes, in bird's-eye view and in 3D.
//!
//! The BEV intersection is the exact area of the convex polygon left after clipping one rectangle
//! by the other (Sutherland-Hodgman); the 3D intersection is that area times the overlap of the
//! two boxes' z intervals (boxes rotate about +z only).

use crate::labels::DetectionBox;

/// A box reduced to what IoU needs: centre, extents and heading about +z.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RotatedBox {
    /// Centre `[x, y, z]`, metres.
    pub center_m: [f64; 3],
    /// Extent along the heading, metres.
    pub length_m: f64,
    /// Extent across the heading, metres.
    pub width_m: f64,
    /// Vertical extent, metres.
    pub height_m: f64,
    /// Heading about +z, radians (the box's length axis).
    pub yaw_rad: f64,
}

impl RotatedBox {
    /// The box of a nuScenes detection box (`size` is `[w, l, h]`; yaw from the normalised quaternion).
    pub fn from_detection(b: &DetectionBox) -> Self {
        Self {
            center_m: b.translation,
            length_m: b.size[1],
            width_m: b.size[0],
            height_m: b.size[2],
            yaw_rad: normalized_yaw(b.rotation),
        }
    }

    /// The four BEV corners, counter-clockwise.
    pub fn bev_corners_m(&self) -> [[f64; 2]; 4] {
        let (s, c) = self.yaw_rad.sin_cos();
        let hl = 0.5 * self.length_m;
        let hw = 0.5 * self.width_m;
        let [cx, cy, _] = self.center_m;
        let corner = |dl: f64, dw: f64| [cx + c * dl - s * dw, cy + s * dl + c * dw];
        [
            corner(hl, -hw),
            corner(hl, hw),
            corner(-hl, hw),
            corner(-hl, -hw),
        ]
    }

    /// BEV footprint area, square metres.
    pub fn bev_area_m2(&self) -> f64 {
        self.length_m * self.width_m
    }

    /// Volume, cubic metres.
    pub fn volume_m3(&self) -> f64 {
        self.length_m * self.width_m * self.height_m
    }
}

/// Yaw (about +z) of a `[w, x, y, z]` quaternion after normalising it, as nuscenes-devkit's
/// `quaternion_yaw` computes it (the heading of the rotated +x axis projected on the xy plane).
pub fn normalized_yaw(q: [f64; 4]) -> f64 {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    let [w, x, y, z] = if n > 0.0 {
        [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
    } else {
        q
    };
    (2.0 * (x * y + w * z)).atan2(1.0 - 2.0 * (y * y + z * z))
}

fn cross(o: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

/// Area of a simple polygon (shoelace), positive for counter-clockwise vertices.
fn signed_area_m2(poly: &[[f64; 2]]) -> f64 {
    let n = poly.len();
    let mut twice = 0.0;
    for i in 0..n {
        let a = poly[i];
        let b = poly[(i + 1) % n];
        twice += a[0] * b[1] - b[0] * a[1];
    }
    0.5 * twice
}

/// Clips `subject` by the convex counter-clockwise polygon `clip` (Sutherland-Hodgman).
fn clip_convex(subject: &[[f64; 2]], clip: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut out: Vec<[f64; 2]> = subject.to_vec();
    for i in 0..clip.len() {
        if out.is_empty() {
            break;
        }
        let p1 = clip[i];
        let p2 = clip[(i + 1) % clip.len()];
        let input = std::mem::take(&mut out);
        for j in 0..input.len() {
            let cur = input[j];
            let prev = input[(j + input.len() - 1) % input.len()];
            let d_cur = cross(p1, p2, cur);
            let d_prev = cross(p1, p2, prev);
            let cur_in = d_cur >= 0.0;
            let prev_in = d_prev >= 0.0;
            if cur_in != prev_in {
                let t = d_prev / (d_prev - d_cur);
                out.push([
                    prev[0] + t * (cur[0] - prev[0]),
                    prev[1] + t * (cur[1] - prev[1]),
                ]);
            }
            if cur_in {
                out.push(cur);
            }
        }
    }
    out
}

/// Area of the BEV intersection of two boxes, square metres.
pub fn bev_intersection_area_m2(a: &RotatedBox, b: &RotatedBox) -> f64 {
    if a.bev_area_m2() <= 0.0 || b.bev_area_m2() <= 0.0 {
        return 0.0;
    }
    let poly = clip_convex(&a.bev_corners_m(), &b.bev_corners_m());
    if poly.len() < 3 {
        0.0
    } else {
        signed_area_m2(&poly).abs()
    }
}

/// BEV intersection over union, 0..1 (0 when either box has no area).
pub fn bev_iou(a: &RotatedBox, b: &RotatedBox) -> f64 {
    let inter = bev_intersection_area_m2(a, b);
    let union = a.bev_area_m2() + b.bev_area_m2() - inter;
    if union <= 0.0 {
        0.0
    } else {
        (inter / union).clamp(0.0, 1.0)
    }
}

/// Overlap of the two boxes' vertical extents, metres (0 when disjoint).
pub fn z_overlap_m(a: &RotatedBox, b: &RotatedBox) -> f64 {
    let lo = (a.center_m[2] - 0.5 * a.height_m).max(b.center_m[2] - 0.5 * b.height_m);
    let hi = (a.center_m[2] + 0.5 * a.height_m).min(b.center_m[2] + 0.5 * b.height_m);
    (hi - lo).max(0.0)
}

/// 3D intersection over union, 0..1 (0 when either box has no volume).
pub fn iou_3d(a: &RotatedBox, b: &RotatedBox) -> f64 {
    let inter = bev_intersection_area_m2(a, b) * z_overlap_m(a, b);
    let union = a.volume_m3() + b.volume_m3() - inter;
    if union <= 0.0 {
        0.0
    } else {
        (inter / union).clamp(0.0, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Seed of the random-box oracle test.
    const ORACLE_SEED: u64 = 0x5eed_1011;

    fn rbox(x: f64, y: f64, z: f64, l: f64, w: f64, h: f64, yaw: f64) -> RotatedBox {
        RotatedBox {
            center_m: [x, y, z],
            length_m: l,
            width_m: w,
            height_m: h,
            yaw_rad: yaw,
        }
    }

    /// SplitMix64: a tiny seeded generator so the oracle test needs no extra dependency.
    struct SplitMix(u64);
    impl SplitMix {
        fn next_f64(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^= z >> 31;
            (z >> 11) as f64 / (1u64 << 53) as f64
        }
        fn range(&mut self, lo: f64, hi: f64) -> f64 {
            lo + (hi - lo) * self.next_f64()
        }
    }

    fn inside(b: &RotatedBox, p: [f64; 2]) -> bool {
        let (s, c) = b.yaw_rad.sin_cos();
        let dx = p[0] - b.center_m[0];
        let dy = p[1] - b.center_m[1];
        let along = c * dx + s * dy;
        let across = -s * dx + c * dy;
        along.abs() <= 0.5 * b.length_m && across.abs() <= 0.5 * b.width_m
    }

    /// Intersection area by counting cell centres of a fine grid over the first box's hull.
    fn grid_intersection_m2(a: &RotatedBox, b: &RotatedBox, n: usize) -> f64 {
        let r = 0.5 * (a.length_m.hypot(a.width_m));
        let (x0, y0) = (a.center_m[0] - r, a.center_m[1] - r);
        let cell = 2.0 * r / n as f64;
        let mut count = 0usize;
        for i in 0..n {
            for j in 0..n {
                let p = [x0 + (i as f64 + 0.5) * cell, y0 + (j as f64 + 0.5) * cell];
                if inside(a, p) && inside(b, p) {
                    count += 1;
                }
            }
        }
        count as f64 * cell * cell
    }

    #[test]
    fn identical_boxes_have_iou_one() {
        let a = rbox(3.0, -2.0, 1.0, 4.5, 1.9, 1.6, 0.7);
        assert!((bev_iou(&a, &a) - 1.0).abs() < 1e-12);
        assert!((iou_3d(&a, &a) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn disjoint_boxes_have_iou_zero() {
        let a = rbox(0.0, 0.0, 0.0, 4.0, 2.0, 1.5, 0.0);
        let b = rbox(10.0, 0.0, 0.0, 4.0, 2.0, 1.5, 1.0);
        assert_eq!(bev_iou(&a, &b), 0.0);
        let above = rbox(0.0, 0.0, 5.0, 4.0, 2.0, 1.5, 0.0);
        assert!((bev_iou(&a, &above) - 1.0).abs() < 1e-12);
        assert_eq!(iou_3d(&a, &above), 0.0);
    }

    #[test]
    fn axis_aligned_shift_matches_analytic_iou() {
        // 4 x 2 boxes shifted by 1 m along x: intersection 3 x 2 = 6, union 8 + 8 - 6 = 10.
        let a = rbox(0.0, 0.0, 0.0, 4.0, 2.0, 2.0, 0.0);
        let b = rbox(1.0, 0.0, 0.0, 4.0, 2.0, 2.0, 0.0);
        assert!((bev_iou(&a, &b) - 0.6).abs() < 1e-12);
        // Also shifted 1 m up: z overlap 1 of 2, inter 6, union 16 + 16 - 6 = 26.
        let c = rbox(1.0, 0.0, 1.0, 4.0, 2.0, 2.0, 0.0);
        assert!((iou_3d(&a, &c) - 6.0 / 26.0).abs() < 1e-12);
    }

    #[test]
    fn square_rotated_45_degrees_intersects_in_regular_octagon() {
        // Two 2 x 2 squares, one rotated by 45 degrees: the overlap is the regular octagon of
        // area 8 (sqrt 2 - 1).
        let a = rbox(0.0, 0.0, 0.0, 2.0, 2.0, 1.0, 0.0);
        let b = rbox(0.0, 0.0, 0.0, 2.0, 2.0, 1.0, std::f64::consts::FRAC_PI_4);
        let octagon = 8.0 * (2f64.sqrt() - 1.0);
        assert!((bev_intersection_area_m2(&a, &b) - octagon).abs() < 1e-12);
        assert!((bev_iou(&a, &b) - octagon / (8.0 - octagon)).abs() < 1e-12);
    }

    #[test]
    fn yaw_flip_by_pi_leaves_iou_unchanged() {
        let a = rbox(1.0, 2.0, 0.0, 4.6, 1.8, 1.5, 0.3);
        let b = rbox(1.4, 2.2, 0.1, 4.2, 2.0, 1.6, 0.5);
        let flipped = RotatedBox {
            yaw_rad: b.yaw_rad + std::f64::consts::PI,
            ..b
        };
        assert!((bev_iou(&a, &b) - bev_iou(&a, &flipped)).abs() < 1e-12);
        assert!((iou_3d(&a, &b) - iou_3d(&a, &flipped)).abs() < 1e-12);
    }

    #[test]
    fn intersection_matches_grid_oracle_on_random_boxes() {
        let mut rng = SplitMix(ORACLE_SEED);
        let mut overlapping = 0;
        for _ in 0..60 {
            let a = rbox(
                0.0,
                0.0,
                0.0,
                rng.range(1.0, 6.0),
                rng.range(0.5, 3.0),
                1.0,
                rng.range(-3.2, 3.2),
            );
            let b = rbox(
                rng.range(-3.0, 3.0),
                rng.range(-3.0, 3.0),
                0.0,
                rng.range(1.0, 6.0),
                rng.range(0.5, 3.0),
                1.0,
                rng.range(-3.2, 3.2),
            );
            let exact = bev_intersection_area_m2(&a, &b);
            let grid = grid_intersection_m2(&a, &b, 500);
            // Grid error is bounded by the cells crossed by the polygon boundary.
            let cell = a.length_m.hypot(a.width_m) / 500.0;
            let tolerance = 4.0 * cell * (a.length_m + a.width_m + b.length_m + b.width_m);
            assert!(
                (exact - grid).abs() <= tolerance,
                "exact {exact} grid {grid} for {a:?} {b:?}"
            );
            assert!(
                (bev_intersection_area_m2(&b, &a) - exact).abs() < 1e-9,
                "not symmetric"
            );
            if exact > 0.1 {
                overlapping += 1;
            }
        }
        // Near-miss guard: the random boxes must actually overlap often enough to test clipping.
        assert!(overlapping >= 20, "only {overlapping} overlapping pairs");
    }

    #[test]
    fn normalized_yaw_ignores_quaternion_scale() {
        let q = DetectionBox::rotation_from_yaw(1.2);
        let scaled = [2.0 * q[0], 2.0 * q[1], 2.0 * q[2], 2.0 * q[3]];
        assert!((normalized_yaw(scaled) - 1.2).abs() < 1e-12);
    }
}
