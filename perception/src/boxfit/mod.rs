//! Box fitting: search-based L-shape fitting (Zhang et al., "Efficient L-Shape Fitting for Vehicle
//! Detection Using Laser Scanners", IV 2017) and the vehicle dimension filter.
//!
//! The search runs over headings `theta` in `[0, pi/2)` with a fixed angle step. For each `theta` the
//! cluster's bird's-eye-view points are projected on `e1 = (cos, sin)` and `e2 = (-sin, cos)`, and a
//! criterion scores the rectangle aligned with `(e1, e2)` that bounds them:
//! - [`Criterion::Area`]: the rectangle's area (minimised); ambiguous on a bare L-shape (its hull is a
//!   right triangle, and the rectangles along a leg and along the hypotenuse have equal area), exact
//!   when all four sides are seen, as several RSU LiDARs often see a vehicle;
//! - [`Criterion::Closeness`]: Zhang's closeness, the sum over points of `1 / max(d, d0)` where `d` is
//!   the distance to the nearest of the two closest rectangle edges and `d0 = 0.01 m` (maximised);
//! - [`Criterion::Variance`]: points are split by which of the two edges is closer, and the variances
//!   of those distances are summed (minimised).
//!
//! The best rectangle is normalised to `length >= width` with the yaw along the length, modulo pi, in
//! `(-pi/2, pi/2]` (heading is ambiguous until motion disambiguates it). Height runs from the local
//! ground height (given by the caller; the cluster's lowest point by default) to the highest point, and
//! the centre z is at mid-height.

mod filter;

pub use filter::{DimensionFilter, Rejection};

use crate::params::{ParamError, in_range_open_min, non_negative};
use std::f64::consts::{FRAC_PI_2, PI};

/// Zhang's closeness lower clamp on point-to-edge distance, metres.
const CLOSENESS_D0_M: f64 = 0.01;

/// The L-shape fitting criterion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Criterion {
    /// Smallest bounding-rectangle area.
    Area,
    /// Zhang's closeness: points hug the two nearest edges (the paper's recommended criterion).
    #[default]
    Closeness,
    /// Smallest summed variance of point-to-nearest-edge distances.
    Variance,
}

/// Parameters of [`fit_l_shape`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LShapeParams {
    /// Which criterion scores a heading.
    pub criterion: Criterion,
    /// Heading search step, radians (> 0, at most pi/2); the default is 1 degree.
    pub angle_step_rad: f64,
    /// BEV points closer than this grid (metres) count once in the heading search (0: every point).
    /// A vertical face seen by many beams of one column projects to one BEV spot, so the search
    /// runs on a few columns' worth of points instead of every return; the final extents use every
    /// point. The default, 0.02 m, is below the sensor's range noise.
    pub bev_dedup_m: f64,
}

impl Default for LShapeParams {
    fn default() -> Self {
        Self {
            criterion: Criterion::Closeness,
            angle_step_rad: 1f64.to_radians(),
            bev_dedup_m: 0.02,
        }
    }
}

impl LShapeParams {
    /// Checks ranges; the error names the key, its value and the allowed range.
    pub fn validate(&self) -> Result<(), ParamError> {
        in_range_open_min("angle_step_rad", self.angle_step_rad, 0.0, FRAC_PI_2)?;
        non_negative("bev_dedup_m", self.bev_dedup_m)
    }
}

/// A fitted box in the cloud's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FittedBox {
    /// Box centre `[x, y, z]`, metres; z is at mid-height between the ground and the top.
    pub centre: [f64; 3],
    /// Extent along the heading, metres (`length_m >= width_m`).
    pub length_m: f64,
    /// Extent across the heading, metres.
    pub width_m: f64,
    /// Extent from the local ground to the highest point, metres.
    pub height_m: f64,
    /// Heading of the length axis, radians, counter-clockwise about +z from +x, in `(-pi/2, pi/2]`.
    pub yaw: f64,
    /// The criterion's cost at the chosen heading, lower is better: area in m^2 for
    /// [`Criterion::Area`], minus the closeness score for [`Criterion::Closeness`], the summed variance
    /// in m^2 for [`Criterion::Variance`].
    pub criterion_value: f64,
}

/// Errors of [`fit_l_shape`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BoxFitError {
    /// Fewer than 3 points: no rectangle is defined.
    #[error("L-shape fitting needs at least 3 points, got {0}")]
    TooFewPoints(usize),
    /// The angle step is not in `(0, pi/2]`.
    #[error("angle_step_rad must be in (0, pi/2], got {0}")]
    InvalidAngleStep(f64),
    /// An index points past the end of the cloud.
    #[error("point index {index} out of range for a cloud of {len} points")]
    IndexOutOfRange {
        /// The offending index.
        index: u32,
        /// The cloud's length.
        len: usize,
    },
    /// A point has a NaN or infinite coordinate.
    #[error("point {index} has a non-finite coordinate")]
    NonFinitePoint {
        /// The offending point's index in the cloud.
        index: u32,
    },
    /// The ground height is not finite.
    #[error("ground height must be finite, got {0}")]
    InvalidGround(f64),
}

/// Projection extents on `(e1, e2)` for one heading.
struct Extents {
    min1: f64,
    max1: f64,
    min2: f64,
    max2: f64,
}

/// The projection of `p` on the heading `(c, s)` and across it.
#[inline]
fn project(p: &[f64; 2], c: f64, s: f64) -> [f64; 2] {
    [p[0] * c + p[1] * s, -p[0] * s + p[1] * c]
}

/// The extents of projected points.
fn extents_of(ab: impl Iterator<Item = [f64; 2]>) -> Extents {
    let mut e = Extents {
        min1: f64::INFINITY,
        max1: f64::NEG_INFINITY,
        min2: f64::INFINITY,
        max2: f64::NEG_INFINITY,
    };
    for [a, b] in ab {
        e.min1 = min(e.min1, a);
        e.max1 = max(e.max1, a);
        e.min2 = min(e.min2, b);
        e.max2 = max(e.max2, b);
    }
    e
}

fn extents(xy: &[[f64; 2]], c: f64, s: f64) -> Extents {
    extents_of(xy.iter().map(|p| project(p, c, s)))
}

/// The smaller of two finite values. Plain comparisons, not `f64::min`: the points are finite
/// (checked by [`fit_l_shape`]), and without the NaN handling the heading search's loops compile
/// to bare min/max instructions (the search runs about 40% faster).
#[inline]
fn min(a: f64, b: f64) -> f64 {
    if a < b { a } else { b }
}

/// The larger of two finite values (see [`min`]).
#[inline]
fn max(a: f64, b: f64) -> f64 {
    if a > b { a } else { b }
}

/// The cost (lower is better) of heading `(c, s)` under `criterion`. `ab` is scratch space for
/// the points' projections on the heading and across it (computed once per heading).
fn cost(xy: &[[f64; 2]], c: f64, s: f64, criterion: Criterion, ab: &mut Vec<[f64; 2]>) -> f64 {
    ab.clear();
    ab.extend(xy.iter().map(|p| project(p, c, s)));
    let e = extents_of(ab.iter().copied());
    match criterion {
        Criterion::Area => (e.max1 - e.min1) * (e.max2 - e.min2),
        Criterion::Closeness => {
            let mut beta = 0.0;
            for &[a, b] in ab.iter() {
                let d = min(min(e.max1 - a, a - e.min1), min(e.max2 - b, b - e.min2));
                beta += 1.0 / max(d, CLOSENESS_D0_M);
            }
            -beta
        }
        Criterion::Variance => {
            // Welford-free two-pass: sums of d and d^2 per edge set.
            let (mut n1, mut s1, mut q1, mut n2, mut s2, mut q2) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
            for &[a, b] in ab.iter() {
                let d1 = min(e.max1 - a, a - e.min1);
                let d2 = min(e.max2 - b, b - e.min2);
                if d1 < d2 {
                    n1 += 1.0;
                    s1 += d1;
                    q1 += d1 * d1;
                } else {
                    n2 += 1.0;
                    s2 += d2;
                    q2 += d2 * d2;
                }
            }
            let var = |n: f64, s: f64, q: f64| {
                if n > 0.0 {
                    (q / n - (s / n) * (s / n)).max(0.0)
                } else {
                    0.0
                }
            };
            var(n1, s1, q1) + var(n2, s2, q2)
        }
    }
}

/// One point per occupied `grid_m` BEV cell (the first, in cell order), or `None` when the grid is
/// off (`grid_m <= 0`) or would not shrink the set.
fn bev_dedup(xy: &[[f64; 2]], grid_m: f64) -> Option<Vec<[f64; 2]>> {
    if !(grid_m.is_finite() && grid_m > 0.0) || xy.len() < 16 {
        return None;
    }
    let inv = 1.0 / grid_m;
    let mut keyed: Vec<((i64, i64), usize)> = xy
        .iter()
        .enumerate()
        .map(|(i, p)| {
            (
                ((p[0] * inv).floor() as i64, (p[1] * inv).floor() as i64),
                i,
            )
        })
        .collect();
    keyed.sort_unstable();
    keyed.dedup_by_key(|k| k.0);
    if keyed.len() == xy.len() {
        return None;
    }
    Some(keyed.into_iter().map(|(_, i)| xy[i]).collect())
}

/// Fits an L-shape box to the points `indices` of `xyz`. `ground_z_m` is the local ground height under
/// the cluster (its lowest point when `None`); the box spans from there to the highest point.
///
/// Points are centred on their mean before projection (numerical conditioning far from the origin).
pub fn fit_l_shape(
    xyz: &[[f32; 3]],
    indices: &[u32],
    ground_z_m: Option<f64>,
    params: &LShapeParams,
) -> Result<FittedBox, BoxFitError> {
    let step = params.angle_step_rad;
    if !(step.is_finite() && step > 0.0 && step <= FRAC_PI_2) {
        return Err(BoxFitError::InvalidAngleStep(step));
    }
    if indices.len() < 3 {
        return Err(BoxFitError::TooFewPoints(indices.len()));
    }
    if let Some(g) = ground_z_m
        && !g.is_finite()
    {
        return Err(BoxFitError::InvalidGround(g));
    }
    let mut mean = [0.0f64; 2];
    let mut z_lo = f64::INFINITY;
    let mut z_hi = f64::NEG_INFINITY;
    for &i in indices {
        let p = xyz.get(i as usize).ok_or(BoxFitError::IndexOutOfRange {
            index: i,
            len: xyz.len(),
        })?;
        if !p.iter().all(|v| v.is_finite()) {
            return Err(BoxFitError::NonFinitePoint { index: i });
        }
        mean[0] += f64::from(p[0]);
        mean[1] += f64::from(p[1]);
        z_lo = z_lo.min(f64::from(p[2]));
        z_hi = z_hi.max(f64::from(p[2]));
    }
    let n = indices.len() as f64;
    mean = [mean[0] / n, mean[1] / n];
    let xy: Vec<[f64; 2]> = indices
        .iter()
        .map(|&i| {
            let p = xyz[i as usize];
            [f64::from(p[0]) - mean[0], f64::from(p[1]) - mean[1]]
        })
        .collect();

    let search = bev_dedup(&xy, params.bev_dedup_m);
    let search: &[[f64; 2]] = search.as_deref().unwrap_or(&xy);
    let steps = ((FRAC_PI_2 / step) - 1e-9).ceil().max(1.0) as usize;
    let mut best = (f64::INFINITY, 0.0f64);
    let mut ab = Vec::with_capacity(search.len());
    for k in 0..steps {
        let theta = k as f64 * step;
        let (s, c) = theta.sin_cos();
        let v = cost(search, c, s, params.criterion, &mut ab);
        if v < best.0 {
            best = (v, theta);
        }
    }
    let (criterion_value, theta) = best;
    let (s, c) = theta.sin_cos();
    let e = extents(&xy, c, s);
    let (mid1, mid2) = ((e.max1 + e.min1) / 2.0, (e.max2 + e.min2) / 2.0);
    let centre_xy = [mean[0] + mid1 * c - mid2 * s, mean[1] + mid1 * s + mid2 * c];
    let (ext1, ext2) = (e.max1 - e.min1, e.max2 - e.min2);
    let (length_m, width_m, yaw) = if ext1 >= ext2 {
        (ext1, ext2, theta)
    } else {
        (ext2, ext1, theta + FRAC_PI_2)
    };
    let yaw = if yaw > FRAC_PI_2 { yaw - PI } else { yaw };
    let bottom = ground_z_m.unwrap_or(z_lo).min(z_hi);
    Ok(FittedBox {
        centre: [centre_xy[0], centre_xy[1], (bottom + z_hi) / 2.0],
        length_m,
        width_m,
        height_m: z_hi - bottom,
        yaw,
        criterion_value,
    })
}

#[cfg(test)]
mod tests;
