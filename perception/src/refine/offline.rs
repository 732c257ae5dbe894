//! Offline refinement of whole tracklets (non-causal; the labels).

use std::collections::VecDeque;

use crate::geom::angle::{align_yaw, wrap_pi};
use crate::track::Tracklet;

use super::aggregate_box::{FaceParams, fit_aggregate, fit_to_instances};
use super::geom::{Pose2, cap_points, stride_subsample};
use super::icp::icp_bev_with_heights;
use super::instances::{
    Instance, InstanceBounds, OwnExtents, bev_target, heights_of, instance_box_pose,
};
use super::pose::fit_fixed_size_pose;
use super::theil_sen::theil_sen_xy;
use super::traffic::TrafficField;
use super::{
    AlignTarget, FrameObjects, MotionState, RefineError, RefineParams, RefinedBox, RefinedTrack,
    VelocitySource, tracklet_score,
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

/// Refines every tracklet with at least `min_tracklet_hits` matched detections; `frames` must be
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
        if t.hits < params.min_tracklet_hits {
            continue;
        }
        if let Some(r) = refine_tracklet(t, frames, params)? {
            out.push(r);
        }
    }
    Ok(out)
}

/// Per-entry working state.
#[derive(Debug, Clone, Copy)]
struct Slot {
    stamp_ns: i64,
    pose: Option<Pose2>,
    z_m: f64,
    velocity_mps: [f64; 2],
    num_points: u32,
    interpolated: bool,
}

fn refine_tracklet(
    t: &Tracklet,
    frames: &[FrameObjects],
    params: &RefineParams,
) -> Result<Option<RefinedTrack>, RefineError> {
    // 1. Instances in their box frames.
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
    let Some(reference) = instances
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.1.num_points.cmp(&b.1.1.num_points).then(b.0.cmp(&a.0)))
        .map(|(i, _)| i)
    else {
        return Ok(None);
    };

    // 2. ICP of every instance to the reference (or to the aggregate grown outward from it), in
    // BEV, then 3. the aggregate.
    let max_length_m = instances[reference].1.length_m * params.max_instance_length_ratio;
    let mut ref_from_object = vec![Pose2::IDENTITY; instances.len()];
    let mut aligned = vec![false; instances.len()];
    aligned[reference] = true;
    let mut agg: Vec<[f32; 3]> = instances[reference].1.local.clone();
    let add = |agg: &mut Vec<[f32; 3]>, inst: &Instance, ro: Pose2| {
        let ro = ro.mapper();
        agg.extend(inst.local.iter().map(|p| {
            let q = ro([f64::from(p[0]), f64::from(p[1])]);
            [q[0] as f32, q[1] as f32, p[2]]
        }));
    };
    match params.align {
        AlignTarget::Reference => {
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
                    ref_from_object[i] = r.target_from_source;
                    aligned[i] = true;
                    add(&mut agg, inst, r.target_from_source);
                }
            }
        }
        AlignTarget::GrowingAggregate => {
            // Outward from the reference in time, alternating sides; each instance starts from
            // the transform of its aligned neighbour towards the reference (consecutive boxes
            // share their bias), and is aligned to everything aligned so far.
            let n = instances.len();
            let mut order = Vec::with_capacity(n);
            for d in 1..n {
                if reference >= d {
                    order.push((reference - d, reference - d + 1));
                }
                if reference + d < n {
                    order.push((reference + d, reference + d - 1));
                }
            }
            let mut target = bev_target(&agg, &params.icp);
            let mut last_init = vec![Pose2::IDENTITY; n];
            let mut added = 0_usize;
            for (i, towards) in order {
                let init = if aligned[towards] {
                    ref_from_object[towards]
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
                    ref_from_object[i] = r.target_from_source;
                    aligned[i] = true;
                    add(&mut agg, inst, r.target_from_source);
                    added += 1;
                    // The target follows the aggregate every few instances (bounds the cost).
                    if added.is_multiple_of(GROWING_TARGET_EVERY) || added < GROWING_TARGET_EVERY {
                        if agg.len() > 2 * params.max_aggregate_points {
                            agg = cap_points(&agg, params.voxel_m, params.max_aggregate_points);
                        }
                        target = bev_target(&agg, &params.icp);
                    }
                }
            }
        }
    }
    let agg = cap_points(&agg, params.voxel_m, params.max_aggregate_points);
    // The instances the aggregate holds (not those too long, merged with something, or whose
    // alignment failed).
    let own: Vec<OwnExtents> = instances
        .iter()
        .zip(&aligned)
        .filter(|(_, a)| **a)
        .filter_map(|((_, inst), _)| inst.own_extents(params))
        .collect();
    let bounds = Some(InstanceBounds::of(&own, params));
    let fitted = match params.instance_face_quantile {
        Some(q) => {
            let in_ref: Vec<Vec<[f32; 3]>> = instances
                .iter()
                .zip(&ref_from_object)
                .zip(&aligned)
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
                .collect();
            fit_to_instances(&agg, &in_ref, &FaceParams::of(params), q, bounds)
        }
        None => fit_aggregate(&agg, &FaceParams::of(params), 0, bounds),
    };
    let Some(fitted) = fitted else {
        return Ok(None);
    };
    let size = fitted.size_lwh_m;

    // 4. Per instance pose with the size fixed.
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
            ref_from_object[i],
            &fitted,
            params.resolve_pose,
            &params.pose,
        );
        pose.yaw_rad = align_yaw(pose.yaw_rad, t.entries[*k].bbox.yaw_rad);
        slots[*k].pose = Some(pose);
        slots[*k].z_m = inst.ground_z_m + 0.5 * size[2];
        slots[*k].num_points = inst.num_points;
    }

    // 5. Velocity from the refined centres: a robust line through each frame's neighbours. A
    // centre far off that line (ICP slid a partly seen instance along the object) moves onto it.
    if let VelocitySource::Centred { half_window } = params.velocity {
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
                let (velocity_mps, centre_m) =
                    theil_sen_xy(&ts, &xy, slot.stamp_ns as f64 / NS_PER_S)?;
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
            if let (Some(max_m), Some(pose)) = (params.trajectory_outlier_m, slot.pose.as_mut())
                && support >= half_window + 2
                && (pose.x_m - centre[0]).hypot(pose.y_m - centre[1]) > max_m
            {
                pose.x_m = centre[0];
                pose.y_m = centre[1];
            }
        }
    }

    // 6. Heading: along the motion where the object moves, carried to its slow frames.
    // Only sustained motion counts: a parked car whose re-solved poses jump while something
    // passes in front of it gets a few fast frames, which must not turn it around.
    let sustained = sustained_runs(
        &slots,
        params.heading_min_speed_mps,
        params.heading_min_moving_frames,
    );
    // Whether the object ever moves (a stopped, not a parked, vehicle when it stands).
    let has_moved = sustained_runs(
        &slots,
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
    // Unresolved (no sustained motion): the heading is only known modulo pi; each frame follows
    // the mean direction of the frames before it (the last `HEADING_MEMORY`), so the direction is
    // the same all along the tracklet (a yaw near +-pi/2 wrapped into (-pi/2, pi/2] would flip
    // between frames) and one frame whose fit is off by a right angle does not turn the rest.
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

    // 7. Stationary stretches: one pose each.
    let stationary: Vec<bool> = slots
        .iter()
        .map(|s| s.velocity_mps[0].hypot(s.velocity_mps[1]) < params.stationary_speed_mps)
        .collect();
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
        let run = start..k;
        if run.len() < params.min_stationary_frames {
            continue;
        }
        let members: Vec<(usize, &Instance)> = instances
            .iter()
            .filter(|(e, _)| run.contains(e))
            .map(|(e, inst)| (*e, inst))
            .collect();
        let Some(first) = members.first().and_then(|(e, _)| slots[*e].pose) else {
            continue;
        };
        let n = members.len() as f64;
        let (mut cx, mut cy, mut cz, mut sy, mut cyaw) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for (e, _) in &members {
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
            // All the points, not only those at the side heights as per instance: on the
            // crossing with seed 3 a stopped van's pooled fit on its side heights slid 0.38 m.
            let pts: Vec<[f64; 2]> = members
                .iter()
                .flat_map(|(_, inst)| inst.bev_site.iter().copied())
                .collect();
            let pts = stride_subsample(&pts, params.pose.max_points * 2);
            let fit = fit_fixed_size_pose(&pts, size[0], size[1], pose, &params.pose);
            if fit.inlier_fraction >= 0.3
                && (fit.pose.x_m - cx).hypot(fit.pose.y_m - cy) < 0.5 * size[0]
            {
                pose = fit.pose;
                pose.yaw_rad = align_yaw(pose.yaw_rad, mean_yaw);
            }
        }
        pose.yaw_rad = wrap_pi(pose.yaw_rad);
        for e in run {
            if slots[e].pose.is_some() {
                slots[e].pose = Some(pose);
                slots[e].z_m = cz;
                slots[e].velocity_mps = [0.0, 0.0];
            }
        }
    }

    // 8. Coasting frames: interpolated between the neighbouring refined poses.
    if params.fill_coasting {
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

    // 9. Score and boxes.
    let n_aligned = aligned.iter().filter(|a| **a).count();
    let score = tracklet_score(
        t.score,
        t.hits,
        n_aligned as f64 / instances.len() as f64,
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
                length_m: size[0],
                width_m: size[1],
                height_m: size[2],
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
                    has_moved,
                    params.stationary_speed_mps,
                ),
            })
        })
        .collect();
    Ok(Some(RefinedTrack {
        track_id: t.id,
        heading_resolved: resolved,
        size_lwh_m: size,
        score,
        aggregate_points: agg.len(),
        aligned_instances: n_aligned,
        instances: instances.len(),
        boxes,
    }))
}
