//! The site's traffic, learnt from the bag itself, for the objects that never move.
//!
//! A tracklet without sustained motion has its heading only modulo pi, and a vehicle that stands
//! still through the whole recording cannot say whether it is parked or waiting in a queue. The
//! resolved tracklets of the same recording can: their moving boxes mark where traffic flows and
//! in which direction. [`TrafficField`] keeps them on a BEV grid (a unit heading vector per
//! box), and [`TrafficField::orient`] turns a stationary tracklet to face the way the traffic
//! beside it flows (most parked cars face with the traffic of the lane beside them, and a queue
//! faces the way its lane flows), and labels it `vehicle.stopped` when it stands where traffic
//! flows the same way (in a running lane, not a parking lane).
//!
//! Offline, a tracklet whose body's shape said which way it faces (`RefinedTrack::
//! heading_from_shape`) keeps that direction unless it stands in a running lane.
//!
//! Limits: a vehicle parked against the traffic beside it comes out reversed unless its shape
//! says otherwise, and a queue whose lane carried no moving traffic during the recording stays
//! `vehicle.parked`.

use std::collections::BTreeMap;

use crate::geom::angle::wrap_pi;

use super::{HeadingSource, MotionState, RefinedBox, RefinedTrack};

/// Grid cell, metres.
const CELL_M: f64 = 1.0;
/// A unit vector's length in the field's fixed point.
const FIXED_ONE: f64 = (1u64 << 30) as f64;
/// A track that has travelled at least this far along its axis (first box to last) faces the way
/// it went, whatever the traffic says, metres (a slow mover, never fast enough for long enough to
/// resolve its heading; a parked car's jitter nets out well below this).
const OWN_TRAVEL_MIN_M: f64 = 1.0;
/// Gaussian weight of traffic by its distance sideways from the object's axis for the direction
/// vote, metres (the lane beside, 3.5 m off, weighs 0.22; the lane beyond it, 7 m off, 0.002),
/// within `LANE_REACH_M` ahead or behind ...
const DIRECTION_SIGMA_M: f64 = 2.0;
/// ... and this many sigmas sideways.
const DIRECTION_CUTOFF_SIGMAS: f64 = 3.0;
/// Traffic whose direction is farther than this from the object's axis (modulo pi) does not
/// count (crossing traffic), radians.
const PARALLEL_TOLERANCE_RAD: f64 = 0.44;
/// The weighted vote (in boxes) a direction needs (one pass in the lane beside at 10 m/s, a box
/// every metre over 40 m, weighs about 9) ...
const MIN_DIRECTION_VOTE: f64 = 1.0;
/// ... and its share of all the parallel traffic's weight (0.5: three to one).
const MIN_DIRECTION_DOMINANCE: f64 = 0.5;
/// Same-direction traffic at most this far sideways from the object's axis ...
const LANE_HALF_WIDTH_M: f64 = 1.0;
/// ... and this far ahead or behind it puts the object in a running lane, ...
const LANE_REACH_M: f64 = 20.0;
/// ... when at least this many boxes passed there.
const MIN_LANE_BOXES: f64 = 5.0;

/// Moving traffic on a BEV grid: per cell the sum of the unit heading vectors of the moving boxes
/// whose centre fell in it, in fixed point (so the field is the same to the bit whatever order
/// the tracks are added in: streamed and batch refinement agree), and ordered cells (the votes
/// are summed in one order).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrafficField {
    cells: BTreeMap<(i64, i64), [i64; 2]>,
}

impl TrafficField {
    /// An empty field.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds the boxes of `track` moving at `min_speed_mps` or faster, when its heading is resolved
    /// from motion (else its boxes say nothing about the direction).
    pub fn add_track(&mut self, track: &RefinedTrack, min_speed_mps: f64) {
        if !track.heading_resolved {
            return;
        }
        for b in &track.boxes {
            self.add_box(b, b.velocity_mps[0].hypot(b.velocity_mps[1]), min_speed_mps);
        }
    }

    /// Adds one box of a track whose heading is resolved from motion, when it moves at
    /// `speed_mps` (its own velocity's, or the tracker's online) and that is `min_speed_mps` or
    /// faster.
    pub fn add_box(&mut self, b: &RefinedBox, speed_mps: f64, min_speed_mps: f64) {
        if b.motion != MotionState::Moving || speed_mps < min_speed_mps {
            return;
        }
        let key = (
            (b.centre_m[0] / CELL_M).floor() as i64,
            (b.centre_m[1] / CELL_M).floor() as i64,
        );
        let (s, c) = b.yaw_rad.sin_cos();
        let cell = self.cells.entry(key).or_insert([0, 0]);
        cell[0] += (c * FIXED_ONE).round() as i64;
        cell[1] += (s * FIXED_ONE).round() as i64;
    }

    /// The net traffic in the field, in boxes (per cell the length of the summed heading
    /// vectors: boxes heading opposite ways in one cell cancel).
    pub fn len(&self) -> usize {
        self.cells
            .values()
            .map(|v| (v[0] as f64).hypot(v[1] as f64) / FIXED_ONE)
            .sum::<f64>()
            .round() as usize
    }

    /// Whether the field holds no traffic.
    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// For a tracklet whose heading is not resolved from motion: turns all its boxes by pi when
    /// the traffic beside it flows the other way, and labels its parked boxes stopped when it
    /// stands in a running lane. A tracklet facing the way its body's shape says
    /// (`heading_from_shape`) is turned only when it stands in a running lane (a queue faces the
    /// way its lane flows; beside the lane a car may be parked either way). Returns whether the
    /// boxes were turned. Resolved tracklets are left alone.
    pub fn orient(&self, track: &mut RefinedTrack) -> bool {
        if track.heading_resolved || track.boxes.is_empty() || self.cells.is_empty() {
            return false;
        }
        // The object's place and axis: its boxes' mean centre and mean axis (doubled angles).
        let n = track.boxes.len() as f64;
        let (mut cx, mut cy, mut s2, mut c2) = (0.0, 0.0, 0.0, 0.0);
        for b in &track.boxes {
            cx += b.centre_m[0] / n;
            cy += b.centre_m[1] / n;
            s2 += (2.0 * b.yaw_rad).sin();
            c2 += (2.0 * b.yaw_rad).cos();
        }
        let axis = 0.5 * s2.atan2(c2);
        let (sa, ca) = axis.sin_cos();
        let (first, last) = (&track.boxes[0], &track.boxes[track.boxes.len() - 1]);
        let travelled_m = (last.centre_m[0] - first.centre_m[0]) * ca
            + (last.centre_m[1] - first.centre_m[1]) * sa;
        let Some((facing, in_lane)) = self.decide([cx, cy], axis, travelled_m) else {
            return false;
        };
        if track.heading_from_shape && travelled_m.abs() < OWN_TRAVEL_MIN_M && !in_lane {
            return false;
        }
        let source = source_of(travelled_m);
        let mut turned = false;
        for b in &mut track.boxes {
            turned |= face(b, facing, in_lane, source);
        }
        turned
    }

    /// [`Self::orient`] for every unresolved track of `tracks`.
    pub fn orient_all(&self, tracks: &mut [RefinedTrack]) {
        for t in tracks.iter_mut() {
            self.orient(t);
        }
    }

    /// [`Self::orient`] for one box of a track whose heading is not resolved (online), which has
    /// travelled `travelled_m` along the box's heading since it was first seen: returns whether
    /// the box was turned.
    pub fn orient_box(&self, b: &mut RefinedBox, travelled_m: f64) -> bool {
        match self.decide([b.centre_m[0], b.centre_m[1]], b.yaw_rad, travelled_m) {
            Some((facing, in_lane)) => face(b, facing, in_lane, source_of(travelled_m)),
            None => false,
        }
    }

    /// The direction an object at `centre` with its axis along `axis` faces, and whether it
    /// stands in a running lane: the way it travelled when it went `OWN_TRAVEL_MIN_M` or more
    /// along its axis (then in a lane only when the lane flows that way), else the traffic's
    /// ([`Self::direction_at`]).
    fn decide(&self, centre: [f64; 2], axis: f64, travelled_m: f64) -> Option<(f64, bool)> {
        let traffic = self.direction_at(centre, axis);
        if travelled_m.abs() < OWN_TRAVEL_MIN_M {
            return traffic;
        }
        let facing = if travelled_m > 0.0 {
            axis
        } else {
            wrap_pi(axis + std::f64::consts::PI)
        };
        let in_lane = traffic.is_some_and(|(f, lane)| {
            lane && wrap_pi(f - facing).abs() < std::f64::consts::FRAC_PI_2
        });
        Some((facing, in_lane))
    }

    /// The direction an object at `centre` with its axis along `axis` (modulo pi) faces by the
    /// traffic, and whether it stands in a running lane; `None` when the traffic does not say.
    fn direction_at(&self, centre: [f64; 2], axis: f64) -> Option<(f64, bool)> {
        let (sa, ca) = axis.sin_cos();
        let reach = DIRECTION_SIGMA_M * DIRECTION_CUTOFF_SIGMAS;
        // The cells of a box around the query (the lane reach along any axis, and the side reach).
        let r = LANE_REACH_M.hypot(reach);
        let (i0, i1) = (
            ((centre[0] - r) / CELL_M).floor() as i64,
            ((centre[0] + r) / CELL_M).floor() as i64,
        );
        let (j0, j1) = (
            ((centre[1] - r) / CELL_M).floor() as i64,
            ((centre[1] + r) / CELL_M).floor() as i64,
        );
        let (mut beside, mut beside_total, mut lane, mut lane_total) = (0.0, 0.0, 0.0, 0.0);
        for (&(i, j), v) in self.cells.range((i0, j0)..=(i1, j1)) {
            if j < j0 || j > j1 {
                continue;
            }
            let px = (i as f64 + 0.5) * CELL_M - centre[0];
            let py = (j as f64 + 0.5) * CELL_M - centre[1];
            let v = [v[0] as f64 / FIXED_ONE, v[1] as f64 / FIXED_ONE];
            let count = v[0].hypot(v[1]);
            if count <= 0.0 {
                continue;
            }
            // The traffic's direction against the axis; its place along and across the axis.
            let cos_dir = (v[0] * ca + v[1] * sa) / count;
            if cos_dir.abs() < PARALLEL_TOLERANCE_RAD.cos() {
                continue;
            }
            let along = px * ca + py * sa;
            let across = -px * sa + py * ca;
            if across.abs() <= LANE_HALF_WIDTH_M && along.abs() <= LANE_REACH_M {
                lane += count * cos_dir.signum();
                lane_total += count;
            }
            if across.abs() <= reach && along.abs() <= LANE_REACH_M {
                let w = (-0.5 * across * across / (DIRECTION_SIGMA_M * DIRECTION_SIGMA_M)).exp();
                beside += w * count * cos_dir.signum();
                beside_total += w * count;
            }
        }
        // Standing in a running lane: its traffic's direction, and stopped. Else the traffic
        // beside it gives the direction.
        let decided = |vote: f64, total: f64, min: f64| {
            vote.abs() >= min && vote.abs() >= MIN_DIRECTION_DOMINANCE * total
        };
        let in_lane = decided(lane, lane_total, MIN_LANE_BOXES);
        let vote = if in_lane {
            lane
        } else if decided(beside, beside_total, MIN_DIRECTION_VOTE) {
            beside
        } else {
            return None;
        };
        // The object faces +axis when the traffic does.
        let facing = if vote > 0.0 {
            axis
        } else {
            wrap_pi(axis + std::f64::consts::PI)
        };
        Some((facing, in_lane))
    }
}

/// Turns `b` to face `facing` (within pi/2), and makes it stopped if parked `in_lane`; returns
/// whether it was turned.
/// What a direction [`TrafficField::decide`] gave rests on: the object's own travel when it went
/// `OWN_TRAVEL_MIN_M` or more along its axis, else the traffic.
fn source_of(travelled_m: f64) -> HeadingSource {
    if travelled_m.abs() >= OWN_TRAVEL_MIN_M {
        HeadingSource::Motion
    } else {
        HeadingSource::Traffic
    }
}

/// Turns `b` to face `facing` (modulo its axis), labels a parked box stopped when it stands in a
/// running lane, and records what its heading now rests on; returns whether it was turned.
fn face(b: &mut RefinedBox, facing: f64, in_lane: bool, source: HeadingSource) -> bool {
    b.heading_source = source;
    let turn = wrap_pi(b.yaw_rad - facing).abs() > std::f64::consts::FRAC_PI_2;
    if turn {
        b.yaw_rad = wrap_pi(b.yaw_rad + std::f64::consts::PI);
    }
    if in_lane && b.motion == MotionState::Parked {
        b.motion = MotionState::Stopped;
    }
    turn
}

#[cfg(test)]
mod tests {
    use super::*;

    fn track(id: u32, boxes: Vec<RefinedBox>, resolved: bool) -> RefinedTrack {
        RefinedTrack {
            track_id: id,
            size_lwh_m: [4.5, 1.8, 1.5],
            score: 0.9,
            aggregate_points: 1000,
            aligned_instances: boxes.len(),
            instances: boxes.len(),
            heading_resolved: resolved,
            heading_from_shape: false,
            boxes,
        }
    }

    fn bx(x: f64, y: f64, yaw: f64, v: [f64; 2], motion: MotionState) -> RefinedBox {
        RefinedBox {
            stamp_ns: 0,
            track_id: 1,
            centre_m: [x, y, 0.75],
            length_m: 4.5,
            width_m: 1.8,
            height_m: 1.5,
            yaw_rad: yaw,
            velocity_mps: v,
            score: 0.9,
            num_points: 100,
            interpolated: false,
            motion,
            heading_source: HeadingSource::Unresolved,
        }
    }

    /// Westbound traffic along y = 1.75 from x = 60 to x = 10.
    fn westbound() -> TrafficField {
        let pi = std::f64::consts::PI;
        let boxes = (0..100)
            .map(|k| {
                bx(
                    60.0 - 0.5 * k as f64,
                    1.75,
                    pi,
                    [-5.0, 0.0],
                    MotionState::Moving,
                )
            })
            .collect();
        let mut field = TrafficField::new();
        field.add_track(&track(1, boxes, true), 1.5);
        field
    }

    #[test]
    fn a_parked_car_beside_the_lane_faces_with_its_traffic_and_stays_parked() {
        let field = westbound();
        assert_eq!(field.len(), 100);
        // Parked 3.5 m to the side of the lane, its box saying yaw 0 (east).
        let mut t = track(
            2,
            vec![bx(30.0, 5.3, 0.0, [0.0, 0.0], MotionState::Parked); 10],
            false,
        );
        assert!(field.orient(&mut t));
        for b in &t.boxes {
            assert!(
                wrap_pi(b.yaw_rad - std::f64::consts::PI).abs() < 1e-9,
                "{b:?}"
            );
            assert_eq!(b.motion, MotionState::Parked);
            assert_eq!(b.heading_source, HeadingSource::Traffic);
        }
        // Already facing the traffic's way: unchanged.
        assert!(!field.orient(&mut t));
    }

    #[test]
    fn a_car_standing_in_the_lane_is_stopped() {
        let field = westbound();
        let mut t = track(
            3,
            vec![bx(20.0, 1.8, 0.02, [0.0, 0.0], MotionState::Parked); 10],
            false,
        );
        field.orient(&mut t);
        for b in &t.boxes {
            assert!(
                wrap_pi(b.yaw_rad - std::f64::consts::PI).abs() < 0.03,
                "{b:?}"
            );
            assert_eq!(b.motion, MotionState::Stopped);
            assert_eq!(b.heading_source, HeadingSource::Traffic);
        }
    }

    #[test]
    fn far_or_crossing_traffic_and_resolved_tracks_change_nothing() {
        let field = westbound();
        let original = vec![bx(30.0, 12.0, 0.0, [0.0, 0.0], MotionState::Parked); 5];
        // 10 m off the lane.
        let mut far = track(4, original.clone(), false);
        assert!(!field.orient(&mut far));
        assert_eq!(far.boxes, original);
        // Across the lane (heading north-south) on top of it.
        let across = vec![bx(30.0, 1.75, 1.5, [0.0, 0.0], MotionState::Parked); 5];
        let mut crossing = track(5, across.clone(), false);
        assert!(!field.orient(&mut crossing));
        assert_eq!(crossing.boxes, across);
        // Resolved from its own motion.
        let own = vec![bx(30.0, 1.75, 0.0, [0.0, 0.0], MotionState::Stopped); 5];
        let mut resolved = track(6, own.clone(), true);
        assert!(!field.orient(&mut resolved));
        assert_eq!(resolved.boxes, own);
    }

    #[test]
    fn the_field_does_not_depend_on_the_order_tracks_are_added_in() {
        let mk = |id: u32, y: f64, yaw: f64| {
            let boxes = (0..50)
                .map(|k| {
                    bx(
                        0.37 * k as f64,
                        y,
                        yaw + 0.001 * k as f64,
                        [5.0, 0.0],
                        MotionState::Moving,
                    )
                })
                .collect();
            track(id, boxes, true)
        };
        let tracks = [mk(1, 0.3, 0.1), mk(2, 0.4, 0.2), mk(3, 0.2, -0.3)];
        let mut a = TrafficField::new();
        let mut b = TrafficField::new();
        for t in &tracks {
            a.add_track(t, 1.5);
        }
        for t in tracks.iter().rev() {
            b.add_track(t, 1.5);
        }
        assert_eq!(a, b);
    }

    #[test]
    fn a_slow_mover_faces_the_way_it_went_not_the_traffic() {
        let field = westbound();
        // Creeps 3 m east along y = 5.3 (too slow to resolve), against the traffic beside it.
        let boxes = (0..30)
            .map(|k| {
                bx(
                    30.0 + 0.1 * k as f64,
                    5.3,
                    0.0,
                    [1.0, 0.0],
                    MotionState::Moving,
                )
            })
            .collect();
        let mut t = track(7, boxes, false);
        assert!(!field.orient(&mut t));
        assert!(t.boxes.iter().all(|b| b.yaw_rad.abs() < 1e-9));
        // The same box online, with its travel so far.
        let mut b = t.boxes[29];
        b.yaw_rad = std::f64::consts::PI;
        assert!(field.orient_box(&mut b, -2.9));
        assert!(b.yaw_rad.abs() < 1e-9, "{b:?}");
    }
}
