//! Open-footprint check: the ground under a vehicle is hidden, so a box under which the rays
//! reach the ground where a body would have stopped them is not a vehicle's.
//!
//! A sensor on a pole looks down on a vehicle's roof and the faces turned towards it. A ray can
//! pass under the body's near edge only below its under-body clearance, and a ray that does comes
//! down to the ground within `clearance * d / H` of that edge (`d` the ray's BEV length from the
//! sensor, `H` the sensor's height above the box's ground). Deeper under the box than that, no
//! ground return is possible under a vehicle. Clusters that pass the dimension filter without
//! being vehicles often stand over open ground: a railing or a low fence (its box spans the rail
//! and the road beside it), a sign post with a few neighbouring returns, the sparse top of a bush.
//! Their boxes hold, deep inside, about as many ground returns as the ground around predicts.
//!
//! The evidence, per box and per sensor: the sensor's ground returns of the current frame inside
//! the box shrunk by `edge_margin_m` that lie deeper than the clearance allows, measured along
//! their ray back to the sensor (to where it enters the box); against what that sensor's return
//! density within `evidence_radius_m` around the box predicts for the part of the footprint that
//! deep, found by sampling it. Summed over sensors.
//!
//! What it assumes, and where it fails:
//! - The ground around is observed: below `min_expected_ground` predicted returns (far away, in
//!   another object's shadow, where the ground model has no cells, a box too narrow to have a
//!   deep part) there is no evidence and the box is kept.
//! - The box is the vehicle's: a box fitted over a vehicle and the road beside it (a cluster that
//!   joined a vehicle and clutter) is rejected at that scale and found at another.
//! - No vehicle the check covers has more clearance than `clearance_m`; trucks and trailers with a
//!   high floor are longer than `max_length_m` and not checked.
//! - The frame's ground classification decides what is a ground return: a ground model that took
//!   a structure's flat top for ground counts that top's returns as ground.

use super::completion::{GroundHits, contains, grown};
use super::rotated_of;
use crate::boxfit::FittedBox;
use crate::geom::iou::RotatedBox;
use crate::params::{ParamError, non_negative, positive};

/// Parameters of the open-footprint check.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FootprintParams {
    /// Reject boxes under which the ground is seen (false: no check).
    pub enabled: bool,
    /// Largest under-body clearance of the vehicles checked, metres: rays below it may reach
    /// the ground near the box's edges.
    pub clearance_m: f64,
    /// Ground returns within this of the box's outline do not count (the fit's uncertainty),
    /// metres.
    pub edge_margin_m: f64,
    /// Radius around the box within which the ground's return density is measured, metres.
    pub evidence_radius_m: f64,
    /// A box is rejected when the part of its footprint no ray under a body reaches holds more
    /// than this share of the ground returns predicted for it (a vehicle's: none; open ground:
    /// about 1).
    pub max_ground_share: f64,
    /// Fewer predicted ground returns in that part than this: no evidence, the box is kept.
    pub min_expected_ground: f64,
    /// Boxes longer than this are not checked (high-floored trucks and trailers), metres.
    pub max_length_m: f64,
}

impl Default for FootprintParams {
    fn default() -> Self {
        Self {
            enabled: true,
            clearance_m: 0.6,
            edge_margin_m: 0.3,
            evidence_radius_m: 6.0,
            max_ground_share: 0.75,
            min_expected_ground: 10.0,
            max_length_m: 7.0,
        }
    }
}

impl FootprintParams {
    /// Checks ranges; the error names the key, its value and the allowed range.
    pub fn validate(&self) -> Result<(), ParamError> {
        non_negative("clearance_m", self.clearance_m)?;
        non_negative("edge_margin_m", self.edge_margin_m)?;
        positive("evidence_radius_m", self.evidence_radius_m)?;
        non_negative("max_ground_share", self.max_ground_share)?;
        non_negative("min_expected_ground", self.min_expected_ground)?;
        positive("max_length_m", self.max_length_m)
    }
}

/// Pitch of the samples that measure a footprint's deep part, metres.
const SAMPLE_M: f64 = 0.1;

/// The BEV distance from `q` (inside `b`) along its ray back towards `sensor` to `b`'s outline:
/// how deep under the box the ray reached the ground.
fn depth_under(b: &RotatedBox, q: [f64; 2], sensor: [f64; 2]) -> f64 {
    let (s, c) = b.yaw_rad.sin_cos();
    let (dx, dy) = (q[0] - b.center_m[0], q[1] - b.center_m[1]);
    let local = [dx * c + dy * s, -dx * s + dy * c];
    let (rx, ry) = (sensor[0] - q[0], sensor[1] - q[1]);
    let norm = rx.hypot(ry);
    if norm <= 0.0 {
        return 0.0;
    }
    let dir = [(rx * c + ry * s) / norm, (-rx * s + ry * c) / norm];
    let half = [b.length_m / 2.0, b.width_m / 2.0];
    (0..2)
        .filter(|&k| dir[k] != 0.0)
        .map(|k| ((half[k] * dir[k].signum() - local[k]) / dir[k]).max(0.0))
        .fold(f64::INFINITY, f64::min)
}

/// Whether a ground return at `q` under box `b` lies deeper than a ray under a body of
/// `clearance` could reach, seen from `sensor` (site frame) over ground at `ground_z`.
fn too_deep(b: &RotatedBox, q: [f64; 2], sensor: [f32; 3], ground_z: f64, clearance: f64) -> bool {
    let o = [f64::from(sensor[0]), f64::from(sensor[1])];
    let height = f64::from(sensor[2]) - ground_z;
    if height <= clearance {
        return false;
    }
    let d = (q[0] - o[0]).hypot(q[1] - o[1]);
    depth_under(b, q, o) * height > clearance * d
}

/// `(observed, predicted)` ground returns deeper under box `b` than a body's clearance allows,
/// summed over the sensors `origins` (site frame, by sensor index; unknown ones do not count).
fn ground_under(
    b: &FittedBox,
    hits: &GroundHits,
    origins: &[Option<[f32; 3]>],
    p: &FootprintParams,
) -> (f64, f64) {
    let rb = rotated_of(b);
    let ground_z = b.centre[2] - b.height_m / 2.0;
    let (inner, outer) = (grown(&rb, -p.edge_margin_m), grown(&rb, p.edge_margin_m));
    let r = p.evidence_radius_m.max(outer.length_m / 2.0 + 1.0);
    let around_area = std::f64::consts::PI * r * r - outer.bev_area_m2();
    if inner.bev_area_m2() <= 0.0 || around_area <= 0.0 {
        return (0.0, 0.0);
    }
    let mut around = vec![0_u32; origins.len()];
    let mut observed = 0_u32;
    hits.for_each_hit_within(rb.center_m[0], rb.center_m[1], r, |x, y, s| {
        let Some(&Some(o)) = origins.get(usize::from(s)) else {
            return;
        };
        if !contains(&outer, 0.0, x, y) {
            around[usize::from(s)] += 1;
        } else if contains(&inner, 0.0, x, y) && too_deep(&rb, [x, y], o, ground_z, p.clearance_m) {
            observed += 1;
        }
    });
    // The deep part's area, per sensor, from samples over the shrunk footprint.
    let (s, c) = inner.yaw_rad.sin_cos();
    let (nu, nv) = (
        (inner.length_m / SAMPLE_M).ceil().max(1.0) as usize,
        (inner.width_m / SAMPLE_M).ceil().max(1.0) as usize,
    );
    let cell_area = inner.bev_area_m2() / (nu * nv) as f64;
    let mut predicted = 0.0;
    for (k, o) in origins.iter().enumerate() {
        let Some(o) = *o else { continue };
        if around[k] == 0 {
            continue;
        }
        let mut deep = 0_u32;
        for i in 0..nu {
            for j in 0..nv {
                let u = (i as f64 + 0.5) / nu as f64 * inner.length_m - inner.length_m / 2.0;
                let v = (j as f64 + 0.5) / nv as f64 * inner.width_m - inner.width_m / 2.0;
                let q = [
                    inner.center_m[0] + u * c - v * s,
                    inner.center_m[1] + u * s + v * c,
                ];
                deep += u32::from(too_deep(&rb, q, o, ground_z, p.clearance_m));
            }
        }
        predicted += f64::from(around[k]) / around_area * f64::from(deep) * cell_area;
    }
    (f64::from(observed), predicted)
}

/// True when the ground is seen under box `b` where a vehicle's body would hide it: the check is
/// on, `b` is not longer than `max_length_m`, at least `min_expected_ground` ground returns are
/// predicted deeper under it than its clearance allows, and more than `max_ground_share` of them
/// are there. `origins` are the sensors' positions (site frame) by sensor index.
pub fn open_beneath(
    b: &FittedBox,
    hits: &GroundHits,
    origins: &[Option<[f32; 3]>],
    p: &FootprintParams,
) -> bool {
    if !p.enabled || b.length_m > p.max_length_m {
        return false;
    }
    let (observed, predicted) = ground_under(b, hits, origins, p);
    predicted >= p.min_expected_ground && observed > p.max_ground_share * predicted
}

#[cfg(test)]
mod tests {
    use super::super::completion::tests::{boxed, ground_lattice_except, rect};
    use super::*;

    /// A 0.1 m lattice: a railing's 0.1 m strip hides one row of it.
    const PITCH_M: f64 = 0.1;

    /// One sensor 7 m above the ground, 20 m from the origin along -x (the boxes' length axis).
    const SENSOR: [Option<[f32; 3]>; 1] = [Some([-20.0, 0.0, 7.0])];
    /// The same, along -y (across the boxes).
    const SIDE_SENSOR: [Option<[f32; 3]>; 1] = [Some([0.0, -20.0, 7.0])];

    /// A box along x centred at the origin on ground at z = 0.
    fn on_ground(l: f64, w: f64) -> FittedBox {
        boxed([0.0, 0.0], l, w, 0.0)
    }

    #[test]
    fn a_car_hides_the_ground_beneath_it_and_a_railing_does_not() {
        let p = FootprintParams::default();
        // A car: its footprint and the shadow behind it hold no ground returns.
        let car = ground_lattice_except(&[rect(3.0, 0.0, 10.6, 1.9)], PITCH_M);
        assert!(!open_beneath(&on_ground(4.6, 1.9), &car, &SENSOR, &p));
        // A railing 4.5 m long seen along its length, whose box is 2 m wide: only a 0.1 m strip
        // of it is hidden.
        let railing = ground_lattice_except(&[rect(0.0, 0.0, 4.5, 0.1)], PITCH_M);
        let railing_box = on_ground(4.5, 2.0);
        assert!(open_beneath(&railing_box, &railing, &SENSOR, &p));
        // Longer than any vehicle the check covers: kept.
        assert!(!open_beneath(&on_ground(8.0, 2.0), &railing, &SENSOR, &p));
        // Seen across, a 2 m wide box has no part deeper than a 0.6 m clearance lets rays reach
        // from 20 m: no evidence, kept (the check's blind spot).
        assert!(!open_beneath(&railing_box, &railing, &SIDE_SENSOR, &p));
        // Off: kept.
        let off = FootprintParams {
            enabled: false,
            ..p
        };
        assert!(!open_beneath(&railing_box, &railing, &SENSOR, &off));
        // Unknown sensor positions: no evidence.
        assert!(!open_beneath(&railing_box, &railing, &[None], &p));
    }

    #[test]
    fn ground_seen_under_a_high_floor_near_its_edge_is_not_evidence() {
        // A van whose body starts 0.5 m up: rays pass under its near side and reach the ground
        // up to 0.5 * 20 / 7 = 1.4 m in; the far side stays hidden.
        let p = FootprintParams::default();
        let van = ground_lattice_except(&[rect(0.0, 1.9, 5.0, 4.6)], PITCH_M);
        assert!(!open_beneath(&on_ground(5.0, 2.0), &van, &SIDE_SENSOR, &p));
        // A 3.6 m wide box whose ground is seen 3.3 m in from its near side: deeper than any
        // ray under a 0.6 m floor reaches.
        let open = ground_lattice_except(&[rect(0.0, 3.5, 5.0, 4.0)], PITCH_M);
        assert!(open_beneath(&on_ground(5.0, 3.6), &open, &SIDE_SENSOR, &p));
        // Its depth measure: along the ray back to the sensor (straight down -y here).
        let b = rotated_of(&on_ground(5.0, 2.0));
        assert!((depth_under(&b, [0.0, 0.4], [0.0, -20.0]) - 1.4).abs() < 1e-9);
        assert!((depth_under(&b, [2.0, 0.0], [20.0, 0.0]) - 0.5).abs() < 1e-9);
    }

    #[test]
    fn no_ground_around_is_no_evidence() {
        let p = FootprintParams::default();
        let railing_box = on_ground(4.5, 2.0);
        assert!(!open_beneath(
            &railing_box,
            &GroundHits::build(&[]),
            &SENSOR,
            &p
        ));
        // Sparse ground (a ring of 40 returns): fewer returns predicted than the evidence needs.
        let sparse: Vec<[f32; 2]> = (0..40)
            .map(|k| {
                let a = f64::from(k) * 0.157;
                [(4.0 * a.cos()) as f32, (4.0 * a.sin()) as f32]
            })
            .collect();
        assert!(!open_beneath(
            &railing_box,
            &GroundHits::build(&sparse),
            &SENSOR,
            &p
        ));
    }

    #[test]
    fn invalid_params_name_the_key() {
        let p = FootprintParams {
            max_length_m: 0.0,
            ..FootprintParams::default()
        };
        let e = p.validate().unwrap_err().to_string();
        assert!(e.contains("max_length_m"), "{e}");
    }
}
