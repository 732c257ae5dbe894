//! The box fitted to the aggregate of a tracklet's aligned instances, in the aggregate's (object)
//! frame ([`AggregateBox`]): the heading from the L-shape search, the faces along and across it
//! from robust quantiles of the points' projections (per height slice, so a narrower cabin does
//! not pull in the body's sides), the top from the heights, all optionally bounded by the
//! instances' own extents ([`InstanceBounds`]). Used by both refiners.

use crate::boxfit::{LShapeParams, fit_l_shape};
use crate::geom::angle::wrap_half_pi;
use crate::stats::{quantile_nearest_rank, upper_median_sorted};

use super::RefineParams;
use super::geom::{Pose2, stride_subsample};
use super::instances::{InstanceBounds, MIN_FACE_POINTS};

/// Slices of an aggregate with fewer points do not place faces ([`aggregate_faces`]).
const MIN_SLICE_POINTS: usize = 20;
/// Each face of a sliced aggregate is the mean of the slices' faces within this of the
/// outermost, metres ([`aggregate_faces`]; a car's cabin sides sit 5 cm inside its body's).
const SLICE_FACE_TOLERANCE_M: f64 = 0.02;
/// Slices whose two sides lie within this of the box's place the fixed-size poses, metres
/// ([`AggregateBox::sides_z_m`]).
const ENVELOPE_TOLERANCE_M: f64 = 0.04;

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
