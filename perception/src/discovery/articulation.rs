//! Splitting articulated vehicles: a tractor and its semi-trailer (or the two halves of an
//! articulated bus) touch, so clustering keeps them in one cluster, while labels (nuScenes, the
//! simulator's ground truth) box each rigid part on its own.
//!
//! A cluster whose fitted box is longer than `min_length_m` is cut across its length where its
//! height profile has a valley: along the length axis, the highest point per `bin_m` bin; the cut
//! goes through the lowest bin at least `min_part_m` from either end, if that bin is at least
//! `min_dip_m` below the highest points on *both* sides (the gap above the fifth wheel between a
//! cab and a trailer's front wall). The whole run of low bins around it (the tractor's chassis and
//! the gap) goes to the shorter part, so the cut is at the foot of the longer part's end wall.
//! A bus or a rigid truck has a flat roof line and is not cut.
//!
//! [`end_to_end`] finds two boxes that may be the pieces of one articulated vehicle clustered
//! apart elsewhere than at its hitch (a cab alone, its chassis with the trailer); discovery
//! re-cuts their union.

use crate::boxfit::FittedBox;
use crate::params::{ParamError, positive};

/// Parameters of [`split_articulated`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ArticulationParams {
    /// Boxes at most this long are never split, metres (longer than any rigid bus or trailer).
    pub min_length_m: f64,
    /// Height-profile bin along the length, metres.
    pub bin_m: f64,
    /// Each part is at least this long, metres (a tractor unit is about 5 m).
    pub min_part_m: f64,
    /// The valley is at least this much lower than the highest point on each side, metres.
    pub min_dip_m: f64,
    /// Empty bins within this of a measured one are sampling holes, not valleys (they take their
    /// neighbours' height), metres.
    pub hole_m: f64,
}

impl Default for ArticulationParams {
    fn default() -> Self {
        Self {
            min_length_m: 14.0,
            bin_m: 0.25,
            min_part_m: 2.0,
            min_dip_m: 0.8,
            hole_m: 0.5,
        }
    }
}

impl ArticulationParams {
    /// Checks ranges (every length finite and > 0); the error names the key, its value and the
    /// allowed range.
    pub fn validate(&self) -> Result<(), ParamError> {
        positive("min_length_m", self.min_length_m)?;
        positive("bin_m", self.bin_m)?;
        positive("min_part_m", self.min_part_m)?;
        positive("min_dip_m", self.min_dip_m)?;
        positive("hole_m", self.hole_m)
    }
}

/// The two parts of `idx` (indices into `xyz`) across the valley of the height profile along
/// `fitted`'s length axis, or `None` when the box is short enough or no valley qualifies.
pub fn split_articulated(
    xyz: &[[f32; 3]],
    idx: &[u32],
    fitted: &FittedBox,
    params: &ArticulationParams,
) -> Option<(Vec<u32>, Vec<u32>)> {
    if fitted.length_m <= params.min_length_m || params.bin_m <= 0.0 {
        return None;
    }
    let (s, c) = fitted.yaw.sin_cos();
    let half = 0.5 * fitted.length_m;
    let along = |p: &[f32; 3]| {
        (f64::from(p[0]) - fitted.centre[0]) * c + (f64::from(p[1]) - fitted.centre[1]) * s + half
    };
    let bins = (fitted.length_m / params.bin_m).ceil() as usize + 1;
    let mut top = vec![f64::NEG_INFINITY; bins];
    for &i in idx {
        let p = xyz.get(i as usize)?;
        let b = ((along(p) / params.bin_m).floor().max(0.0) as usize).min(bins - 1);
        top[b] = top[b].max(f64::from(p[2]));
    }
    // Sampling holes (bins no ring happened to hit, on a far roof or behind an occluder) are
    // not valleys: an empty bin takes the highest of its neighbours within `hole_m`. A valley is
    // measured low (a chassis), and an empty gap wider than that stays one.
    let r = (params.hole_m / params.bin_m).round() as usize;
    let top: Vec<f64> = (0..bins)
        .map(|b| {
            if top[b].is_finite() {
                return top[b];
            }
            top[b.saturating_sub(r)..(b + r + 1).min(bins)]
                .iter()
                .copied()
                .fold(f64::NEG_INFINITY, f64::max)
        })
        .collect();
    let edge = (params.min_part_m / params.bin_m).ceil() as usize;
    if 2 * edge >= bins {
        return None;
    }
    // The lowest bin of the admissible middle; ties go to the bin nearest the middle.
    let mid = bins / 2;
    let (cut, valley) = (edge..bins - edge).map(|b| (b, top[b])).min_by(|a, b| {
        a.1.total_cmp(&b.1)
            .then(a.0.abs_diff(mid).cmp(&b.0.abs_diff(mid)))
    })?;
    let left = top[..cut].iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let right = top[cut + 1..]
        .iter()
        .copied()
        .fold(f64::NEG_INFINITY, f64::max);
    let floor = left.min(right) - params.min_dip_m;
    if valley > floor {
        return None;
    }
    // The valley is the run of low bins around the lowest one (the tractor's chassis and the
    // gap behind it). It goes to the shorter side: a tractor's chassis reaches under the
    // trailer's front, so the cut is at the foot of the longer part's end wall.
    let (mut v0, mut v1) = (cut, cut);
    while v0 > 0 && top[v0 - 1] <= floor {
        v0 -= 1;
    }
    while v1 + 1 < bins && top[v1 + 1] <= floor {
        v1 += 1;
    }
    let cut_m = if v0 < bins - 1 - v1 {
        // The part before the valley is the shorter: cut after the valley.
        (v1 + 1) as f64 * params.bin_m
    } else {
        v0 as f64 * params.bin_m
    };
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for &i in idx {
        if along(&xyz[i as usize]) < cut_m {
            a.push(i);
        } else {
            b.push(i);
        }
    }
    (!a.is_empty() && !b.is_empty()).then_some((a, b))
}

/// Whether `a` and `b` lie end to end along the longer one's axis: the other's heading within
/// `max_yaw_diff_rad` of it (modulo pi, or modulo pi/2 when the other is nearly square, as a cab
/// is, so its length axis may lie across), centres within `max_lateral_m` across the axis, and
/// the gap between their facing ends at most `max_gap_m` (or an overlap of at most that).
pub fn end_to_end(
    a: &FittedBox,
    b: &FittedBox,
    max_yaw_diff_rad: f64,
    max_lateral_m: f64,
    max_gap_m: f64,
) -> bool {
    use std::f64::consts::{FRAC_PI_2, PI};
    let (axis, other) = if a.length_m >= b.length_m {
        (a, b)
    } else {
        (b, a)
    };
    let period = if other.length_m < NEARLY_SQUARE * other.width_m {
        FRAC_PI_2
    } else {
        PI
    };
    let d = (other.yaw - axis.yaw).rem_euclid(period);
    if d.min(period - d) > max_yaw_diff_rad {
        return false;
    }
    let (s, c) = axis.yaw.sin_cos();
    let (dx, dy) = (
        other.centre[0] - axis.centre[0],
        other.centre[1] - axis.centre[1],
    );
    let along = (dx * c + dy * s).abs();
    let across = (-dx * s + dy * c).abs();
    // The other's extent along the axis (its width when it lies across).
    let rel = other.yaw - axis.yaw;
    let other_along = other.length_m * rel.cos().abs() + other.width_m * rel.sin().abs();
    let gap = along - 0.5 * (axis.length_m + other_along);
    across <= max_lateral_m && gap.abs() <= max_gap_m
}

/// A box shorter than this times its width may have its length axis across the vehicle.
const NEARLY_SQUARE: f64 = 1.3;

#[cfg(test)]
mod tests {
    use super::*;

    /// Points of a box surface (top and both long sides), axis-aligned, x from `x0` to `x1`.
    fn slab(x0: f32, x1: f32, z0: f32, z1: f32, out: &mut Vec<[f32; 3]>) {
        let mut x = x0;
        while x <= x1 {
            for y in [-1.2_f32, 0.0, 1.2] {
                out.push([x, y, z1]);
            }
            let mut z = z0;
            while z < z1 {
                out.push([x, -1.25, z]);
                z += 0.2;
            }
            x += 0.1;
        }
    }

    fn box_of(pts: &[[f32; 3]]) -> FittedBox {
        let lo = pts.iter().map(|p| p[0]).fold(f32::INFINITY, f32::min);
        let hi = pts.iter().map(|p| p[0]).fold(f32::NEG_INFINITY, f32::max);
        FittedBox {
            centre: [f64::from(lo + hi) / 2.0, 0.0, 2.0],
            length_m: f64::from(hi - lo),
            width_m: 2.5,
            height_m: 4.0,
            yaw: 0.0,
            criterion_value: 0.0,
        }
    }

    #[test]
    fn a_tractor_and_trailer_are_cut_in_the_gap_behind_the_cab() {
        let mut pts = Vec::new();
        slab(0.0, 2.3, 0.6, 3.6, &mut pts); // cab
        slab(2.4, 3.4, 0.5, 1.2, &mut pts); // chassis behind the cab
        slab(3.5, 17.1, 1.2, 4.0, &mut pts); // trailer
        let idx: Vec<u32> = (0..pts.len() as u32).collect();
        let (a, b) = split_articulated(&pts, &idx, &box_of(&pts), &ArticulationParams::default())
            .expect("a valley behind the cab");
        let max_a = a
            .iter()
            .map(|&i| pts[i as usize][0])
            .fold(f32::MIN, f32::max);
        let min_b = b
            .iter()
            .map(|&i| pts[i as usize][0])
            .fold(f32::MAX, f32::min);
        // The chassis goes with the cab; the trailer starts at its front wall.
        assert!(
            (3.3..3.5).contains(&max_a) && min_b >= 3.5,
            "cut between {max_a} and {min_b}"
        );
    }

    #[test]
    fn a_square_cab_lying_across_is_end_to_end_with_its_trailer() {
        let fitted = |x: f64, l: f64, w: f64, yaw: f64| FittedBox {
            centre: [x, 0.2, 2.0],
            length_m: l,
            width_m: w,
            height_m: 4.0,
            yaw,
            criterion_value: 0.0,
        };
        let trailer = fitted(10.0, 13.6, 2.5, 0.0);
        // The cab's L-shape put its 2.5 m side along y: yaw pi/2, and its 2.3 m extent along x.
        let cab = fitted(
            10.0 - 6.8 - 0.4 - 1.15,
            2.5,
            2.3,
            std::f64::consts::FRAC_PI_2,
        );
        assert!(end_to_end(&cab, &trailer, 0.15, 0.6, 1.5));
        // A car two metres beside the trailer is not.
        let beside = FittedBox {
            centre: [10.0, 2.4, 0.8],
            ..fitted(0.0, 4.5, 1.8, 0.0)
        };
        assert!(!end_to_end(&beside, &trailer, 0.15, 0.6, 1.5));
        // Nor is a cab 3 m ahead of the trailer's front.
        let far = fitted(
            10.0 - 6.8 - 3.0 - 1.15,
            2.5,
            2.3,
            std::f64::consts::FRAC_PI_2,
        );
        assert!(!end_to_end(&far, &trailer, 0.15, 0.6, 1.5));
    }

    #[test]
    fn a_flat_roofed_long_vehicle_is_not_cut() {
        let mut pts = Vec::new();
        slab(0.0, 15.0, 0.35, 3.2, &mut pts);
        let idx: Vec<u32> = (0..pts.len() as u32).collect();
        assert!(
            split_articulated(&pts, &idx, &box_of(&pts), &ArticulationParams::default()).is_none()
        );
    }

    #[test]
    fn boxes_up_to_the_rigid_length_are_not_considered() {
        let mut pts = Vec::new();
        slab(0.0, 2.3, 0.6, 3.6, &mut pts);
        slab(3.5, 12.0, 1.2, 4.0, &mut pts);
        let idx: Vec<u32> = (0..pts.len() as u32).collect();
        assert!(
            split_articulated(&pts, &idx, &box_of(&pts), &ArticulationParams::default()).is_none()
        );
    }
}
