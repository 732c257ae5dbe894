//! Which way a vehicle that never moved faces, from the shape of its body.
//!
//! A tracklet without sustained motion has its heading only modulo pi. A car's body says more: its
//! cabin (the roof and the glass around it) does not sit in the middle of its length but nearer
//! the rear, because the bonnet in front of the windscreen is longer than the boot behind the rear
//! window (or there is no boot at all: hatchbacks, estates, SUVs, vans). So, in the frame of the
//! tracklet's fitted box:
//!
//! ```text
//!  the tracklet's aggregate in its fitted box, above the ground and not above the box ─► the top
//!    band (within `cabin_band_m` of the 95th percentile height): the cabin ─► its extent along
//!    the box (5th to 95th percentile) ─► gap to the box's +x end minus gap to its -x end
//!    (cabin_offset), at least `min_margin_m` either way ─► the larger gap is the bonnet: the front
//! ```
//!
//! Assumes the tracklet's box spans the whole body (fitted to the aggregate of many views):
//! against the cut-off end of a partly seen body the gap is meaningless, which is why boxes
//! shorter than `min_length_m` are not judged. Fails on vehicles whose highest part is not the
//! cabin or whose cabin is central (buses, trucks, tractors, vans with a roof box: boxes longer
//! than `max_length_m` are not judged) and on cars with a boot as long as their bonnet (the
//! margin leaves them undecided). Measured on the ground-truth boxes of 33 parked cars of a
//! simulated crossing and 6 real TUMTraf cars: right for 30 and 6, three undecided.

use serde::{Deserialize, Serialize};

use crate::params::ParamError;
use crate::stats::quantile_nearest_rank;

/// Parameters of the heading from shape (offline refinement).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ShapeHeadingParams {
    /// Whether tracklets whose heading is not resolved from motion take their direction from
    /// their body's shape when it says so clearly.
    pub enabled: bool,
    /// The cabin: points within this of the body's 95th-percentile height, metres (> 0).
    pub cabin_band_m: f64,
    /// The gap in front of the cabin must exceed the gap behind it by at least this for a
    /// direction, metres (>= 0); below it the shape does not say.
    pub min_margin_m: f64,
    /// Fewest aggregate points inside the box above the ground (>= 1).
    pub min_points: usize,
    /// Boxes shorter than this are not judged (a partly seen body), metres.
    pub min_length_m: f64,
    /// Boxes longer than this are not judged (buses, trucks: their cabin is not their top), metres.
    pub max_length_m: f64,
}

impl Default for ShapeHeadingParams {
    fn default() -> Self {
        Self {
            enabled: true,
            cabin_band_m: 0.3,
            min_margin_m: 0.25,
            min_points: 30,
            min_length_m: 3.5,
            max_length_m: 6.0,
        }
    }
}

impl ShapeHeadingParams {
    /// Checks ranges; the error names the key.
    pub fn validate(&self) -> Result<(), ParamError> {
        if !(self.cabin_band_m.is_finite() && self.cabin_band_m > 0.0) {
            return Err(ParamError::new("cabin_band_m", self.cabin_band_m, "> 0"));
        }
        if !(self.min_margin_m.is_finite() && self.min_margin_m >= 0.0) {
            return Err(ParamError::new("min_margin_m", self.min_margin_m, ">= 0"));
        }
        if self.min_points == 0 {
            return Err(ParamError::new("min_points", self.min_points, ">= 1"));
        }
        if !(self.min_length_m.is_finite() && self.min_length_m >= 0.0) {
            return Err(ParamError::new("min_length_m", self.min_length_m, ">= 0"));
        }
        if !(self.max_length_m.is_finite() && self.max_length_m >= self.min_length_m) {
            return Err(ParamError::new(
                "max_length_m",
                self.max_length_m,
                "finite and at least min_length_m",
            ));
        }
        Ok(())
    }
}

/// How much longer the gap between the cabin and the box's +x end is than the gap at its -x end,
/// metres, from a body's points in its box's frame (`[along, across, height above the ground]`)
/// and the box's size `[l, w, h]`: positive when the front is towards +x (the bonnet is the
/// longer gap). `None` when the shape cannot say: too few points, a box outside the judged
/// lengths, too small a cabin. Points above the box (a tree crown or a sign merged with the body)
/// are not the body. See the module docs.
pub fn cabin_offset(
    points: impl IntoIterator<Item = [f64; 3]>,
    size_lwh_m: [f64; 3],
    p: &ShapeHeadingParams,
) -> Option<f64> {
    let [length_m, width_m, height_m] = size_lwh_m;
    if !(p.min_length_m..=p.max_length_m).contains(&length_m) {
        return None;
    }
    // The body: inside the box (a little margin for the faces' own points), off the ground.
    const FACE_MARGIN_M: f64 = 0.1;
    const OFF_GROUND_M: f64 = 0.15;
    let (half_l, half_w) = (
        0.5 * length_m + FACE_MARGIN_M,
        0.5 * width_m + FACE_MARGIN_M,
    );
    let top_m = height_m + FACE_MARGIN_M;
    let body: Vec<[f64; 2]> = points
        .into_iter()
        .filter(|q| {
            q[0].abs() <= half_l && q[1].abs() <= half_w && q[2] > OFF_GROUND_M && q[2] <= top_m
        })
        .map(|q| [q[0], q[2]])
        .collect();
    if body.len() < p.min_points {
        return None;
    }
    let mut z: Vec<f64> = body.iter().map(|q| q[1]).collect();
    let top = quantile_nearest_rank(&mut z, 0.95)?;
    let mut cabin: Vec<f64> = body
        .iter()
        .filter(|q| q[1] > top - p.cabin_band_m)
        .map(|q| q[0])
        .collect();
    const MIN_CABIN_POINTS: usize = 5;
    if cabin.len() < MIN_CABIN_POINTS {
        return None;
    }
    let rear_most = quantile_nearest_rank(&mut cabin, 0.05)?;
    let front_most = quantile_nearest_rank(&mut cabin, 0.95)?;
    // The gaps between the cabin and the box's ends: the longer one is the bonnet.
    let gap_plus = 0.5 * length_m - front_most;
    let gap_minus = rear_most + 0.5 * length_m;
    Some(gap_plus - gap_minus)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A car body 4.5 m long facing +x when `facing` is 1 (-x when -1): a bonnet 0.9 m high over
    /// its front 1.4 m, the cabin 1.5 m high over the next 2.3 m, a boot 1.0 m high over the last
    /// 0.8 m; a point every 0.1 m along the top and down the near side.
    fn car(facing: f64) -> Vec<[f64; 3]> {
        let mut pts = Vec::new();
        for i in 0..45 {
            let s = -2.25 + 0.1 * i as f64 + 0.05; // from the rear to the front, along the heading
            let h = if s > 2.25 - 1.4 {
                0.9
            } else if s > 2.25 - 1.4 - 2.3 {
                1.5
            } else {
                1.0
            };
            for j in 0..4 {
                let y = -0.9 + 0.6 * j as f64;
                pts.push([facing * s, y, h]);
            }
            for k in 1..(h / 0.1) as usize {
                pts.push([facing * s, -0.9, 0.1 * k as f64]);
            }
        }
        pts
    }

    #[test]
    fn the_longer_gap_before_the_cabin_is_the_front() {
        let p = ShapeHeadingParams::default();
        for facing in [1.0, -1.0] {
            let f = cabin_offset(car(facing), [4.5, 1.8, 1.5], &p).expect("a clear shape");
            // The bonnet's gap 1.4 m, the boot's 0.8 m.
            assert!((f - 0.6 * facing).abs() < 0.15, "{f}");
        }
    }

    #[test]
    fn a_pole_or_a_crown_above_the_box_does_not_hide_the_shape() {
        let p = ShapeHeadingParams::default();
        let mut pts = car(1.0);
        // Sign posts at both ends, 4 m tall, and a crown over the middle, all in the box's BEV.
        for k in 0..40 {
            pts.push([2.2, 0.0, 0.1 * k as f64]);
            pts.push([-2.2, 0.0, 0.1 * k as f64]);
        }
        for k in 0..100 {
            pts.push([-1.0 + 0.02 * k as f64, 0.0, 3.0 + 0.01 * k as f64]);
        }
        let f = cabin_offset(pts, [4.5, 1.8, 1.5], &p).expect("a clear shape");
        assert!(f > p.min_margin_m, "{f}");
    }

    #[test]
    fn a_box_a_partial_view_or_a_bus_says_nothing() {
        let p = ShapeHeadingParams::default();
        // A box-shaped body: the top band spans the whole length.
        let block: Vec<[f64; 3]> = (0..45)
            .flat_map(|i| (0..4).map(move |j| [-2.2 + 0.1 * i as f64, -0.9 + 0.6 * j as f64, 1.5]))
            .collect();
        let flat = cabin_offset(block, [4.5, 1.8, 1.5], &p).unwrap();
        assert!(flat.abs() < p.min_margin_m, "{flat}");
        // Too short a box (a partly seen body), too long (a bus), too few points.
        assert_eq!(cabin_offset(car(1.0), [3.0, 1.8, 1.5], &p), None);
        assert_eq!(cabin_offset(car(1.0), [11.0, 2.5, 3.0], &p), None);
        assert_eq!(
            cabin_offset(car(1.0).into_iter().take(20), [4.5, 1.8, 1.5], &p),
            None
        );
        // Ground returns (at most 0.15 m up) are not the body.
        let ground: Vec<[f64; 3]> = (0..200)
            .map(|i| [-2.0 + 0.02 * i as f64, 0.0, 0.1])
            .collect();
        assert_eq!(cabin_offset(ground, [4.5, 1.8, 1.5], &p), None);
    }

    #[test]
    fn invalid_params_name_the_key() {
        let bad = ShapeHeadingParams {
            min_length_m: 7.0,
            ..ShapeHeadingParams::default()
        };
        assert_eq!(bad.validate().unwrap_err().key, "max_length_m");
        let bad = ShapeHeadingParams {
            cabin_band_m: 0.0,
            ..ShapeHeadingParams::default()
        };
        assert_eq!(bad.validate().unwrap_err().key, "cabin_band_m");
    }
}
