//! Online (causal) refinement for a live node: the same steps as offline with only the instances
//! seen so far.
//!
//! Per confirmed track the refiner keeps a growing aggregate in the frame of the track's first
//! refined instance, capped at `online_max_aggregate_points` (a coarser voxel grid, then every
//! k-th point, when the base voxels leave too many) at each refit; in between it grows by the
//! instances (up to twice the cap). Each frame, the new instance is aligned to the
//! aggregate by BEV ICP and added, the aggregate's box (the dimension so far) is refitted every
//! `online_refit_every` aligned instances (tracks in turn, by id, so that tracks born together
//! spread their refits over the frames), and the instance's pose is re-solved with the dimension
//! fixed. The cost per track and frame is bounded by the caps (ICP source points, aggregate
//! points, pose points), and the box comes out in the same frame (no added latency). Between
//! refits a track's frame is mostly the ICP; a refit (re-capping the aggregate, the L-shape
//! search on at most `online_heading_points` of it) costs about twice that. Tracks are refined
//! in parallel (rayon); the output is that of a sequential run.
//!
//! How it differs from [`super::refine_offline`]:
//! - the reference is the first instance, not the largest, and early boxes use the dimension of
//!   a partial aggregate (it grows as the object turns and passes the sensors);
//! - the bounds the instances' own extents put on the box (its width,
//!   [`RefineParams::instance_width_quantile`] and [`RefineParams::instance_side_band_m`], and its
//!   height, at most the median instance's top) are taken over the track's last `WIDTH_MEMORY`
//!   aligned instances, not over the whole tracklet;
//! - the velocity is the slope of a robust line through the track's last few refined centres
//!   ([`RefineParams::online_velocity_frames`]: causal, so it lags where the object speeds up or
//!   slows down), not through the refined centres on both sides of the frame; a coasting frame
//!   keeps the tracker's velocity (extrapolating the line's last one instead did no better);
//! - the heading is the tracker's (resolved once the track is fast enough), so the first frames of
//!   a track may still be modulo pi (each then follows the mean direction of the track's recent
//!   boxes, so it does not flip between frames);
//! - the velocity is not smoothed over later frames, and a stationary object is `vehicle.stopped`
//!   once it has been seen moving or stands in a lane where traffic has flowed so far: a car
//!   that has waited at a red light since its track began, in a lane nobody drove yet, is
//!   `vehicle.parked` until it drives off;
//! - a track whose heading is not resolved takes its direction from the traffic seen so far (the
//!   moving boxes of the resolved tracks up to this frame), so it may turn once when traffic first
//!   passes beside it;
//! - a stationary object's box is the running mean of its poses since it stopped (stable, but it
//!   moves slightly while the mean settles), not one pose for the whole stretch;
//! - the first `min_hits - 1` frames of a track (before the tracker confirms it) get no box, and no
//!   length filter is possible; a coasting frame gets the last refined pose moved by the velocity
//!   (extrapolation) instead of an interpolation.

use std::collections::{BTreeMap, VecDeque};

use rayon::prelude::*;

use crate::discovery::DiscoveredObject;
use crate::geom::angle::{align_yaw, wrap_pi};
use crate::track::TrackOutput;

use super::aggregate_box::{AggregateBox, FaceParams, fit_aggregate};
use super::geom::{Pose2, cap_points};
use super::icp::{BevTarget, icp_bev};
use super::instances::{Instance, InstanceBounds, OwnExtents, bev_of, instance_box_pose};
use super::theil_sen::theil_sen_xy;
use super::traffic::TrafficField;
use super::{HeadingSource, MotionState, RefineError, RefineParams, RefinedBox, tracklet_score};

/// Nanoseconds per second.
const NS_PER_S: f64 = 1e9;
/// Per-frame decay of [`OnlineTrack::heading`].
const HEADING_DECAY: f64 = 0.7;
/// Instances whose own extents a track keeps for the bounds on its width ([`InstanceBounds`]): the
/// last 10 s at 10 Hz, which bounds the memory and the cost of a refit.
pub(super) const WIDTH_MEMORY: usize = 100;
/// Refined centres a track needs before its velocity is their line's
/// ([`RefineParams::online_velocity_frames`]; fewer when that is smaller).
const MIN_VELOCITY_CENTRES: usize = 3;

#[derive(Debug, Clone)]
struct OnlineTrack {
    aggregate: Vec<[f32; 3]>,
    target: BevTarget,
    /// The box of the aggregate, in its frame.
    fitted: AggregateBox,
    hits: u32,
    aligned: u32,
    score_sum: f64,
    last: Option<(i64, Pose2, f64)>,
    /// Running sums over the current stationary run: x, y, sin 2yaw, cos 2yaw, z, count.
    still: Option<[f64; 6]>,
    /// Consecutive matched frames at `stationary_speed_mps` or faster (Kalman velocity).
    fast_run: usize,
    /// Whether a run of `heading_min_moving_frames` fast frames has been seen (see
    /// [`MotionState`]).
    moved: bool,
    /// Decaying sum of the unit heading vectors of the track's boxes: an unresolved frame follows
    /// its direction (one frame off by a right angle does not turn the rest).
    heading: [f64; 2],
    /// Centre of the track's first refined box, site frame.
    first_centre: Option<[f64; 2]>,
    /// Own extents of the last `WIDTH_MEMORY` instances ([`Instance::own_extents`]).
    extents: VecDeque<OwnExtents>,
    /// The last `online_velocity_frames` refined centres (site frame) and their times, seconds.
    centres: VecDeque<(f64, [f64; 2])>,
}

impl OnlineTrack {
    /// How far the track's last box is from its first along the heading `yaw_rad`, metres.
    fn travelled_along(&self, yaw_rad: f64) -> f64 {
        match (self.first_centre, self.last) {
            (Some(a), Some((_, b, _))) => {
                (b.x_m - a[0]) * yaw_rad.cos() + (b.y_m - a[1]) * yaw_rad.sin()
            }
            _ => 0.0,
        }
    }
}

/// One track's outcome of a frame ([`OnlineRefiner::update`]).
struct Stepped {
    id: u32,
    /// Whether the tracker has resolved the track's heading.
    resolved: bool,
    track: Option<OnlineTrack>,
    boxes: Vec<RefinedBox>,
    /// The tracker's speed of the track, m/s.
    speed_mps: f64,
}

/// The causal refiner; feed it the tracker's outputs and the frame's objects every frame.
#[derive(Debug, Clone)]
pub struct OnlineRefiner {
    params: RefineParams,
    tracks: BTreeMap<u32, OnlineTrack>,
    /// The moving boxes of resolved tracks so far ([`TrafficField`]).
    traffic: TrafficField,
}

impl OnlineRefiner {
    /// A refiner with validated parameters.
    pub fn new(params: RefineParams) -> Result<Self, RefineError> {
        params.validate()?;
        Ok(Self {
            params,
            tracks: BTreeMap::new(),
            traffic: TrafficField::new(),
        })
    }

    /// Tracks with refinement state.
    pub fn num_tracks(&self) -> usize {
        self.tracks.len()
    }

    /// The largest aggregate held (points), for checking the cap.
    pub fn max_aggregate_len(&self) -> usize {
        self.tracks
            .values()
            .map(|t| t.aggregate.len())
            .max()
            .unwrap_or(0)
    }

    /// The most instances' own extents a track holds for its box's bounds (at most
    /// `WIDTH_MEMORY`), for checking the memory.
    pub fn max_extents_len(&self) -> usize {
        self.tracks
            .values()
            .map(|t| t.extents.len())
            .max()
            .unwrap_or(0)
    }

    /// Refines one frame: `outputs` are the tracker's confirmed tracks of the frame, `objects` the
    /// frame's discovered objects their `detection` indices point into. Returns one box per output
    /// (coasting ones extrapolated), by track id. State of tracks no longer reported is dropped.
    ///
    /// Tracks are refined in parallel (rayon): each track's step reads only its own state and the
    /// frame, and the results are collected and applied in track-id order, so the output is the
    /// same as a sequential run's, whatever the number of threads.
    pub fn update(
        &mut self,
        stamp_ns: i64,
        outputs: &[TrackOutput],
        objects: &[DiscoveredObject],
    ) -> Vec<RefinedBox> {
        let p = self.params;
        let mut sorted: Vec<&TrackOutput> = outputs.iter().collect();
        sorted.sort_by_key(|o| o.id);
        // Work items in track-id order: the outputs of one track (one, unless an id repeats: those
        // are stepped in turn, in input order) with the track's state taken out of the map; what
        // is left in `previous` is no longer reported and is dropped.
        let mut previous = std::mem::take(&mut self.tracks);
        let work: Vec<(&[&TrackOutput], Option<OnlineTrack>)> = sorted
            .chunk_by(|a, b| a.id == b.id)
            .map(|group| (group, group.first().and_then(|o| previous.remove(&o.id))))
            .collect();
        drop(previous);
        let done: Vec<Stepped> = work
            .into_par_iter()
            .map(|(group, mut track)| {
                let mut boxes = Vec::with_capacity(group.len());
                for o in group {
                    let (next, refined) = step_track(&p, stamp_ns, o, objects, track);
                    track = next;
                    boxes.extend(refined);
                }
                let resolved = group.last().is_some_and(|o| o.heading_resolved);
                // The traffic takes the Kalman speed (as the motion state does, see `step_track`).
                let speed_mps = group
                    .last()
                    .map_or(0.0, |o| o.velocity_mps[0].hypot(o.velocity_mps[1]));
                Stepped {
                    id: group.first().map_or(0, |o| o.id),
                    resolved,
                    track,
                    boxes,
                    speed_mps,
                }
            })
            .collect();
        let mut out = Vec::with_capacity(outputs.len());
        for Stepped {
            id,
            resolved,
            mut track,
            mut boxes,
            speed_mps,
        } in done
        {
            // Resolved tracks add their traffic; the others take their direction from it.
            if p.traffic_context {
                for b in &mut boxes {
                    if resolved {
                        self.traffic.add_box(b, speed_mps, p.heading_min_speed_mps);
                    } else if let Some(t) = track.as_mut()
                        && self.traffic.orient_box(b, t.travelled_along(b.yaw_rad))
                    {
                        // Later frames follow the turned box.
                        if let Some((_, last, _)) = t.last.as_mut() {
                            last.yaw_rad = b.yaw_rad;
                        }
                        t.heading = [b.yaw_rad.cos(), b.yaw_rad.sin()];
                    }
                }
            }
            if let Some(track) = track {
                self.tracks.insert(id, track);
            }
            out.extend(boxes);
        }
        out
    }
}

/// The box of `points` (an aggregate in a track's frame), its width within the bounds the own
/// extents of the track's recent instances put on it.
fn fit_track(
    points: &[[f32; 3]],
    extents: &mut VecDeque<OwnExtents>,
    p: &RefineParams,
) -> Option<AggregateBox> {
    let bounds = Some(InstanceBounds::of(extents.make_contiguous(), p));
    fit_aggregate(points, &FaceParams::of(p), p.online_heading_points, bounds)
}

/// The heading source of an online box before the traffic is asked: the tracker's motion once it
/// resolved the heading from it, else nothing.
fn resolved_source(resolved: bool) -> HeadingSource {
    if resolved {
        HeadingSource::Motion
    } else {
        HeadingSource::Unresolved
    }
}

/// One track's step of a frame: its next state (`None`: no state yet) and its box, if any.
fn step_track(
    p: &RefineParams,
    stamp_ns: i64,
    o: &TrackOutput,
    objects: &[DiscoveredObject],
    track: Option<OnlineTrack>,
) -> (Option<OnlineTrack>, Option<RefinedBox>) {
    // The heading follows the tracker's once it is resolved from motion; before, each frame
    // follows the track's last box (the tracker's yaw is then modulo pi in (-pi/2, pi/2], and
    // near +-pi/2 it would flip the box between frames).
    let resolved = o.heading_resolved;
    let reference = |followed: Option<f64>| match followed {
        Some(y) if !resolved => y,
        _ => o.bbox.yaw_rad,
    };
    let velocity_mps = [o.velocity_mps[0], o.velocity_mps[1]];
    let object = o.detection.and_then(|i| objects.get(i));
    let Some(object) = object else {
        // Coasting: the last refined pose moved by the velocity.
        let refined = track.as_ref().and_then(|track| {
            let (t0, pose, z) = track.last?;
            let dt_s = (stamp_ns - t0) as f64 / NS_PER_S;
            let s = track.fitted.size_lwh_m;
            Some(RefinedBox {
                stamp_ns,
                track_id: o.id,
                centre_m: [
                    pose.x_m + velocity_mps[0] * dt_s,
                    pose.y_m + velocity_mps[1] * dt_s,
                    z,
                ],
                length_m: s[0],
                width_m: s[1],
                height_m: s[2],
                yaw_rad: wrap_pi(align_yaw(pose.yaw_rad, reference(Some(pose.yaw_rad)))),
                velocity_mps,
                score: o.score * p.interpolated_score_factor,
                num_points: 0,
                interpolated: true,
                motion: MotionState::classify(
                    velocity_mps[0].hypot(velocity_mps[1]),
                    track.moved,
                    p.stationary_speed_mps,
                ),
                heading_source: resolved_source(resolved),
            })
        });
        return (track, refined);
    };
    let inst = Instance::new(object, o.bbox.yaw_rad, velocity_mps, p);
    let mut track = match track {
        Some(track) => track,
        None => {
            let mut extents: VecDeque<OwnExtents> = inst.own_extents(p).into_iter().collect();
            let Some(fitted) = fit_track(&inst.local, &mut extents, p) else {
                return (None, None);
            };
            OnlineTrack {
                target: BevTarget::new(bev_of(&inst.local)),
                aggregate: cap_points(&inst.local, p.voxel_m, p.online_max_aggregate_points),
                fitted,
                hits: 0,
                aligned: 0,
                score_sum: 0.0,
                last: None,
                still: None,
                fast_run: 0,
                moved: false,
                heading: [0.0, 0.0],
                first_centre: None,
                extents,
                centres: VecDeque::new(),
            }
        }
    };
    track.hits += 1;
    track.score_sum += inst.score;
    if velocity_mps[0].hypot(velocity_mps[1]) >= p.stationary_speed_mps {
        track.fast_run += 1;
        track.moved |= track.fast_run >= p.heading_min_moving_frames;
    } else {
        track.fast_run = 0;
    }
    let mut agg_from_object = Pose2::IDENTITY;
    if track.hits == 1 {
        track.aligned += 1;
    } else if inst.length_m <= track.fitted.size_lwh_m[0] * p.max_instance_length_ratio {
        let r = icp_bev(
            &track.target,
            &inst.local_bev(),
            Pose2::IDENTITY,
            &p.online_icp,
        );
        if r.converged {
            track.aligned += 1;
            agg_from_object = r.target_from_source;
            // The instances the aggregate holds bound its box (as offline).
            if let Some(e) = inst.own_extents(p) {
                if track.extents.len() == WIDTH_MEMORY {
                    track.extents.pop_front();
                }
                track.extents.push_back(e);
            }
            let map = agg_from_object.mapper();
            track.aggregate.extend(inst.local.iter().map(|q| {
                let a = map([f64::from(q[0]), f64::from(q[1])]);
                [a[0] as f32, a[1] as f32, q[2]]
            }));
            // The target and the box follow the aggregate every few instances; the aggregate is
            // re-capped for them (or when it doubles), not on every instance. Tracks refit in
            // turn (offset by their id), so tracks born together do not all refit in one frame.
            let refit = track
                .aligned
                .wrapping_add(o.id)
                .is_multiple_of(p.online_refit_every.max(1));
            if refit || track.aggregate.len() > 2 * p.online_max_aggregate_points {
                track.aggregate =
                    cap_points(&track.aggregate, p.voxel_m, p.online_max_aggregate_points);
            }
            if refit {
                track.target = BevTarget::new(bev_of(&track.aggregate));
                if let Some(fitted) = fit_track(&track.aggregate, &mut track.extents, p) {
                    track.fitted = fitted;
                }
            }
        }
    }
    let size = track.fitted.size_lwh_m;
    let mut pose = instance_box_pose(
        &inst,
        agg_from_object,
        &track.fitted,
        p.resolve_pose,
        &p.online_pose,
    );
    let followed = (track.heading != [0.0, 0.0]).then(|| track.heading[1].atan2(track.heading[0]));
    pose.yaw_rad = wrap_pi(align_yaw(pose.yaw_rad, reference(followed)));
    let mut z = inst.ground_z_m + 0.5 * size[2];
    let mut v = velocity_mps;
    // The velocity: a robust line through the last refined centres (the Kalman velocity until
    // there are enough); the stationary test below stays on the smoother Kalman velocity.
    if let Some(n) = p.online_velocity_frames {
        if track.centres.len() >= n {
            track.centres.pop_front();
        }
        let t0_s = stamp_ns as f64 / NS_PER_S;
        track.centres.push_back((t0_s, [pose.x_m, pose.y_m]));
        if track.centres.len() >= n.min(MIN_VELOCITY_CENTRES) {
            let t_s: Vec<f64> = track.centres.iter().map(|c| c.0).collect();
            let xy: Vec<[f64; 2]> = track.centres.iter().map(|c| c.1).collect();
            if let Some((velocity, _)) = theil_sen_xy(&t_s, &xy, t0_s) {
                v = velocity;
            }
        }
    }
    // The motion state (and the traffic, see `update`) stays on the Kalman speed: the line through
    // a few refined centres is noisier at a crawl, which on the busy crossing turned standing
    // cars into moving ones and starved the traffic field (online AOE 0.188 -> 0.564).
    let mut kalman_speed_mps = velocity_mps[0].hypot(velocity_mps[1]);
    if kalman_speed_mps < p.stationary_speed_mps {
        let s = track.still.get_or_insert([0.0; 6]);
        s[0] += pose.x_m;
        s[1] += pose.y_m;
        s[2] += (2.0 * pose.yaw_rad).sin();
        s[3] += (2.0 * pose.yaw_rad).cos();
        s[4] += z;
        s[5] += 1.0;
        let n = s[5];
        let yaw = align_yaw(0.5 * s[2].atan2(s[3]), pose.yaw_rad);
        pose = Pose2::new(s[0] / n, s[1] / n, wrap_pi(yaw));
        z = s[4] / n;
        v = [0.0, 0.0];
        kalman_speed_mps = 0.0;
    } else {
        track.still = None;
    }
    track.last = Some((stamp_ns, pose, z));
    track.first_centre.get_or_insert([pose.x_m, pose.y_m]);
    track.heading = [
        HEADING_DECAY * track.heading[0] + pose.yaw_rad.cos(),
        HEADING_DECAY * track.heading[1] + pose.yaw_rad.sin(),
    ];
    let score = tracklet_score(
        track.score_sum / f64::from(track.hits),
        o.hits,
        f64::from(track.aligned) / f64::from(track.hits),
        p.score_length_scale,
    );
    let refined = RefinedBox {
        stamp_ns,
        track_id: o.id,
        centre_m: [pose.x_m, pose.y_m, z],
        length_m: size[0],
        width_m: size[1],
        height_m: size[2],
        yaw_rad: pose.yaw_rad,
        velocity_mps: v,
        score,
        num_points: inst.num_points,
        interpolated: false,
        motion: MotionState::classify(kalman_speed_mps, track.moved, p.stationary_speed_mps),
        heading_source: resolved_source(o.heading_resolved),
    };
    (Some(track), Some(refined))
}
