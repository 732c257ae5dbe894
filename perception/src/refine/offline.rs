//! Offline refinement of whole tracklets (non-causal; the labels).

use std::borrow::Cow;
use std::collections::VecDeque;

use crate::boxfit::{LShapeParams, fit_l_shape};
use crate::discovery::DiscoveredObject;
use crate::geom::angle::{align_yaw, wrap_half_pi, wrap_pi};
use crate::track::Tracklet;

use crate::stats::{median_midpoint, quantile_nearest_rank, upper_median_sorted};

use super::geom::{Pose2, cap_points, stride_subsample};
use super::icp::{BevTarget, IcpParams, icp_bev_with_heights};
use super::pose::fit_fixed_size_pose;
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
/// Instances with fewer points do not place faces ([`fit_to_instances`]), nor fewer points at
/// the side heights their poses ([`Instance::side_points`]).
const MIN_FACE_POINTS: usize = 10;
/// Slices of an aggregate with fewer points do not place faces ([`aggregate_faces`]).
const MIN_SLICE_POINTS: usize = 20;
/// Each face of a sliced aggregate is the mean of the slices' faces within this of the
/// outermost, metres ([`aggregate_faces`]; a car's cabin sides sit 5 cm inside its body's).
const SLICE_FACE_TOLERANCE_M: f64 = 0.02;
/// Slices whose two sides lie within this of the box's place the fixed-size poses, metres
/// ([`AggregateBox::sides_z_m`]).
const ENVELOPE_TOLERANCE_M: f64 = 0.04;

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

/// The two faces along one axis: the `q` and `1 - q` quantiles of the projections, each moved to
/// the median of the projections within `band_m` inside it (a face's points scatter around it by
/// the range noise, so the extreme quantiles sit outside it); `band_m <= 0`: the quantiles.
fn face_positions(values: &mut [f64], q: f64, band_m: f64) -> Option<(f64, f64)> {
    let lo = quantile_nearest_rank(values, q)?;
    let hi = quantile_nearest_rank(values, 1.0 - q)?;
    if band_m <= 0.0 {
        return Some((lo, hi));
    }
    // `values` is sorted by `quantile_nearest_rank`; comparisons leave a NaN out of both bands.
    let lo_band: Vec<f64> = values
        .iter()
        .copied()
        .filter(|v| *v <= lo + band_m)
        .collect();
    let hi_band: Vec<f64> = values
        .iter()
        .copied()
        .filter(|v| *v >= hi - band_m)
        .collect();
    Some((
        upper_median_sorted(&lo_band)?,
        upper_median_sorted(&hi_band)?,
    ))
}

/// How the faces of a box are placed on its points ([`RefineParams`]' `height_quantile`,
/// `extent_quantile`, `edge_band_m` and `face_slice_m`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct FaceParams {
    pub height_quantile: f64,
    pub extent_quantile: f64,
    pub edge_band_m: f64,
    pub slice_m: f64,
}

impl FaceParams {
    pub fn of(p: &RefineParams) -> Self {
        Self {
            height_quantile: p.height_quantile,
            extent_quantile: p.extent_quantile,
            edge_band_m: p.edge_band_m,
            slice_m: p.face_slice_m,
        }
    }

    /// The top face: the `height_quantile` quantile of the heights, moved to the median of the
    /// heights from `edge_band_m` below it up (the roof's points scatter around it like a
    /// side's).
    fn top(&self, points: &[[f32; 3]]) -> Option<f64> {
        let mut z: Vec<f64> = points.iter().map(|p| f64::from(p[2])).collect();
        let (_, top) = face_positions(&mut z, 1.0 - self.height_quantile, self.edge_band_m)?;
        Some(top.max(0.1))
    }
}

/// The box fitted to an aggregate, in the aggregate's (object) frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct AggregateBox {
    /// `object_from_box`.
    pub from_box: Pose2,
    /// `[l, w, h]`, metres.
    pub size_lwh_m: [f64; 3],
    /// Heights above the ground `[from, to)` of the slices whose sides lie on the box's sides
    /// (within `ENVELOPE_TOLERANCE_M`): the fixed-size pose fits an instance's points at these
    /// heights only, so a cabin inside the body does not pull the box's sides in. `None`: all.
    pub sides_z_m: Option<[f64; 2]>,
}

/// The box fitted to an aggregate (object frame). The heading
/// comes from the L-shape search, on every k-th point when there are more than `heading_points`
/// (0: all); the faces along and across it come from [`aggregate_faces`] (with `extent_quantile`
/// 0 and all points searched: the L-shape's own min-max box), so a few stray points of a
/// misaligned instance do not inflate the box; the top from [`FaceParams::top`]. With the
/// instances' `bounds` the height is at most the median instance's top
/// ([`InstanceBounds::cap_height`]) and the width lies within the bounds of their own widths
/// ([`InstanceBounds::apply`]; not with an `extent_quantile` of 0 and every point searched,
/// which keep the L-shape's own box).
pub(super) fn fit_aggregate(
    points: &[[f32; 3]],
    faces: &FaceParams,
    heading_points: usize,
    bounds: Option<InstanceBounds<'_>>,
) -> Option<AggregateBox> {
    let idx: Vec<u32> = (0..points.len() as u32).collect();
    let search = stride_subsample(&idx, heading_points);
    let b = fit_l_shape(points, &search, Some(0.0), &LShapeParams::default()).ok()?;
    let height = faces.top(points)?;
    let height = bounds.map_or(height, |b| b.cap_height(height));
    if faces.extent_quantile <= 0.0 && search.len() == points.len() {
        return Some(AggregateBox {
            from_box: Pose2::new(b.centre[0], b.centre[1], b.yaw),
            size_lwh_m: [b.length_m, b.width_m, height],
            sides_z_m: None,
        });
    }
    let mut f = aggregate_faces(points, b.yaw, faces)?;
    if let Some(bounds) = bounds {
        bounds.apply(f.along, &mut f.across, b.yaw);
    }
    Some(aggregate_box(b.yaw, f.along, f, height))
}

/// The faces of an aggregate ([`aggregate_faces`]).
struct Faces {
    /// `(lo, hi)` along the heading.
    along: (f64, f64),
    /// `(lo, hi)` across it.
    across: (f64, f64),
    /// See [`AggregateBox::sides_z_m`].
    sides_z_m: Option<[f64; 2]>,
}

/// The faces of `points` along and across the heading `yaw` ([`face_positions`] on each axis).
///
/// With `slice_m > 0` the points are cut into horizontal slices that thick, each slice with at
/// least `MIN_SLICE_POINTS` points places its own faces, and each face is the outermost slices'
/// (their mean within `SLICE_FACE_TOLERANCE_M` of the outermost): a vehicle's box is the
/// envelope of its body, and its cabin is narrower and shorter than the body below it, so the
/// band of one face over all heights mixes two surfaces and sits inside the body's. No slice
/// with enough points: all the points together. With an `extent_quantile` of 0, the min and max
/// of all the points.
fn aggregate_faces(points: &[[f32; 3]], yaw: f64, faces: &FaceParams) -> Option<Faces> {
    let (q, band_m, slice_m) = if faces.extent_quantile <= 0.0 {
        (0.0, 0.0, 0.0)
    } else {
        (faces.extent_quantile, faces.edge_band_m, faces.slice_m)
    };
    let (s, c) = yaw.sin_cos();
    // (slice, along, across) per point, grouped by slice.
    let mut projected: Vec<(i64, f64, f64)> = points
        .iter()
        .map(|p| {
            let (x, y) = (f64::from(p[0]), f64::from(p[1]));
            let slice = if slice_m > 0.0 {
                (f64::from(p[2]) / slice_m).floor() as i64
            } else {
                0
            };
            (slice, c * x + s * y, -s * x + c * y)
        })
        .collect();
    projected.sort_unstable_by_key(|p| p.0);
    let faces_of = |group: &[(i64, f64, f64)]| -> Option<[(f64, f64); 2]> {
        let mut along: Vec<f64> = group.iter().map(|p| p.1).collect();
        let mut across: Vec<f64> = group.iter().map(|p| p.2).collect();
        Some([
            face_positions(&mut along, q, band_m)?,
            face_positions(&mut across, q, band_m)?,
        ])
    };
    // (slice, its faces).
    let slices: Vec<(i64, [(f64, f64); 2])> = if slice_m > 0.0 {
        projected
            .chunk_by(|a, b| a.0 == b.0)
            .filter(|group| group.len() >= MIN_SLICE_POINTS)
            .filter_map(|group| Some((group[0].0, faces_of(group)?)))
            .collect()
    } else {
        Vec::new()
    };
    if slices.is_empty() {
        let [along, across] = faces_of(&projected)?;
        return Some(Faces {
            along,
            across,
            sides_z_m: None,
        });
    }
    let outermost = |k: usize| {
        let lo = slices
            .iter()
            .map(|f| f.1[k].0)
            .fold(f64::INFINITY, f64::min);
        let hi = slices
            .iter()
            .map(|f| f.1[k].1)
            .fold(f64::NEG_INFINITY, f64::max);
        (lo, hi)
    };
    // Per face: the mean of the slices' faces within `SLICE_FACE_TOLERANCE_M` of the outermost
    // (the body's slices agree; the maximum alone would be biased outwards by their noise).
    let mean = |v: &mut dyn Iterator<Item = f64>| {
        let (sum, n) = v.fold((0.0, 0_usize), |(s, n), x| (s + x, n + 1));
        sum / n.max(1) as f64
    };
    let [along, across] = [0, 1].map(|k| {
        let (lo, hi) = outermost(k);
        (
            mean(
                &mut slices
                    .iter()
                    .map(|f| f.1[k].0)
                    .filter(|v| *v <= lo + SLICE_FACE_TOLERANCE_M),
            ),
            mean(
                &mut slices
                    .iter()
                    .map(|f| f.1[k].1)
                    .filter(|v| *v >= hi - SLICE_FACE_TOLERANCE_M),
            ),
        )
    });
    // The slices whose both sides lie within `ENVELOPE_TOLERANCE_M` of the outermost.
    let (lo, hi) = outermost(1);
    let on_sides = slices
        .iter()
        .filter(|f| f.1[1].0 <= lo + ENVELOPE_TOLERANCE_M && f.1[1].1 >= hi - ENVELOPE_TOLERANCE_M)
        .map(|f| f.0);
    let sides_z_m = on_sides
        .clone()
        .min()
        .zip(on_sides.max())
        .map(|(a, b)| [a as f64 * slice_m, b.saturating_add(1) as f64 * slice_m]);
    Some(Faces {
        along,
        across,
        sides_z_m,
    })
}

/// The [`AggregateBox`] between the faces `along` (`faces.along`, or moved) and `faces.across`.
/// The side heights are those of the faces across the heading, so none when the across extent
/// is the longer and the box turns by pi/2 ([`box_from_faces`]).
fn aggregate_box(yaw: f64, along: (f64, f64), faces: Faces, height_m: f64) -> AggregateBox {
    let turned = faces.across.1 - faces.across.0 > along.1 - along.0;
    let (from_box, size_lwh_m) = box_from_faces(yaw, along, faces.across, height_m);
    AggregateBox {
        from_box,
        size_lwh_m,
        sides_z_m: faces.sides_z_m.filter(|_| !turned),
    }
}

/// The box between the faces `(lo, hi)` along and across the heading `yaw`, its length the longer
/// extent (the heading turns by pi/2 when the across extent is longer).
fn box_from_faces(
    yaw: f64,
    (lo1, hi1): (f64, f64),
    (lo2, hi2): (f64, f64),
    height_m: f64,
) -> (Pose2, [f64; 3]) {
    let (s, c) = yaw.sin_cos();
    let (m1, m2) = (0.5 * (lo1 + hi1), 0.5 * (lo2 + hi2));
    let centre = [c * m1 - s * m2, s * m1 + c * m2];
    let (e1, e2) = (hi1 - lo1, hi2 - lo2);
    let (length, width, yaw) = if e1 >= e2 {
        (e1, e2, yaw)
    } else {
        (e2, e1, wrap_half_pi(yaw + std::f64::consts::FRAC_PI_2))
    };
    (
        Pose2::new(centre[0], centre[1], yaw),
        [length.max(0.1), width.max(0.1), height_m],
    )
}

/// The box of an aligned tracklet, in the object frame of the reference. The heading comes from the L-shape search on the aggregate; the height is the
/// aggregate's top face ([`FaceParams::top`]), at most the median instance's top. Each end face
/// (along the length) is the more outlying of two estimates: the aggregate's face
/// ([`aggregate_faces`]) and the `face_quantile` quantile of the instances' own extreme projections (the `1 - face_quantile` one
/// for the far face). The aggregate's quantile moves inwards over an end face that few points
/// sample, and most of all when many instances repeat one view (a parked car); the instances'
/// median extreme does not. The side faces are the aggregate's: an instance's small rotation
/// error widens its own extent across, which the median of instances would keep. Instances with
/// fewer than `MIN_FACE_POINTS` points are skipped.
///
/// With the instances' `bounds` the width lies within those of their own widths
/// ([`InstanceBounds::apply`]).
pub(super) fn fit_to_instances(
    agg: &[[f32; 3]],
    instances: &[Vec<[f32; 3]>],
    faces: &FaceParams,
    face_quantile: f64,
    bounds: Option<InstanceBounds<'_>>,
) -> Option<AggregateBox> {
    let idx: Vec<u32> = (0..agg.len() as u32).collect();
    let b = fit_l_shape(agg, &idx, Some(0.0), &LShapeParams::default()).ok()?;
    let height = faces.top(agg)?;
    let (s, c) = b.yaw.sin_cos();
    // Per instance: min and max along, then its top.
    let mut ext: [Vec<f64>; 3] = Default::default();
    for inst in instances.iter().filter(|i| i.len() >= MIN_FACE_POINTS) {
        let mut e = [f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];
        for p in inst {
            let a = c * f64::from(p[0]) + s * f64::from(p[1]);
            e = [e[0].min(a), e[1].max(a), e[2].max(f64::from(p[2]))];
        }
        for (list, v) in ext.iter_mut().zip(e) {
            list.push(v);
        }
    }
    let [mut lo1, mut hi1, mut tops] = ext;
    // A few instances merged with something above (a tree crown) must not raise the box: the
    // height is at most the median instance's top.
    let height = height.min(quantile_nearest_rank(&mut tops, 0.5)?.max(0.1));
    let (ilo1, ihi1) = (
        quantile_nearest_rank(&mut lo1, face_quantile)?,
        quantile_nearest_rank(&mut hi1, 1.0 - face_quantile)?,
    );
    let mut f = aggregate_faces(agg, b.yaw, faces)?;
    let along = (f.along.0.min(ilo1), f.along.1.max(ihi1));
    if let Some(bounds) = bounds {
        bounds.apply(along, &mut f.across, b.yaw);
    }
    Some(aggregate_box(b.yaw, along, f, height))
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
/// [`InstanceBounds::apply`]) and, in [`fit_aggregate`], its height
/// ([`InstanceBounds::cap_height`]; [`fit_to_instances`] caps the height at the median aligned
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
    /// [`box_from_faces`]), and the floor does not make the box wider than it is long.
    fn apply(&self, along: (f64, f64), across: &mut (f64, f64), yaw: f64) {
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
    fn cap_height(&self, height_m: f64) -> f64 {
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
    pose_params: &super::PoseParams,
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

/// The Theil-Sen line of `values` over `t_s`: the median of the pairwise slopes, and the median
/// of the values moved along that slope to `t0_s`. Robust to about 29 % outliers (a pose
/// re-solved at the wrong end of a partly seen object); `None` without two distinct times.
fn theil_sen(t_s: &[f64], values: &[f64], t0_s: f64) -> Option<(f64, f64)> {
    let mut slopes = Vec::with_capacity(t_s.len() * t_s.len().saturating_sub(1) / 2);
    for i in 0..t_s.len() {
        for j in i + 1..t_s.len() {
            let dt = t_s[j] - t_s[i];
            if dt.abs() > 1e-9 {
                slopes.push((values[j] - values[i]) / dt);
            }
        }
    }
    let slope = median_midpoint(&mut slopes)?;
    let mut at_t0: Vec<f64> = t_s
        .iter()
        .zip(values)
        .map(|(t, v)| v - slope * (t - t0_s))
        .collect();
    Some((slope, median_midpoint(&mut at_t0)?))
}

/// [`theil_sen`] of planar positions `xy` over `t_s`, per axis: the velocity and the position at
/// `t0_s`.
pub(super) fn theil_sen_xy(
    t_s: &[f64],
    xy: &[[f64; 2]],
    t0_s: f64,
) -> Option<([f64; 2], [f64; 2])> {
    let axis = |k: usize| {
        let values: Vec<f64> = xy.iter().map(|p| p[k]).collect();
        theil_sen(t_s, &values, t0_s)
    };
    let ((vx, x), (vy, y)) = (axis(0)?, axis(1)?);
    Some(([vx, vy], [x, y]))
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
