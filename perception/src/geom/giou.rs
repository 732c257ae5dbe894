//! Generalized IoU of yaw-rotated 3D boxes (Rezatofighi et al. 2019, in 3D as AB3DMOT uses it).
//!
//! `GIoU = I / U - (C - U) / C`, where `I` is the intersection volume (exact BEV polygon
//! intersection times the z overlap), `U` the union volume, and `C` the enclosing volume: the area of
//! the convex hull of both boxes' BEV corners times the span from the lower bottom to the higher top.
//! It lies in `[-1, 1]`: 1 for identical boxes, 0 for touching boxes that fill their hull, and it keeps
//! falling as disjoint boxes move apart, so it can rank pairs that do not overlap at all.

use super::iou::{RotatedBox, bev_intersection_area_m2, z_overlap_m};

fn cross(o: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

/// Convex hull of BEV points, counter-clockwise, without collinear points (Andrew's monotone chain).
pub fn convex_hull_m(points: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut pts: Vec<[f64; 2]> = points.to_vec();
    pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let mut hull = half_hull(pts.iter());
    hull.extend(half_hull(pts.iter().rev()));
    hull
}

/// One monotone chain of the hull, without its last point (the first point of the other chain).
fn half_hull<'a>(points: impl Iterator<Item = &'a [f64; 2]>) -> Vec<[f64; 2]> {
    let mut chain: Vec<[f64; 2]> = Vec::new();
    for &p in points {
        while chain.len() >= 2 && cross(chain[chain.len() - 2], chain[chain.len() - 1], p) <= 0.0 {
            chain.pop();
        }
        chain.push(p);
    }
    chain.pop();
    chain
}

/// Area of a simple polygon given in order (shoelace), square metres, always >= 0.
pub fn polygon_area_m2(poly: &[[f64; 2]]) -> f64 {
    let n = poly.len();
    if n < 3 {
        return 0.0;
    }
    let twice: f64 = (0..n)
        .map(|i| {
            let a = poly[i];
            let b = poly[(i + 1) % n];
            a[0] * b[1] - b[0] * a[1]
        })
        .sum();
    0.5 * twice.abs()
}

/// 3D generalized IoU of two boxes, in `[-1, 1]` (-1 when either box is degenerate).
pub fn giou_3d(a: &RotatedBox, b: &RotatedBox) -> f64 {
    let inter_m3 = bev_intersection_area_m2(a, b) * z_overlap_m(a, b);
    let union_m3 = a.volume_m3() + b.volume_m3() - inter_m3;
    let mut corners = [[0.0; 2]; 8];
    corners[..4].copy_from_slice(&a.bev_corners_m());
    corners[4..].copy_from_slice(&b.bev_corners_m());
    let hull_m2 = polygon_area_m2(&convex_hull_m(&corners));
    let bottom_m = (a.center_m[2] - 0.5 * a.height_m).min(b.center_m[2] - 0.5 * b.height_m);
    let top_m = (a.center_m[2] + 0.5 * a.height_m).max(b.center_m[2] + 0.5 * b.height_m);
    let enclosing_m3 = hull_m2 * (top_m - bottom_m);
    if union_m3 <= 0.0 || enclosing_m3 <= 0.0 || !union_m3.is_finite() || !enclosing_m3.is_finite()
    {
        return -1.0;
    }
    let iou = (inter_m3 / union_m3).clamp(0.0, 1.0);
    let penalty = ((enclosing_m3 - union_m3) / enclosing_m3).clamp(0.0, 1.0);
    iou - penalty
}

/// A cheap upper bound on [`giou_3d`], for gating before the exact computation.
///
/// When the BEV centres are further apart than the sum of the half diagonals, the footprints are
/// disjoint and `GIoU = U / C - 1` with `U` the summed volumes. Each footprint contains the disk
/// of radius half its smaller extent about its centre, so the hull contains the stadium of two
/// disks of the smaller such radius `r` whose centres are `d` apart, of area `2 r d + pi r^2`, and
/// the z span is at least the taller height. Closer boxes get the trivial bound 1.
pub fn giou_3d_upper_bound(a: &RotatedBox, b: &RotatedBox) -> f64 {
    let d = (a.center_m[0] - b.center_m[0]).hypot(a.center_m[1] - b.center_m[1]);
    let half_diagonals = 0.5 * (a.length_m.hypot(a.width_m) + b.length_m.hypot(b.width_m));
    if d <= half_diagonals {
        return 1.0;
    }
    let r = 0.5 * a.width_m.min(a.length_m).min(b.width_m).min(b.length_m);
    let enclosing_m3 = (2.0 * r * d + std::f64::consts::PI * r * r) * a.height_m.max(b.height_m);
    if enclosing_m3 <= 0.0 {
        return 1.0;
    }
    ((a.volume_m3() + b.volume_m3()) / enclosing_m3 - 1.0).min(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_4, PI, SQRT_2};

    fn rbox(x: f64, y: f64, z: f64, l: f64, w: f64, h: f64, yaw: f64) -> RotatedBox {
        RotatedBox {
            center_m: [x, y, z],
            length_m: l,
            width_m: w,
            height_m: h,
            yaw_rad: yaw,
        }
    }

    /// Seed of the random pairs of the upper-bound test.
    const BOUND_SEED: u64 = 0x610_0b0d;

    #[test]
    fn upper_bound_is_never_below_exact_giou() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(BOUND_SEED);
        let mut informative = 0;
        for _ in 0..2000 {
            let mut random_box = |spread: f64| {
                rbox(
                    rng.gen_range(-spread..spread),
                    rng.gen_range(-spread..spread),
                    rng.gen_range(-1.0..1.0),
                    rng.gen_range(0.5..12.0),
                    rng.gen_range(0.3..3.0),
                    rng.gen_range(0.3..4.0),
                    rng.gen_range(-PI..PI),
                )
            };
            let a = random_box(2.0);
            let b = random_box(25.0);
            let bound = giou_3d_upper_bound(&a, &b);
            let exact = giou_3d(&a, &b);
            assert!(
                bound >= exact - 1e-12,
                "bound {bound} < exact {exact}: {a:?} {b:?}"
            );
            if bound < -0.5 {
                informative += 1;
            }
        }
        // Near-miss guard: the bound must actually prune a good share of pairs at the default gate.
        assert!(informative >= 500, "only {informative} pairs pruned");
    }

    #[test]
    fn identical_boxes_have_giou_one() {
        let a = rbox(3.0, -2.0, 1.0, 4.5, 1.9, 1.6, 0.7);
        assert!((giou_3d(&a, &a) - 1.0).abs() < 1e-12);
        let flipped = RotatedBox {
            yaw_rad: a.yaw_rad + PI,
            ..a
        };
        assert!((giou_3d(&a, &flipped) - 1.0).abs() < 1e-9);
    }

    #[test]
    fn disjoint_boxes_have_negative_giou_falling_with_distance() {
        let a = rbox(0.0, 0.0, 0.0, 4.0, 2.0, 2.0, 0.0);
        // Gap of 2 m along x: I = 0, U = 32, C = (10 x 2) x 2 = 40, GIoU = -8 / 40.
        let near = rbox(6.0, 0.0, 0.0, 4.0, 2.0, 2.0, 0.0);
        assert!((giou_3d(&a, &near) + 0.2).abs() < 1e-12);
        let far = rbox(60.0, 30.0, 5.0, 4.0, 2.0, 2.0, 1.0);
        let g = giou_3d(&a, &far);
        assert!((-1.0..-0.9).contains(&g), "far GIoU {g}");
    }

    #[test]
    fn shifted_boxes_match_hand_computed_giou() {
        let a = rbox(0.0, 0.0, 0.0, 4.0, 2.0, 2.0, 0.0);
        // 1 m along x: I = 3 x 2 x 2 = 12, U = 20, hull 5 x 2 x 2 = 20: GIoU = 0.6.
        let b = rbox(1.0, 0.0, 0.0, 4.0, 2.0, 2.0, 0.0);
        assert!((giou_3d(&a, &b) - 0.6).abs() < 1e-12);
        // Also 1 m up: I = 6, U = 26, C = 10 x 3 = 30: GIoU = 6/26 - 4/30.
        let c = rbox(1.0, 0.0, 1.0, 4.0, 2.0, 2.0, 0.0);
        assert!((giou_3d(&a, &c) - (6.0 / 26.0 - 4.0 / 30.0)).abs() < 1e-12);
    }

    #[test]
    fn hull_of_square_and_rotated_square_is_octagon() {
        // Corners (+-1, +-1) and (+-sqrt2, 0), (0, +-sqrt2): eight triangles of area sqrt2 / 2.
        let a = rbox(0.0, 0.0, 0.0, 2.0, 2.0, 1.0, 0.0);
        let b = rbox(0.0, 0.0, 0.0, 2.0, 2.0, 1.0, FRAC_PI_4);
        let mut pts = a.bev_corners_m().to_vec();
        pts.extend(b.bev_corners_m());
        let hull = convex_hull_m(&pts);
        assert_eq!(hull.len(), 8);
        assert!((polygon_area_m2(&hull) - 4.0 * SQRT_2).abs() < 1e-12);
        // GIoU: I = octagon 8 (sqrt2 - 1), U = 8 - I, C = 4 sqrt2.
        let inter = 8.0 * (SQRT_2 - 1.0);
        let union = 8.0 - inter;
        let expected = inter / union - (4.0 * SQRT_2 - union) / (4.0 * SQRT_2);
        assert!((giou_3d(&a, &b) - expected).abs() < 1e-12);
    }

    #[test]
    fn hull_drops_interior_and_collinear_points() {
        let pts = [
            [0.0, 0.0],
            [1.0, 0.0],
            [2.0, 0.0],
            [2.0, 2.0],
            [0.0, 2.0],
            [1.0, 1.0],
        ];
        let hull = convex_hull_m(&pts);
        assert_eq!(hull, [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]]);
        assert_eq!(polygon_area_m2(&hull), 4.0);
    }
}
