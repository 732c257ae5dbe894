//! The instances of a tracklet and what both refiners (offline and online) do with them: each
//! matched detection in its own box frame, deskewed to its stamp ([`Instance`]); its own extents
//! and the bounds they put on a refined box's width and height ([`OwnExtents`],
//! [`InstanceBounds`]); the pose of the fixed-size box of one instance ([`instance_box_pose`]);
//! and the BEV / height inputs of the ICP that aligns instances.

use std::borrow::Cow;

use crate::discovery::DiscoveredObject;
use crate::geom::angle::{align_yaw, wrap_half_pi};
use crate::stats::quantile_nearest_rank;

use super::aggregate_box::AggregateBox;
use super::geom::{Pose2, cap_points};
use super::icp::{BevTarget, IcpParams};
use super::pose::fit_fixed_size_pose;
use super::{PoseParams, RefineParams};

/// Instances with fewer points do not place faces ([`fit_to_instances`](super::aggregate_box::fit_to_instances)), nor fewer points at
/// the side heights their poses ([`Instance::side_points`]).
pub(super) const MIN_FACE_POINTS: usize = 10;

/// One matched instance of a track, in its own box frame.
#[derive(Debug, Clone)]
pub(super) struct Instance {
    /// `site_from_object`: the detection's box centre and yaw (aligned to the track's yaw).
    pub site_from_object: Pose2,
    /// Ground height under the instance (its box's bottom), metres.
    pub ground_z_m: f64,
    /// Points in the object frame: `x, y` in the box frame, `z` above the ground; downsampled.
    pub local: Vec<[f32; 3]>,
    /// BEV points in the site frame (for the fixed-size pose).
    pub bev_site: Vec<[f64; 2]>,
    /// Points of the detection.
    pub num_points: u32,
    /// The detection's score.
    pub score: f64,
    /// The detection's box length, metres.
    pub length_m: f64,
}

impl Instance {
    /// The instance of `object`, its yaw taken modulo pi closest to `track_yaw_rad`.
    ///
    /// Deskew: each point was captured `point_time_s` after the frame's stamp (the sweep runs for
    /// 100 ms and several sensors' sweeps are offset); with the track's velocity `velocity_mps`
    /// every point is moved back to where that surface was at the stamp, and the box centre by the
    /// points' mean shift, so the instance, its aggregate and its pose all refer to the stamp.
    pub fn new(
        object: &DiscoveredObject,
        track_yaw_rad: f64,
        velocity_mps: [f64; 2],
        params: &RefineParams,
    ) -> Self {
        let f = &object.fitted;
        let yaw = align_yaw(f.yaw, track_yaw_rad);
        let time_of = |i: usize| f64::from(object.point_time_s.get(i).copied().unwrap_or(0.0));
        let n = object.points.len().max(1) as f64;
        let mean_t_s = (0..object.points.len()).map(time_of).sum::<f64>() / n;
        let site_from_object = Pose2::new(
            f.centre[0] - velocity_mps[0] * mean_t_s,
            f.centre[1] - velocity_mps[1] * mean_t_s,
            yaw,
        );
        let ground_z_m = f.centre[2] - 0.5 * f.height_m;
        let object_from_site = site_from_object.inverse().mapper();
        let raw: Vec<[f32; 3]> = object
            .points
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let t = time_of(i);
                let q = object_from_site([
                    f64::from(p[0]) - velocity_mps[0] * t,
                    f64::from(p[1]) - velocity_mps[1] * t,
                ]);
                [
                    q[0] as f32,
                    q[1] as f32,
                    (f64::from(p[2]) - ground_z_m) as f32,
                ]
            })
            .collect();
        let local = cap_points(&raw, params.voxel_m, params.max_aggregate_points);
        let site_from_local = site_from_object.mapper();
        let bev_site = local
            .iter()
            .map(|p| site_from_local([f64::from(p[0]), f64::from(p[1])]))
            .collect();
        Self {
            site_from_object,
            ground_z_m,
            local,
            bev_site,
            num_points: object.num_points,
            score: object.score,
            length_m: f.length_m,
        }
    }

    /// The BEV points (site frame) at the heights `[from, to)` of the box's sides
    /// ([`AggregateBox::sides_z_m`]); all of them when fewer than `MIN_FACE_POINTS` lie there.
    pub fn side_points(&self, sides_z_m: Option<[f64; 2]>) -> Cow<'_, [[f64; 2]]> {
        let Some([z0, z1]) = sides_z_m else {
            return Cow::Borrowed(&self.bev_site);
        };
        let on_sides: Vec<[f64; 2]> = self
            .local
            .iter()
            .zip(&self.bev_site)
            .filter(|(p, _)| (z0..z1).contains(&f64::from(p[2])))
            .map(|(_, b)| *b)
            .collect();
        if on_sides.len() >= MIN_FACE_POINTS {
            Cow::Owned(on_sides)
        } else {
            Cow::Borrowed(&self.bev_site)
        }
    }

    /// The extents of the instance's points along and across its own box ([`own_extents`]), the
    /// faces from the points within `params.instance_side_band_m` of each extreme.
    pub fn own_extents(&self, params: &RefineParams) -> Option<OwnExtents> {
        own_extents(&self.local, params.instance_side_band_m.unwrap_or(0.0))
    }

    /// BEV of the local points.
    pub fn local_bev(&self) -> Vec<[f64; 2]> {
        self.local
            .iter()
            .map(|p| [f64::from(p[0]), f64::from(p[1])])
            .collect()
    }
}

/// The extents of `points` (an instance in its own box's frame) along x and y ([`OwnExtents`]),
/// the faces from the points within `side_band_m` of each extreme; `None` with fewer than
/// `MIN_FACE_POINTS` points.
pub(super) fn own_extents(points: &[[f32; 3]], side_band_m: f64) -> Option<OwnExtents> {
    if points.len() < MIN_FACE_POINTS {
        return None;
    }
    let axis = |k: usize| -> Option<(f64, f64)> {
        let (lo, hi) = points
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                (lo.min(f64::from(p[k])), hi.max(f64::from(p[k])))
            });
        // Sums and counts of the points within the band of each extreme.
        let (mut lo_sum, mut lo_n, mut hi_sum, mut hi_n) = (0.0, 0_u32, 0.0, 0_u32);
        for v in points.iter().map(|p| f64::from(p[k])) {
            if v <= lo + side_band_m {
                lo_sum += v;
                lo_n += 1;
            }
            if v >= hi - side_band_m {
                hi_sum += v;
                hi_n += 1;
            }
        }
        let faces = hi_sum / f64::from(hi_n) - lo_sum / f64::from(lo_n);
        (hi - lo).is_finite().then_some((hi - lo, faces))
    };
    let (x, y) = (axis(0)?, axis(1)?);
    let top_m = points
        .iter()
        .map(|p| f64::from(p[2]))
        .fold(f64::NEG_INFINITY, f64::max);
    Some(OwnExtents {
        span_m: [x.0, y.0],
        faces_m: [x.1, y.1],
        top_m,
    })
}

/// An instance's extents in its own box's frame ([`Instance::own_extents`]), free of the
/// alignment's errors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct OwnExtents {
    /// From the lowest to the highest point, along x and y, metres.
    pub span_m: [f64; 2],
    /// Between the faces, each the mean of the points within a band of the extreme, along x and
    /// y, metres (the extremes sit outside the faces by the range noise).
    pub faces_m: [f64; 2],
    /// The highest point above the ground, metres.
    pub top_m: f64,
}

/// The bounds the instances' own extents put on a box's: its width
/// ([`RefineParams::instance_width_quantile`], [`RefineParams::instance_side_band_m`];
/// [`InstanceBounds::apply`]) and, in [`fit_aggregate`](super::aggregate_box::fit_aggregate), its height
/// ([`InstanceBounds::cap_height`]; [`fit_to_instances`](super::aggregate_box::fit_to_instances) caps the height at the median aligned
/// instance's top itself).
#[derive(Debug, Clone, Copy)]
pub(super) struct InstanceBounds<'a> {
    /// The instances' own extents.
    pub extents: &'a [OwnExtents],
    /// The box is no wider than this quantile of the instances' spans across it.
    pub cap_quantile: Option<f64>,
    /// The box is no narrower than the median instance's faces across it.
    pub floor: bool,
}

impl InstanceBounds<'_> {
    /// Moves the side faces `across` (across `yaw`, in the aggregate's frame) by the same amount
    /// each until the width lies between the median instance's faces and the cap quantile of the
    /// instances' spans (the cap wins where the two cross), both measured across the box: along
    /// the instances' own y axes, or x when the box is turned by about pi/2 from the aggregate's
    /// frame. Nothing moves when the across extent is the longer (the box then turns,
    /// `aggregate_box::box_from_faces`), and the floor does not make the box wider than it is long.
    pub(super) fn apply(&self, along: (f64, f64), across: &mut (f64, f64), yaw: f64) {
        let length = along.1 - along.0;
        let (lo, hi) = *across;
        if hi - lo > length {
            return;
        }
        let axis = usize::from(wrap_half_pi(yaw).abs() < std::f64::consts::FRAC_PI_4);
        let mut width = hi - lo;
        if self.floor {
            let mut faces: Vec<f64> = self.extents.iter().map(|e| e.faces_m[axis]).collect();
            if let Some(floor) = quantile_nearest_rank(&mut faces, 0.5) {
                width = width.max(floor.min(length));
            }
        }
        if let Some(q) = self.cap_quantile {
            let mut spans: Vec<f64> = self.extents.iter().map(|e| e.span_m[axis]).collect();
            if let Some(cap) = quantile_nearest_rank(&mut spans, q) {
                width = width.min(cap);
            }
        }
        if width != hi - lo {
            let mid = 0.5 * (lo + hi);
            *across = (mid - 0.5 * width, mid + 0.5 * width);
        }
    }

    /// The bounds of `params` over `extents`.
    pub fn of<'a>(extents: &'a [OwnExtents], params: &RefineParams) -> InstanceBounds<'a> {
        InstanceBounds {
            extents,
            cap_quantile: params.instance_width_quantile,
            floor: params.instance_side_band_m.is_some(),
        }
    }

    /// `height_m`, at most the median instance's top: a few instances merged with something
    /// above (a tree crown over a parked car) must not raise the box.
    pub(super) fn cap_height(&self, height_m: f64) -> f64 {
        let mut tops: Vec<f64> = self.extents.iter().map(|e| e.top_m).collect();
        quantile_nearest_rank(&mut tops, 0.5).map_or(height_m, |top| height_m.min(top.max(0.1)))
    }
}

/// The pose of the fixed-size box of an instance: propagated `site_from_object * object_from_ref
/// * ref_from_box`, then (optionally) re-solved on the instance's points.
pub(super) fn instance_box_pose(
    inst: &Instance,
    ref_from_object: Pose2,
    aggregate: &AggregateBox,
    resolve: bool,
    pose_params: &PoseParams,
) -> Pose2 {
    let size_lwh_m = aggregate.size_lwh_m;
    let propagated = inst
        .site_from_object
        .compose(&ref_from_object.inverse())
        .compose(&aggregate.from_box);
    if !resolve {
        return propagated;
    }
    let fit = fit_fixed_size_pose(
        &inst.side_points(aggregate.sides_z_m),
        size_lwh_m[0],
        size_lwh_m[1],
        propagated,
        pose_params,
    );
    // A re-solve that wandered off (too few points near the boundary) keeps the propagated pose.
    let shift = (fit.pose.x_m - propagated.x_m).hypot(fit.pose.y_m - propagated.y_m);
    if fit.inlier_fraction < 0.3 || shift > 0.5 * size_lwh_m[0] {
        propagated
    } else {
        fit.pose
    }
}

/// Heights of 3D points for an ICP with `params` (none when it does not weigh them).
pub(super) fn heights_of(points: &[[f32; 3]], params: &IcpParams) -> Vec<f64> {
    if params.height_weight > 0.0 {
        points.iter().map(|p| f64::from(p[2])).collect()
    } else {
        Vec::new()
    }
}

/// The ICP target of 3D points: their BEV, and their heights when `params` weighs them.
pub(super) fn bev_target(points: &[[f32; 3]], params: &IcpParams) -> BevTarget {
    BevTarget::with_heights(bev_of(points), heights_of(points, params))
}

/// BEV of 3D points.
pub(super) fn bev_of(points: &[[f32; 3]]) -> Vec<[f64; 2]> {
    points
        .iter()
        .map(|p| [f64::from(p[0]), f64::from(p[1])])
        .collect()
}
