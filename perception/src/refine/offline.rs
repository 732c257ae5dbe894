//! Offline refinement of whole tracklets (non-causal; the labels).

use std::collections::VecDeque;
use std::ops::Range;

use crate::geom::angle::{align_yaw, wrap_pi};
use crate::track::Tracklet;

use super::aggregate_box::{AggregateBox, FaceParams, fit_aggregate, fit_to_instances};
use super::geom::{Pose2, cap_points, stride_subsample};
use super::icp::icp_bev_with_heights;
use super::instances::{
    Instance, InstanceBounds, OwnExtents, bev_target, heights_of, instance_box_pose,
};
use super::pose::fit_fixed_size_pose;
use super::shape_heading::cabin_offset;
use super::theil_sen::theil_sen_xy;
use super::traffic::TrafficField;
use super::{
    AlignTarget, FrameObjects, HeadingSource, MotionState, RefineError, RefineParams, RefinedBox,
    RefinedTrack, VelocitySource, tracklet_score,
};

/// Nanoseconds per second.
const NS_PER_S: f64 = 1e9;
/// Frames whose mean direction an unresolved frame's heading follows.
const HEADING_MEMORY: usize = 5;
/// The growing aggregate's ICP target is rebuilt after every this many added instances (and
/// after each of the first ones).
const GROWING_TARGET_EVERY: usize = 5;

/// The robust line through a frame's neighbouring refined centres, at the frame's stamp.
#[derive(Debug, Clone, Copy)]
struct LocalLine {
    velocity_mps: [f64; 2],
    centre_m: [f64; 2],
    /// Centres it was fitted to.
    support: usize,
}

/// Per slot: whether it is part of a run of at least `min_frames` consecutive slots at
/// `min_speed_mps` or faster.
fn sustained_runs(slots: &[Slot], min_speed_mps: f64, min_frames: usize) -> Vec<bool> {
    let fast: Vec<bool> = slots
        .iter()
        .map(|s| s.velocity_mps[0].hypot(s.velocity_mps[1]) >= min_speed_mps)
        .collect();
    let mut sustained = vec![false; slots.len()];
    let mut k = 0;
    while k < fast.len() {
        let start = k;
        while k < fast.len() && fast[k] {
            k += 1;
        }
        if k - start >= min_frames {
            sustained[start..k].fill(true);
        }
        k = k.max(start + 1);
    }
    sustained
}

/// Looks up a frame by stamp in frames sorted by stamp.
fn frame_at(
    frames: &[FrameObjects],
    track_id: u32,
    stamp_ns: i64,
) -> Result<&FrameObjects, RefineError> {
    frames
        .binary_search_by_key(&stamp_ns, |f| f.stamp_ns)
        .ok()
        .and_then(|i| frames.get(i))
        .ok_or(RefineError::UnknownFrame { track_id, stamp_ns })
}

/// Refines every tracklet (those with fewer than `min_tracklet_hits` matched detections scored
/// down by `short_tracklet_score_factor`, or left out when it is 0); `frames` must be
/// sorted by stamp and hold every frame the tracklets refer to. Tracks come out in tracklet order,
/// each with one box per frame (coasting frames interpolated when `fill_coasting`). With
/// `traffic_context`, the tracklets that never move are then oriented by the traffic of the
/// others ([`TrafficField::orient`]).
pub fn refine_offline(
    tracklets: &[Tracklet],
    frames: &[FrameObjects],
    params: &RefineParams,
) -> Result<Vec<RefinedTrack>, RefineError> {
    let mut out = refine_tracklets(tracklets, frames, params)?;
    if params.traffic_context {
        let mut field = TrafficField::new();
        for t in &out {
            field.add_track(t, params.heading_min_speed_mps);
        }
        field.orient_all(&mut out);
    }
    Ok(out)
}

/// [`refine_offline`] without the traffic context.
pub(super) fn refine_tracklets(
    tracklets: &[Tracklet],
    frames: &[FrameObjects],
    params: &RefineParams,
) -> Result<Vec<RefinedTrack>, RefineError> {
    params.validate()?;
    let mut out = Vec::new();
    for t in tracklets {
        let short = t.hits < params.min_tracklet_hits;
        if short && params.short_tracklet_score_factor <= 0.0 {
            continue;
        }
        if let Some(mut r) = refine_tracklet(t, frames, params)? {
            if short {
                let f = params.short_tracklet_score_factor;
                r.score *= f;
                for b in &mut r.boxes {
                    b.score *= f;
                }
            }
            out.push(r);
        }
    }
    Ok(out)
}

/// Per-entry working state of [`refine_tracklet`]: one per tracklet entry, matched or coasting,
/// in entry order.
#[derive(Debug, Clone, Copy)]
struct Slot {
    /// The entry's frame stamp, nanoseconds.
    stamp_ns: i64,
    /// The refined BEV pose of the box centre (site frame); `None` until one is known.
    pose: Option<Pose2>,
    /// Height of the box centre (site frame), metres.
    z_m: f64,
    /// BEV velocity (site frame), m/s.
    velocity_mps: [f64; 2],
    /// Points of the matched detection (0 for a coasting entry).
    num_points: u32,
    /// True when the pose was interpolated between neighbouring refined poses.
    interpolated: bool,
}

/// Refines one tracklet into one box per entry, in these steps:
///
/// 1. [`tracklet_instances`]: each matched detection in its own box frame, deskewed;
/// 2. [`reference_instance`]: the instance with the most points;
/// 3. [`align_instances`]: BEV ICP of every instance onto the reference (or the aggregate grown
///    outwards from it) and the aggregate of the aligned points;
/// 4. [`fit_tracklet_box`]: the box, its size fixed from here on;
/// 5. [`fixed_size_poses`]: each instance's pose of that box;
/// 6. [`centred_velocities`]: velocities (and outlying centres) from a robust line through the
///    neighbouring centres;
/// 7. [`orient_headings`]: headings along the motion, or one consistent direction modulo pi;
/// 8. [`merge_stationary_runs`]: one pose per stationary stretch;
/// 9. [`interpolate_coasting`]: poses of the coasting entries;
/// 10. [`refined_track`]: the score and the boxes.
///
/// Between 7 and 8, a tracklet whose heading is not resolved faces the way its shape says
/// ([`face_by_shape`]) when it says so.
///
/// `Ok(None)` when the tracklet has no matched detection or no box fits its aggregate.
fn refine_tracklet(
    t: &Tracklet,
    frames: &[FrameObjects],
    params: &RefineParams,
) -> Result<Option<RefinedTrack>, RefineError> {
    let instances = tracklet_instances(t, frames, params)?;
    let Some(reference) = reference_instance(&instances) else {
        return Ok(None);
    };
    let alignment = align_instances(&instances, reference, params);
    let Some(fitted) = fit_tracklet_box(&instances, &alignment, params) else {
        return Ok(None);
    };
    let size_lwh_m = fitted.size_lwh_m;
    let mut slots = fixed_size_poses(t, &instances, &alignment, &fitted, params);
    if let VelocitySource::Centred { half_window } = params.velocity {
        centred_velocities(&mut slots, half_window, params.trajectory_outlier_m);
    }
    let heading = orient_headings(&mut slots, params);
    let from_shape = !heading.resolved
        && params.shape_heading.enabled
        && face_by_shape(
            &mut slots,
            &instances[reference].1,
            &alignment,
            &fitted,
            params,
        );
    merge_stationary_runs(&mut slots, &instances, size_lwh_m, params);
    if params.fill_coasting {
        interpolate_coasting(&mut slots);
    }
    Ok(Some(refined_track(
        t, &slots, &alignment, size_lwh_m, heading, from_shape, params,
    )))
}

/// Step 1: the instance of every matched entry (`(entry index, instance)`, in entry order), in
/// its detection's box frame with the yaw aligned to the track's and deskewed by the track's
/// velocity ([`Instance::new`]). Errors when an entry names a frame or detection `frames` lacks.
fn tracklet_instances(
    t: &Tracklet,
    frames: &[FrameObjects],
    params: &RefineParams,
) -> Result<Vec<(usize, Instance)>, RefineError> {
    let mut instances: Vec<(usize, Instance)> = Vec::new();
    for (k, e) in t.entries.iter().enumerate() {
        let Some(index) = e.detection else { continue };
        let frame = frame_at(frames, t.id, e.stamp_ns)?;
        let object = frame
            .objects
            .get(index)
            .ok_or(RefineError::UnknownDetection {
                track_id: t.id,
                stamp_ns: e.stamp_ns,
                index,
            })?;
        instances.push((
            k,
            Instance::new(
                object,
                e.bbox.yaw_rad,
                [e.velocity_mps[0], e.velocity_mps[1]],
                params,
            ),
        ));
    }
    Ok(instances)
}

/// Step 2: the index (into `instances`) of the instance with the most points, the earliest on a
/// tie: the best-sampled view is the alignment target and the aggregate's frame. `None` when
/// there is no instance.
fn reference_instance(instances: &[(usize, Instance)]) -> Option<usize> {
    instances
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.1.num_points.cmp(&b.1.1.num_points).then(b.0.cmp(&a.0)))
        .map(|(i, _)| i)
}

/// The outcome of [`align_instances`], per instance in the order of `instances`.
#[derive(Debug, Clone)]
struct Alignment {
    /// `ref_from_object` of each instance: its object frame into the reference's (identity where
    /// not aligned).
    ref_from_object: Vec<Pose2>,
    /// Whether the instance is in the aggregate (the reference always; the others when their ICP
    /// converged).
    aligned: Vec<bool>,
    /// The aligned instances' points in the reference's object frame, capped to
    /// `max_aggregate_points` by voxels of `voxel_m`.
    aggregate: Vec<[f32; 3]>,
}

impl Alignment {
    /// Records instance `i` as aligned by `ref_from_object` and adds its points to the aggregate.
    fn accept(&mut self, i: usize, inst: &Instance, ref_from_object: Pose2) {
        self.ref_from_object[i] = ref_from_object;
        self.aligned[i] = true;
        let ro = ref_from_object.mapper();
        self.aggregate.extend(inst.local.iter().map(|p| {
            let q = ro([f64::from(p[0]), f64::from(p[1])]);
            [q[0] as f32, q[1] as f32, p[2]]
        }));
    }

    /// The aligned instances' points, each instance in the reference's object frame.
    fn aligned_points(&self, instances: &[(usize, Instance)]) -> Vec<Vec<[f32; 3]>> {
        instances
            .iter()
            .zip(&self.ref_from_object)
            .zip(&self.aligned)
            .filter(|(_, a)| **a)
            .map(|(((_, inst), ro), _)| {
                inst.local
                    .iter()
                    .map(|p| {
                        let q = ro.apply([f64::from(p[0]), f64::from(p[1])]);
                        [q[0] as f32, q[1] as f32, p[2]]
                    })
                    .collect()
            })
            .collect()
    }
}

/// Step 3: BEV ICP of every instance onto the reference's points ([`AlignTarget::Reference`]) or
/// onto the aggregate grown outwards from it ([`AlignTarget::GrowingAggregate`]), and the
/// aggregate of the reference and every converged instance. Instances longer than
/// `max_instance_length_ratio` times the reference are left out (merged with something).
fn align_instances(
    instances: &[(usize, Instance)],
    reference: usize,
    params: &RefineParams,
) -> Alignment {
    let max_length_m = instances[reference].1.length_m * params.max_instance_length_ratio;
    let mut alignment = Alignment {
        ref_from_object: vec![Pose2::IDENTITY; instances.len()],
        aligned: vec![false; instances.len()],
        aggregate: instances[reference].1.local.clone(),
    };
    alignment.aligned[reference] = true;
    match params.align {
        AlignTarget::Reference => {
            align_to_reference(instances, reference, max_length_m, params, &mut alignment);
        }
        AlignTarget::GrowingAggregate => {
            align_to_growing_aggregate(instances, reference, max_length_m, params, &mut alignment);
        }
    }
    alignment.aggregate = cap_points(
        &alignment.aggregate,
        params.voxel_m,
        params.max_aggregate_points,
    );
    alignment
}

/// [`AlignTarget::Reference`]: each instance (not longer than `max_length_m`) from the identity
/// onto the reference's points.
fn align_to_reference(
    instances: &[(usize, Instance)],
    reference: usize,
    max_length_m: f64,
    params: &RefineParams,
    alignment: &mut Alignment,
) {
    let target = bev_target(&instances[reference].1.local, &params.icp);
    for (i, (_, inst)) in instances.iter().enumerate() {
        if i == reference || inst.length_m > max_length_m {
            continue;
        }
        let r = icp_bev_with_heights(
            &target,
            &inst.local_bev(),
            &heights_of(&inst.local, &params.icp),
            Pose2::IDENTITY,
            &params.icp,
        );
        if r.converged {
            alignment.accept(i, inst, r.target_from_source);
        }
    }
}

/// `(instance, its neighbour towards the reference)` outward from `reference` in time,
/// alternating sides (earlier first), over `n` instances.
fn growth_order(reference: usize, n: usize) -> Vec<(usize, usize)> {
    let mut order = Vec::with_capacity(n);
    for d in 1..n {
        if reference >= d {
            order.push((reference - d, reference - d + 1));
        }
        if reference + d < n {
            order.push((reference + d, reference + d - 1));
        }
    }
    order
}

/// [`AlignTarget::GrowingAggregate`]: outward from the reference in time ([`growth_order`]), each
/// instance (not longer than `max_length_m`) aligned to everything aligned so far, starting from
/// the transform of its neighbour towards the reference (consecutive boxes share their bias).
/// The ICP target follows the aggregate after each of the first `GROWING_TARGET_EVERY` added
/// instances and then every `GROWING_TARGET_EVERY` (bounds the cost of rebuilding it).
fn align_to_growing_aggregate(
    instances: &[(usize, Instance)],
    reference: usize,
    max_length_m: f64,
    params: &RefineParams,
    alignment: &mut Alignment,
) {
    let n = instances.len();
    let mut target = bev_target(&alignment.aggregate, &params.icp);
    let mut last_init = vec![Pose2::IDENTITY; n];
    let mut added = 0_usize;
    for (i, towards) in growth_order(reference, n) {
        let init = if alignment.aligned[towards] {
            alignment.ref_from_object[towards]
        } else {
            last_init[towards]
        };
        last_init[i] = init;
        let inst = &instances[i].1;
        if inst.length_m > max_length_m {
            continue;
        }
        let r = icp_bev_with_heights(
            &target,
            &inst.local_bev(),
            &heights_of(&inst.local, &params.icp),
            init,
            &params.icp,
        );
        if r.converged {
            alignment.accept(i, inst, r.target_from_source);
            added += 1;
            if added.is_multiple_of(GROWING_TARGET_EVERY) || added < GROWING_TARGET_EVERY {
                if alignment.aggregate.len() > 2 * params.max_aggregate_points {
                    alignment.aggregate = cap_points(
                        &alignment.aggregate,
                        params.voxel_m,
                        params.max_aggregate_points,
                    );
                }
                target = bev_target(&alignment.aggregate, &params.icp);
            }
        }
    }
}

/// Step 4: the box of the aligned tracklet in the reference's object frame, bounded by the own
/// extents of the instances the aggregate holds ([`InstanceBounds`]): from the aggregate and the
/// aligned instances' extremes with `instance_face_quantile` ([`fit_to_instances`]), else from
/// the aggregate alone ([`fit_aggregate`]). `None` when no box fits.
fn fit_tracklet_box(
    instances: &[(usize, Instance)],
    alignment: &Alignment,
    params: &RefineParams,
) -> Option<AggregateBox> {
    let own: Vec<OwnExtents> = instances
        .iter()
        .zip(&alignment.aligned)
        .filter(|(_, a)| **a)
        .filter_map(|((_, inst), _)| inst.own_extents(params))
        .collect();
    let bounds = Some(InstanceBounds::of(&own, params));
    let faces = FaceParams::of(params);
    match params.instance_face_quantile {
        Some(q) => {
            let in_ref = alignment.aligned_points(instances);
            fit_to_instances(&alignment.aggregate, &in_ref, &faces, q, bounds)
        }
        None => fit_aggregate(&alignment.aggregate, &faces, 0, bounds),
    }
}

/// Step 5: one slot per tracklet entry; each matched one gets its instance's pose of the
/// fixed-size box `fitted` ([`instance_box_pose`], re-solved on its points with `resolve_pose`),
/// its yaw aligned to the track's, and the box centre half the box's height above the
/// instance's ground. Coasting entries keep the track's centre height and velocity, no pose.
fn fixed_size_poses(
    t: &Tracklet,
    instances: &[(usize, Instance)],
    alignment: &Alignment,
    fitted: &AggregateBox,
    params: &RefineParams,
) -> Vec<Slot> {
    let mut slots: Vec<Slot> = t
        .entries
        .iter()
        .map(|e| Slot {
            stamp_ns: e.stamp_ns,
            pose: None,
            z_m: e.bbox.center_m[2],
            velocity_mps: [e.velocity_mps[0], e.velocity_mps[1]],
            num_points: 0,
            interpolated: false,
        })
        .collect();
    for (i, (k, inst)) in instances.iter().enumerate() {
        let mut pose = instance_box_pose(
            inst,
            alignment.ref_from_object[i],
            fitted,
            params.resolve_pose,
            &params.pose,
        );
        pose.yaw_rad = align_yaw(pose.yaw_rad, t.entries[*k].bbox.yaw_rad);
        slots[*k].pose = Some(pose);
        slots[*k].z_m = inst.ground_z_m + 0.5 * fitted.size_lwh_m[2];
        slots[*k].num_points = inst.num_points;
    }
    slots
}

/// Step 6 ([`VelocitySource::Centred`]): each slot's velocity is the slope of the Theil-Sen line
/// ([`theil_sen_xy`]) through the refined centres within `half_window` entries of it, at its
/// stamp. With `trajectory_outlier_m`, a centre farther than that from its line (ICP slid a
/// partly seen instance along the object), with at least `half_window + 2` centres supporting
/// the line, moves onto it. Slots without two distinct neighbouring times keep their velocity.
fn centred_velocities(slots: &mut [Slot], half_window: usize, trajectory_outlier_m: Option<f64>) {
    let matched: Vec<(usize, Pose2, f64)> = slots
        .iter()
        .enumerate()
        .filter_map(|(k, s)| s.pose.map(|p| (k, p, s.stamp_ns as f64 / NS_PER_S)))
        .collect();
    let lines: Vec<Option<LocalLine>> = slots
        .iter()
        .enumerate()
        .map(|(k, slot)| {
            let near: Vec<&(usize, Pose2, f64)> = matched
                .iter()
                .filter(|m| m.0.abs_diff(k) <= half_window)
                .collect();
            let ts: Vec<f64> = near.iter().map(|m| m.2).collect();
            let xy: Vec<[f64; 2]> = near.iter().map(|m| [m.1.x_m, m.1.y_m]).collect();
            let (velocity_mps, centre_m) = theil_sen_xy(&ts, &xy, slot.stamp_ns as f64 / NS_PER_S)?;
            Some(LocalLine {
                velocity_mps,
                centre_m,
                support: near.len(),
            })
        })
        .collect();
    for (slot, line) in slots.iter_mut().zip(lines) {
        let Some(LocalLine {
            velocity_mps,
            centre_m: centre,
            support,
        }) = line
        else {
            continue;
        };
        slot.velocity_mps = velocity_mps;
        if let (Some(max_m), Some(pose)) = (trajectory_outlier_m, slot.pose.as_mut())
            && support >= half_window + 2
            && (pose.x_m - centre[0]).hypot(pose.y_m - centre[1]) > max_m
        {
            pose.x_m = centre[0];
            pose.y_m = centre[1];
        }
    }
}

/// What [`orient_headings`] learnt of the tracklet's motion.
#[derive(Debug, Clone, Copy)]
struct Heading {
    /// The heading follows sustained motion somewhere (otherwise it is known modulo pi only).
    resolved: bool,
    /// The object moves at `stationary_speed_mps` or faster for `heading_min_moving_frames`
    /// consecutive frames somewhere (a stopped, not a parked, vehicle when it stands).
    has_moved: bool,
}

/// Step 7: each pose's yaw is turned by pi where needed to point along the velocity of the
/// nearest frame in sustained motion (`heading_min_speed_mps` for `heading_min_moving_frames`
/// consecutive frames: a parked car whose re-solved poses jump while something passes in front
/// of it gets a few fast frames, which must not turn it around). Without sustained motion the
/// heading is known modulo pi only, and each frame follows the mean direction of the last
/// `HEADING_MEMORY` frames before it, so the direction is the same all along the tracklet (a yaw
/// near +-pi/2 wrapped into (-pi/2, pi/2] would flip between frames) and one frame whose fit is
/// off by a right angle does not turn the rest. Yaws come out in (-pi, pi].
fn orient_headings(slots: &mut [Slot], params: &RefineParams) -> Heading {
    let sustained = sustained_runs(
        slots,
        params.heading_min_speed_mps,
        params.heading_min_moving_frames,
    );
    let has_moved = sustained_runs(
        slots,
        params.stationary_speed_mps,
        params.heading_min_moving_frames,
    )
    .contains(&true);
    let moving: Vec<(usize, f64)> = slots
        .iter()
        .enumerate()
        .filter(|(k, _)| sustained[*k])
        .map(|(k, s)| (k, s.velocity_mps[1].atan2(s.velocity_mps[0])))
        .collect();
    let resolved = !moving.is_empty();
    let mut recent: VecDeque<f64> = VecDeque::with_capacity(HEADING_MEMORY);
    for (k, slot) in slots.iter_mut().enumerate() {
        let Some(pose) = slot.pose.as_mut() else {
            continue;
        };
        let (rs, rc) = recent
            .iter()
            .fold((0.0, 0.0), |(s, c), y| (s + y.sin(), c + y.cos()));
        let reference_yaw = moving
            .iter()
            .min_by_key(|m| m.0.abs_diff(k))
            .map(|m| m.1)
            .or((rs != 0.0 || rc != 0.0).then(|| rs.atan2(rc)))
            .unwrap_or(pose.yaw_rad);
        pose.yaw_rad = wrap_pi(align_yaw(pose.yaw_rad, reference_yaw));
        if recent.len() == HEADING_MEMORY {
            recent.pop_front();
        }
        recent.push_back(pose.yaw_rad);
    }
    Heading {
        resolved,
        has_moved,
    }
}

/// Step 7b, for a tracklet whose heading is not resolved from motion: when the aggregate's shape
/// in the fitted box says which end is the front ([`cabin_offset`] at least `min_margin_m` either
/// way), every posed slot is turned to face it (by pi where needed) and `true` is returned; else
/// nothing changes. The aggregate in the fitted box, not each view in its own pose: a partly seen
/// view's re-solved pose can slide along the body and put the box's ends off the body's.
fn face_by_shape(
    slots: &mut [Slot],
    reference: &Instance,
    alignment: &Alignment,
    fitted: &AggregateBox,
    params: &RefineParams,
) -> bool {
    // The aggregate is in the reference instance's object frame; the box's frame from there.
    let box_from_object = fitted.from_box.inverse();
    let in_box = alignment.aggregate.iter().map(|p| {
        let q = box_from_object.apply([f64::from(p[0]), f64::from(p[1])]);
        [q[0], q[1], f64::from(p[2])]
    });
    let Some(offset) = cabin_offset(in_box, fitted.size_lwh_m, &params.shape_heading) else {
        return false;
    };
    if offset.abs() < params.shape_heading.min_margin_m {
        return false;
    }
    let box_x = reference.site_from_object.compose(&fitted.from_box).yaw_rad;
    let facing = if offset > 0.0 {
        box_x
    } else {
        box_x + std::f64::consts::PI
    };
    for pose in slots.iter_mut().filter_map(|s| s.pose.as_mut()) {
        pose.yaw_rad = align_yaw(pose.yaw_rad, facing);
    }
    true
}

/// The maximal runs of consecutive slots slower than `stationary_speed_mps`, in order.
fn stationary_runs(slots: &[Slot], stationary_speed_mps: f64) -> Vec<Range<usize>> {
    let stationary: Vec<bool> = slots
        .iter()
        .map(|s| s.velocity_mps[0].hypot(s.velocity_mps[1]) < stationary_speed_mps)
        .collect();
    let mut runs = Vec::new();
    let mut k = 0;
    while k < slots.len() {
        if !stationary[k] {
            k += 1;
            continue;
        }
        let start = k;
        while k < slots.len() && stationary[k] {
            k += 1;
        }
        runs.push(start..k);
    }
    runs
}

/// Step 8: every stationary run ([`stationary_runs`]) of at least `min_stationary_frames` slots
/// gets one pose for all its matched slots ([`stationary_pose`]), their mean centre height and
/// zero velocity: a standing vehicle does not move, so the per-frame jitter of its poses is noise.
fn merge_stationary_runs(
    slots: &mut [Slot],
    instances: &[(usize, Instance)],
    size_lwh_m: [f64; 3],
    params: &RefineParams,
) {
    for run in stationary_runs(slots, params.stationary_speed_mps) {
        if run.len() < params.min_stationary_frames {
            continue;
        }
        let members: Vec<(usize, &Instance)> = instances
            .iter()
            .filter(|(e, _)| run.contains(e))
            .map(|(e, inst)| (*e, inst))
            .collect();
        let Some((pose, z_m)) = stationary_pose(slots, &members, size_lwh_m, params) else {
            continue;
        };
        for e in run {
            if slots[e].pose.is_some() {
                slots[e].pose = Some(pose);
                slots[e].z_m = z_m;
                slots[e].velocity_mps = [0.0, 0.0];
            }
        }
    }
}

/// The one pose (yaw in (-pi, pi]) and centre height (metres) of a stationary run's `members`
/// (`(entry index, instance)`): the mean centre, the mean direction modulo pi aligned to the first
/// member's yaw, and the mean height. With `resolve_pose` the pose is re-solved on all the
/// members' points together (not only those at the side heights as per instance: a pooled fit
/// on the side heights alone can slide along a stopped vehicle), kept when at least 30 % of the
/// points are inliers and it stays within half the box's length. `None` when the first member
/// has no pose.
fn stationary_pose(
    slots: &[Slot],
    members: &[(usize, &Instance)],
    size_lwh_m: [f64; 3],
    params: &RefineParams,
) -> Option<(Pose2, f64)> {
    let first = members.first().and_then(|(e, _)| slots[*e].pose)?;
    let n = members.len() as f64;
    let (mut cx, mut cy, mut cz, mut sy, mut cyaw) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (e, _) in members {
        if let Some(p) = slots[*e].pose {
            cx += p.x_m / n;
            cy += p.y_m / n;
            // Mean direction modulo pi (doubled angles), aligned back to the first's.
            sy += (2.0 * p.yaw_rad).sin();
            cyaw += (2.0 * p.yaw_rad).cos();
        }
        cz += slots[*e].z_m / n;
    }
    let mean_yaw = align_yaw(0.5 * sy.atan2(cyaw), first.yaw_rad);
    let mut pose = Pose2::new(cx, cy, mean_yaw);
    if params.resolve_pose {
        let pts: Vec<[f64; 2]> = members
            .iter()
            .flat_map(|(_, inst)| inst.bev_site.iter().copied())
            .collect();
        let pts = stride_subsample(&pts, params.pose.max_points * 2);
        let fit = fit_fixed_size_pose(&pts, size_lwh_m[0], size_lwh_m[1], pose, &params.pose);
        if fit.inlier_fraction >= 0.3
            && (fit.pose.x_m - cx).hypot(fit.pose.y_m - cy) < 0.5 * size_lwh_m[0]
        {
            pose = fit.pose;
            pose.yaw_rad = align_yaw(pose.yaw_rad, mean_yaw);
        }
    }
    pose.yaw_rad = wrap_pi(pose.yaw_rad);
    Some((pose, cz))
}

/// Step 9 (`fill_coasting`): the slots between two posed slots get poses, centre heights and
/// velocities interpolated linearly in time between them (the yaw along the shorter turn), and
/// are marked interpolated; at the midpoint when the two share a stamp.
fn interpolate_coasting(slots: &mut [Slot]) {
    let matched: Vec<usize> = (0..slots.len())
        .filter(|&k| slots[k].pose.is_some())
        .collect();
    for pair in matched.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        let (Some(pa), Some(pb)) = (slots[a].pose, slots[b].pose) else {
            continue;
        };
        let (sa, sb) = (slots[a], slots[b]);
        let span = (sb.stamp_ns - sa.stamp_ns) as f64;
        for slot in slots.iter_mut().take(b).skip(a + 1) {
            let w = if span > 0.0 {
                (slot.stamp_ns - sa.stamp_ns) as f64 / span
            } else {
                0.5
            };
            let dyaw = wrap_pi(pb.yaw_rad - pa.yaw_rad);
            let yaw = wrap_pi(pa.yaw_rad + w * dyaw);
            slot.pose = Some(Pose2::new(
                pa.x_m + w * (pb.x_m - pa.x_m),
                pa.y_m + w * (pb.y_m - pa.y_m),
                yaw,
            ));
            slot.z_m = sa.z_m + w * (sb.z_m - sa.z_m);
            slot.velocity_mps = [
                sa.velocity_mps[0] + w * (sb.velocity_mps[0] - sa.velocity_mps[0]),
                sa.velocity_mps[1] + w * (sb.velocity_mps[1] - sa.velocity_mps[1]),
            ];
            slot.interpolated = true;
        }
    }
}

/// Step 10: the refined track. Its score ([`tracklet_score`]) weighs the tracklet's score and
/// hits by the share of instances the aggregate holds; interpolated boxes get it times
/// `interpolated_score_factor`. One box (of size `size_lwh_m`, metres) per posed slot.
fn refined_track(
    t: &Tracklet,
    slots: &[Slot],
    alignment: &Alignment,
    size_lwh_m: [f64; 3],
    heading: Heading,
    heading_from_shape: bool,
    params: &RefineParams,
) -> RefinedTrack {
    let instances = alignment.aligned.len();
    let n_aligned = alignment.aligned.iter().filter(|a| **a).count();
    let heading_source = if heading.resolved {
        HeadingSource::Motion
    } else if heading_from_shape {
        HeadingSource::Shape
    } else {
        HeadingSource::Unresolved
    };
    let score = tracklet_score(
        t.score,
        t.hits,
        n_aligned as f64 / instances as f64,
        params.score_length_scale,
    );
    let boxes = slots
        .iter()
        .filter_map(|s| {
            let p = s.pose?;
            Some(RefinedBox {
                stamp_ns: s.stamp_ns,
                track_id: t.id,
                centre_m: [p.x_m, p.y_m, s.z_m],
                length_m: size_lwh_m[0],
                width_m: size_lwh_m[1],
                height_m: size_lwh_m[2],
                yaw_rad: p.yaw_rad,
                velocity_mps: s.velocity_mps,
                score: if s.interpolated {
                    score * params.interpolated_score_factor
                } else {
                    score
                },
                num_points: s.num_points,
                interpolated: s.interpolated,
                motion: MotionState::classify(
                    s.velocity_mps[0].hypot(s.velocity_mps[1]),
                    heading.has_moved,
                    params.stationary_speed_mps,
                ),
                heading_source,
            })
        })
        .collect();
    RefinedTrack {
        track_id: t.id,
        heading_resolved: heading.resolved,
        heading_from_shape,
        size_lwh_m,
        score,
        aggregate_points: alignment.aggregate.len(),
        aligned_instances: n_aligned,
        instances,
        boxes,
    }
}
