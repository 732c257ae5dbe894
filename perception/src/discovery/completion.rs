//! Partial-view completion: a vehicle seen only in part (one face, a corner, the roof of a dark car
//! that returned few points) fits a box smaller than any vehicle, which the dimension filter
//! rejects. On a real roadside Ouster most vehicles at 30-60 m come out this way.
//!
//! A box that fails the filter only by being too short or too narrow is grown to a car's size,
//! keeping the faces towards the sensor where they were measured and growing away from it, into
//! the part the sensor could not see. The grown box is kept only when the ground says something
//! stands there: a sensor on a pole sees the road around and behind a pedestrian, a post or a
//! cyclist, but not under a car, so the ground returns inside the grown part must be few against
//! what the ground around the object predicts. Both ways of laying a car over the visible part
//! (its length along either of the fitted box's axes) are tried; the one whose grown part holds
//! the smaller share of the predicted ground returns is kept.
//!
//! What it assumes, and where it fails:
//! - The ground around is observed. Where the predicted count is below `min_expected_ground`
//!   (beyond the sensor's ground coverage, or in another object's shadow) there is no evidence and
//!   nothing is completed.
//! - Something solid behind which the ground is hidden is completed when its visible part is
//!   roof-sized (a hedge, a low wall's end, a bin store): the ground says only that something
//!   opaque stands there. A wall or fence seen edge-on is not: its top is narrower than any
//!   vehicle's roof (`min_visible_width_m`). A completed box's score is lowered by its mostly
//!   empty footprint (the fill factor).
//! - The grown size is a car's: a partly seen truck or bus comes out car-sized (tracking and
//!   refinement over later frames see more of it).

use super::rotated_of as rotated;
use crate::boxfit::FittedBox;
use crate::geom::iou::{RotatedBox, bev_intersection_area_m2};
use crate::params::{ParamError, in_range, non_negative, positive};

/// Parameters of partial-view completion.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CompletionParams {
    /// Complete partly seen vehicles (false: a box too small for the filter is rejected).
    pub enabled: bool,
    /// Length a partial box is grown to, metres (a car's: nuScenes' mean car is 4.63 m long).
    pub length_m: f64,
    /// Width a partial box is grown to, metres (nuScenes' mean car is 1.95 m wide).
    pub width_m: f64,
    /// The longer visible side is at least this long, metres (pedestrians and posts are shorter).
    pub min_visible_m: f64,
    /// The shorter visible side is at least this long, metres: a sensor on a pole sees a
    /// vehicle's roof, so even a partial view is this wide; a wall's or a fence's top is not
    /// (their shadow would otherwise pass for the hidden part of a car).
    pub min_visible_width_m: f64,
    /// Fewest points of a completed cluster.
    pub min_points: usize,
    /// Ground returns within this of the grown box's outline or of the visible box do not count
    /// (a car's edges and the fit's uncertainty), metres.
    pub edge_margin_m: f64,
    /// Radius around the box within which the ground's return density is measured, metres.
    pub evidence_radius_m: f64,
    /// The grown part is occupied when it holds at most this share of the ground returns the
    /// density around predicts for it (0..1).
    pub max_ground_share: f64,
    /// Fewer predicted ground returns in the grown part than this: no evidence, not completed.
    pub min_expected_ground: f64,
}

impl Default for CompletionParams {
    fn default() -> Self {
        Self {
            enabled: true,
            length_m: 4.6,
            width_m: 1.9,
            min_visible_m: 1.2,
            min_visible_width_m: 1.0,
            min_points: 15,
            edge_margin_m: 0.3,
            evidence_radius_m: 6.0,
            max_ground_share: 0.25,
            min_expected_ground: 4.0,
        }
    }
}

impl CompletionParams {
    /// Checks ranges; the error names the key, its value and the allowed range.
    pub fn validate(&self) -> Result<(), ParamError> {
        positive("length_m", self.length_m)?;
        positive("width_m", self.width_m)?;
        non_negative("min_visible_m", self.min_visible_m)?;
        non_negative("min_visible_width_m", self.min_visible_width_m)?;
        non_negative("edge_margin_m", self.edge_margin_m)?;
        positive("evidence_radius_m", self.evidence_radius_m)?;
        in_range("max_ground_share", self.max_ground_share, 0.0, 1.0)?;
        non_negative("min_expected_ground", self.min_expected_ground)
    }
}

/// The BEV positions of one frame's ground returns, bucketed on a square grid for radius queries.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct GroundHits {
    lo: [f32; 2],
    nx: usize,
    ny: usize,
    /// `start[c]..start[c + 1]` indexes `xy` for cell `c` (row-major in x).
    start: Vec<u32>,
    xy: Vec<[f32; 2]>,
    /// The sensor index of each hit, as `xy` (0 where built without sensors).
    sensor: Vec<u8>,
}

/// Grid cell side of [`GroundHits`], metres.
const HIT_CELL_M: f32 = 1.0;

impl GroundHits {
    /// The grid of `points` (BEV positions, metres). Extents beyond 4 M cells give an empty grid.
    pub fn build(points: &[[f32; 2]]) -> Self {
        Self::build_with_sensors(points, &[])
    }

    /// The grid of `points` (BEV positions, metres) seen by the sensors `sensor` (indices, as
    /// `points`; every hit is sensor 0's when it is shorter).
    pub fn build_with_sensors(points: &[[f32; 2]], sensor: &[u8]) -> Self {
        if points.is_empty() {
            return Self::default();
        }
        let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
        for p in points {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        let nx = ((hi[0] - lo[0]) / HIT_CELL_M).floor() as usize + 1;
        let ny = ((hi[1] - lo[1]) / HIT_CELL_M).floor() as usize + 1;
        if nx.saturating_mul(ny) > 4_000_000 {
            return Self::default();
        }
        let cell = |p: &[f32; 2]| {
            let ix = (((p[0] - lo[0]) / HIT_CELL_M) as usize).min(nx - 1);
            let iy = (((p[1] - lo[1]) / HIT_CELL_M) as usize).min(ny - 1);
            ix * ny + iy
        };
        let mut start = vec![0_u32; nx * ny + 1];
        for p in points {
            start[cell(p) + 1] += 1;
        }
        for c in 0..nx * ny {
            start[c + 1] += start[c];
        }
        let mut fill = start.clone();
        let mut xy = vec![[0.0; 2]; points.len()];
        let mut sensors = vec![0; points.len()];
        for (i, p) in points.iter().enumerate() {
            let c = cell(p);
            xy[fill[c] as usize] = *p;
            sensors[fill[c] as usize] = sensor.get(i).copied().unwrap_or(0);
            fill[c] += 1;
        }
        Self {
            lo,
            nx,
            ny,
            start,
            xy,
            sensor: sensors,
        }
    }

    /// Calls `f` with every hit within `radius` of `(x, y)`.
    fn for_each_within(&self, x: f64, y: f64, radius: f64, mut f: impl FnMut(f64, f64)) {
        self.for_each_hit_within(x, y, radius, |x, y, _| f(x, y));
    }

    /// Calls `f` with every hit within `radius` of `(x, y)` and the index of its sensor.
    pub(super) fn for_each_hit_within(
        &self,
        x: f64,
        y: f64,
        radius: f64,
        mut f: impl FnMut(f64, f64, u8),
    ) {
        if self.xy.is_empty() {
            return;
        }
        let to_cell = |v: f64, lo: f32, n: usize| {
            (((v - f64::from(lo)) / f64::from(HIT_CELL_M)).floor()).clamp(0.0, (n - 1) as f64)
                as usize
        };
        let (x0, x1) = (
            to_cell(x - radius, self.lo[0], self.nx),
            to_cell(x + radius, self.lo[0], self.nx),
        );
        let (y0, y1) = (
            to_cell(y - radius, self.lo[1], self.ny),
            to_cell(y + radius, self.lo[1], self.ny),
        );
        let r2 = radius * radius;
        for ix in x0..=x1 {
            for iy in y0..=y1 {
                let c = ix * self.ny + iy;
                let hits = self.start[c] as usize..self.start[c + 1] as usize;
                for (p, &s) in self.xy[hits.clone()].iter().zip(&self.sensor[hits]) {
                    let (dx, dy) = (f64::from(p[0]) - x, f64::from(p[1]) - y);
                    if dx * dx + dy * dy <= r2 {
                        f(f64::from(p[0]), f64::from(p[1]), s);
                    }
                }
            }
        }
    }
}

/// A BEV rectangle's test for containment, grown (or shrunk, when negative) by `margin` on every
/// side.
pub(super) fn contains(b: &RotatedBox, margin: f64, x: f64, y: f64) -> bool {
    let (s, c) = b.yaw_rad.sin_cos();
    let (dx, dy) = (x - b.center_m[0], y - b.center_m[1]);
    let u = dx * c + dy * s;
    let v = -dx * s + dy * c;
    u.abs() <= b.length_m / 2.0 + margin && v.abs() <= b.width_m / 2.0 + margin
}

/// `b` grown (or shrunk) by `margin` on every side, no extent below zero.
pub(super) fn grown(b: &RotatedBox, margin: f64) -> RotatedBox {
    RotatedBox {
        length_m: (b.length_m + 2.0 * margin).max(0.0),
        width_m: (b.width_m + 2.0 * margin).max(0.0),
        ..*b
    }
}

/// A heading in `(-pi/2, pi/2]` (the fitted boxes' convention).
fn half_turn(yaw: f64) -> f64 {
    use std::f64::consts::PI;
    let mut y = yaw.rem_euclid(PI);
    if y > PI / 2.0 {
        y -= PI;
    }
    y
}

/// The visible box `b` grown to a car's size with its length along its own axis (`swap` false)
/// or across it (`swap` true), keeping the sides towards `sensor` (BEV) in place; `None` when it
/// would not grow.
fn grown_towards_shadow(
    b: &FittedBox,
    sensor: [f64; 2],
    p: &CompletionParams,
    swap: bool,
) -> Option<FittedBox> {
    let (s, c) = b.yaw.sin_cos();
    let axes = [[c, s], [-s, c]];
    let extents = [b.length_m, b.width_m];
    let targets = if swap {
        [p.width_m, p.length_m]
    } else {
        [p.length_m, p.width_m]
    };
    let to_sensor = [sensor[0] - b.centre[0], sensor[1] - b.centre[1]];
    let mut centre = b.centre;
    let mut size = extents;
    for k in 0..2 {
        let grow = (targets[k] - extents[k]).max(0.0);
        if grow <= 0.0 {
            continue;
        }
        let towards = axes[k][0] * to_sensor[0] + axes[k][1] * to_sensor[1];
        // Keep the near side: the centre moves away from the sensor by half the growth.
        let away = if towards >= 0.0 { -1.0 } else { 1.0 };
        centre[0] += away * axes[k][0] * grow / 2.0;
        centre[1] += away * axes[k][1] * grow / 2.0;
        size[k] = extents[k] + grow;
    }
    if size == extents {
        return None;
    }
    let (length_m, width_m, yaw) = if size[0] >= size[1] {
        (size[0], size[1], b.yaw)
    } else {
        (
            size[1],
            size[0],
            half_turn(b.yaw + std::f64::consts::FRAC_PI_2),
        )
    };
    Some(FittedBox {
        centre,
        length_m,
        width_m,
        height_m: b.height_m,
        yaw,
        criterion_value: b.criterion_value,
    })
}

/// What the ground says of a grown box: `(observed, predicted)` ground returns in its grown part
/// (inside the grown box shrunk by `edge_margin_m`, outside the visible box grown by it), the
/// prediction from the density of the returns within `evidence_radius_m` outside the grown box.
fn ground_evidence(
    visible: &FittedBox,
    completed: &FittedBox,
    hits: &GroundHits,
    p: &CompletionParams,
) -> (f64, f64) {
    let (v, g) = (rotated(visible), rotated(completed));
    let (inner, vis_out, outer) = (
        grown(&g, -p.edge_margin_m),
        grown(&v, p.edge_margin_m),
        grown(&g, p.edge_margin_m),
    );
    let part_area = inner.bev_area_m2() - bev_intersection_area_m2(&inner, &vis_out);
    let r = p.evidence_radius_m.max(outer.length_m / 2.0 + 1.0);
    let around_area = std::f64::consts::PI * r * r - outer.bev_area_m2();
    if part_area <= 0.0 || around_area <= 0.0 {
        return (0.0, 0.0);
    }
    let (mut observed, mut around) = (0_u32, 0_u32);
    hits.for_each_within(g.center_m[0], g.center_m[1], r, |x, y| {
        if contains(&outer, 0.0, x, y) {
            if contains(&inner, 0.0, x, y) && !contains(&vis_out, 0.0, x, y) {
                observed += 1;
            }
        } else {
            around += 1;
        }
    });
    (
        f64::from(observed),
        f64::from(around) / around_area * part_area,
    )
}

/// The visible box `b` of a cluster of `num_points` points completed to a car's size, or `None`
/// when it is too small or too sparse to be a vehicle's part, or the ground under the grown part
/// is seen (nothing stands there) or unknown (module docs). `sensor` is the BEV position of the
/// sensor that saw most of it.
pub fn complete(
    b: &FittedBox,
    num_points: usize,
    sensor: [f64; 2],
    hits: &GroundHits,
    p: &CompletionParams,
) -> Option<FittedBox> {
    if !p.enabled
        || num_points < p.min_points
        || b.length_m.max(b.width_m) < p.min_visible_m
        || b.length_m.min(b.width_m) < p.min_visible_width_m
    {
        return None;
    }
    [false, true]
        .into_iter()
        .filter_map(|swap| {
            let c = grown_towards_shadow(b, sensor, p, swap)?;
            let (observed, predicted) = ground_evidence(b, &c, hits, p);
            (predicted >= p.min_expected_ground && observed <= p.max_ground_share * predicted)
                .then_some((observed / predicted, c))
        })
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, c)| c)
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;

    pub(in crate::discovery) fn boxed(centre: [f64; 2], l: f64, w: f64, yaw: f64) -> FittedBox {
        FittedBox {
            centre: [centre[0], centre[1], 0.75],
            length_m: l,
            width_m: w,
            height_m: 1.5,
            yaw,
            criterion_value: 0.0,
        }
    }

    /// Ground returns on a 0.25 m lattice over `[-15, 15]^2`, except inside `hidden` (BEV
    /// rectangles the sensor cannot see the ground in).
    fn ground_except(hidden: &[RotatedBox]) -> GroundHits {
        ground_lattice_except(hidden, 0.25)
    }

    /// Ground returns on a lattice of pitch `step` over `[-15, 15]^2`, except inside `hidden`.
    pub(in crate::discovery) fn ground_lattice_except(
        hidden: &[RotatedBox],
        step: f64,
    ) -> GroundHits {
        let n = (30.0 / step).round() as u32;
        let mut pts = Vec::new();
        for i in 0..=n {
            for j in 0..=n {
                let (x, y) = (-15.0 + step * f64::from(i), -15.0 + step * f64::from(j));
                if !hidden.iter().any(|h| contains(h, 0.0, x, y)) {
                    pts.push([x as f32, y as f32]);
                }
            }
        }
        GroundHits::build(&pts)
    }

    /// A BEV rectangle `l` x `w` along x centred at `(x, y)`.
    pub(in crate::discovery) fn rect(x: f64, y: f64, l: f64, w: f64) -> RotatedBox {
        RotatedBox {
            center_m: [x, y, 0.75],
            length_m: l,
            width_m: w,
            height_m: 1.5,
            yaw_rad: 0.0,
        }
    }

    fn car_at(x: f64, y: f64) -> RotatedBox {
        rect(x, y, 4.5, 1.9)
    }

    #[test]
    fn a_car_seen_by_its_near_end_is_grown_away_from_the_sensor() {
        // A car along +x centred at (2.25, 0), its ground hidden; the sensor far to the -x side
        // saw only its rear 1.5 m.
        let hits = ground_except(&[car_at(2.25, 0.0)]);
        // The fit lays its length (1.9 m) across the car: the car is laid across the fit.
        let visible = boxed([0.75, 0.0], 1.9, 1.5, std::f64::consts::FRAC_PI_2);
        let p = CompletionParams::default();
        let c = complete(&visible, 40, [-30.0, 0.0], &hits, &p).expect("completed");
        assert!((c.length_m - p.length_m).abs() < 1e-9 && (c.width_m - 1.9).abs() < 1e-9);
        assert!(c.yaw.abs() < 1e-9, "length along x: {}", c.yaw);
        // The near (rear) end stays at x = 0; the box grows towards +x.
        assert!(
            (c.centre[0] - p.length_m / 2.0).abs() < 1e-9,
            "{:?}",
            c.centre
        );
        assert!(c.centre[1].abs() < 1e-9);
    }

    #[test]
    fn a_wall_top_is_not_completed_into_its_shadow() {
        // A 0.3 m wide, 2 m long wall piece along x; the sensor at -y sees its face and the
        // ground beyond it is in its shadow, just as behind a car.
        let hits = ground_except(&[rect(0.0, 2.0, 2.0, 4.3)]);
        let visible = boxed([0.0, 0.0], 2.0, 0.3, 0.0);
        let p = CompletionParams::default();
        assert_eq!(complete(&visible, 60, [0.0, -20.0], &hits, &p), None);
        // The same part, were it roof-wide, would be completed: the shadow is what a car casts.
        let loose = CompletionParams {
            min_visible_width_m: 0.0,
            ..p
        };
        assert!(complete(&visible, 60, [0.0, -20.0], &hits, &loose).is_some());
    }

    #[test]
    fn a_post_or_pedestrian_over_open_ground_is_not_completed() {
        // Something 1.5 m x 0.6 m whose surroundings the sensor sees: ground all around. The
        // width guard is off, so the ground's evidence alone must reject it.
        let hits = ground_except(&[rect(0.0, 0.0, 1.5, 0.6)]);
        let visible = boxed([0.0, 0.0], 1.5, 0.6, 0.0);
        let p = CompletionParams {
            min_visible_width_m: 0.0,
            ..CompletionParams::default()
        };
        assert_eq!(complete(&visible, 40, [-30.0, 5.0], &hits, &p), None);
    }

    #[test]
    fn the_orientation_the_ground_supports_is_chosen() {
        // A car across the visible part's axis: its length along +y, the sensor on the -y side.
        let car = RotatedBox {
            yaw_rad: std::f64::consts::FRAC_PI_2,
            ..car_at(0.0, 1.5)
        };
        let hits = ground_except(&[car]);
        // Seen: the near 1.5 m of its length (along y) across its 1.9 m width (along x): the fit
        // lays the length axis along x.
        let visible = boxed([0.0, -0.0], 1.9, 1.5, 0.0);
        let p = CompletionParams::default();
        let c = complete(&visible, 40, [0.0, -30.0], &hits, &p).expect("completed");
        assert!(
            (c.yaw.abs() - std::f64::consts::FRAC_PI_2).abs() < 1e-9,
            "length along y: {}",
            c.yaw
        );
        assert!((c.centre[1] - (-0.75 + p.length_m / 2.0)).abs() < 1e-9);
    }

    #[test]
    fn no_ground_around_is_no_evidence() {
        let visible = boxed([0.0, 0.0], 1.5, 1.5, 0.0);
        let p = CompletionParams::default();
        assert_eq!(
            complete(&visible, 40, [-30.0, 0.0], &GroundHits::default(), &p),
            None
        );
        let off = CompletionParams {
            enabled: false,
            ..p
        };
        let hits = ground_except(&[car_at(2.25, 0.0)]);
        assert_eq!(complete(&visible, 40, [-30.0, 0.0], &hits, &off), None);
        // Too sparse, too small.
        assert_eq!(complete(&visible, 10, [-30.0, 0.0], &hits, &p), None);
        let speck = boxed([0.0, 0.0], 0.8, 0.5, 0.0);
        assert_eq!(complete(&speck, 40, [-30.0, 0.0], &hits, &p), None);
    }
}
