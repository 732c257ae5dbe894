//! Point-to-point ICP in bird's-eye view (x, y, yaw): vehicles move on the ground, so the
//! alignment of two instances of one object is a planar rigid transform.
//!
//! Each iteration transforms the source by the current estimate, finds each point's nearest target
//! point within the current correspondence gate (shrinking linearly from `max_correspondence_m` to
//! `min_correspondence_m` over the first quarter of the iterations, at most 5), and solves the
//! closed-form point-to-point step ([`procrustes_2d`]) on those pairs, or optionally a
//! point-to-line step (distances along the target's local normals, from the PCA of each target
//! point's neighbours). The nearest-point search is exact (squared Euclidean distances, ties to
//! the lower target index) over a uniform grid of the target ([`BevTarget`]). Known limit:
//! point-to-point matching stalls a few centimetres short when sliding along a densely sampled
//! edge. It stops when the increment is below `convergence_m` (translation, and the rotation times
//! a 2 m lever arm) at the final gate.

use crate::params::{ParamError, at_least, non_negative, ordered, positive};
use std::sync::OnceLock;

use kiddo::{ImmutableKdTree, SquaredEuclidean};

use super::geom::{Pose2, stride_subsample};

/// Parameters of [`icp_bev`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IcpParams {
    /// Iterations at most, >= 1 (default 30).
    pub max_iterations: usize,
    /// Correspondence gate of the first iteration, metres (default 1.0: the centre of a box fitted
    /// to a partial view moves by up to about half a car width between instances).
    pub max_correspondence_m: f64,
    /// Final correspondence gate, metres (default 0.25: a few times the point spacing after
    /// downsampling, well above the range noise).
    pub min_correspondence_m: f64,
    /// Convergence threshold on the increment, metres (default 0.0005).
    pub convergence_m: f64,
    /// Source points used at most (every k-th beyond; default 300, which bounds the cost).
    pub max_source_points: usize,
    /// Point-to-line steps instead of point-to-point (default false: on the synthetic cars of the
    /// unit tests point-to-line left the partial-view bias of the boxes in, lengths +0.25 m).
    pub point_to_line: bool,
    /// Largest accepted rotation between two instances, radians (default 0.35, 20 degrees: the
    /// instances are already in their boxes' frames, so a larger rotation is a failed alignment).
    pub max_rotation_rad: f64,
    /// Correspondences are nearest in `(x, y, height_weight * z)` when both clouds carry heights
    /// (0: in BEV alone; online refinement passes none); the transform stays planar, the gate
    /// and `IcpResult::rmse_m` count the weighted height difference too. Default 0. Offline refinement with 1 on the
    /// crossing (a car's cabin then matches its cabin, its body its body): NDS up on all six
    /// runs measured (`rsu demo`'s bag 95.17 -> 96.12, AOE 0.112 -> 0.010; in-process seeds
    /// 20240917 / 1-4 by 0.8-3.1 points), but ASE and ATE mixed (the bag's 0.024 -> 0.038 and
    /// 0.047 -> 0.066: far cars seen end-on, whose beams cross each instance at other heights,
    /// came out 0.3-0.5 m wider), so it is off until the weight follows the sampling.
    pub height_weight: f64,
}

impl Default for IcpParams {
    fn default() -> Self {
        Self {
            max_iterations: 30,
            max_correspondence_m: 1.0,
            min_correspondence_m: 0.25,
            convergence_m: 0.0005,
            max_source_points: 300,
            max_rotation_rad: 0.35,
            point_to_line: false,
            height_weight: 0.0,
        }
    }
}

impl IcpParams {
    /// Checks ranges; the error names the key, its value and the allowed range.
    pub fn validate(&self) -> Result<(), ParamError> {
        at_least("max_iterations", self.max_iterations as u64, 1)?;
        positive("min_correspondence_m", self.min_correspondence_m)?;
        positive("max_correspondence_m", self.max_correspondence_m)?;
        ordered(
            "min_correspondence_m",
            self.min_correspondence_m,
            "max_correspondence_m",
            self.max_correspondence_m,
        )?;
        non_negative("convergence_m", self.convergence_m)?;
        at_least("max_source_points", self.max_source_points as u64, 1)?;
        positive("max_rotation_rad", self.max_rotation_rad)?;
        non_negative("height_weight", self.height_weight)
    }
}

/// The outcome of [`icp_bev`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IcpResult {
    /// The estimate: `p_target = target_from_source.apply(p_source)`.
    pub target_from_source: Pose2,
    /// RMS distance of the final correspondences, metres.
    pub rmse_m: f64,
    /// Share of source points with a correspondence inside the final gate, 0..1.
    pub inlier_fraction: f64,
    /// Iterations run.
    pub iterations: usize,
    /// Whether the result is usable: enough inliers and a plausible rotation.
    pub converged: bool,
}

/// The target of [`icp_bev`]: BEV points and their search structure, built once and queried by
/// every instance aligned to it. Nearest-point queries go to a uniform grid of the points; a
/// kiddo k-d tree (the points' normals for point-to-line steps, and the queries of a target with
/// a coordinate that is not finite) is built on first use.
#[derive(Debug)]
pub struct BevTarget {
    points: Vec<[f64; 2]>,
    /// Heights of the points (empty: none), for [`IcpParams::height_weight`].
    heights: Vec<f64>,
    /// Exact nearest-neighbour search within a radius; `None` when empty or not finite.
    grid: Option<BevGrid>,
    /// k-d tree of the points, on first use.
    tree: OnceLock<Option<ImmutableKdTree<f64, 2>>>,
    /// Unit normal of the local line through each point (PCA of its neighbours), on first use.
    normals: OnceLock<Vec<[f64; 2]>>,
}

impl Clone for BevTarget {
    /// The search structures are rebuilt from the points (the k-d tree is not `Clone`).
    fn clone(&self) -> Self {
        Self::with_heights(self.points.clone(), self.heights.clone())
    }
}

impl BevTarget {
    /// A target from BEV points (an empty set gives a target nothing aligns to).
    pub fn new(points: Vec<[f64; 2]>) -> Self {
        Self::with_heights(points, Vec::new())
    }

    /// A target from BEV points and their heights (`heights` empty or one per point; otherwise
    /// the heights are dropped).
    pub fn with_heights(points: Vec<[f64; 2]>, heights: Vec<f64>) -> Self {
        let heights = if heights.len() == points.len() {
            heights
        } else {
            Vec::new()
        };
        Self {
            grid: BevGrid::new(&points, &heights),
            points,
            heights,
            tree: OnceLock::new(),
            normals: OnceLock::new(),
        }
    }

    /// The k-d tree (built on the first call); `None` when empty.
    fn tree(&self) -> Option<&ImmutableKdTree<f64, 2>> {
        self.tree
            .get_or_init(|| {
                if self.points.is_empty() {
                    None
                } else {
                    ImmutableKdTree::new_from_slice(&self.points).ok()
                }
            })
            .as_ref()
    }

    /// Whether anything can align to the target.
    fn searchable(&self) -> bool {
        self.grid.is_some() || self.tree().is_some()
    }

    /// The points' normals (computed on the first call).
    fn normals(&self) -> &[[f64; 2]] {
        self.normals.get_or_init(|| match self.tree() {
            Some(t) => self
                .points
                .iter()
                .map(|p| local_normal(t, &self.points, *p))
                .collect(),
            None => Vec::new(),
        })
    }

    /// The target's points.
    pub fn points(&self) -> &[[f64; 2]] {
        &self.points
    }

    /// The nearest target point within squared distance `max_sq` of `q`: its index, the point
    /// and the squared distance.
    /// With `qz` (the query's height and the weight `w`) and target heights, the distance counts
    /// `w` times the height difference too (not on the k-d tree's fallback path, taken when a
    /// target point is not finite).
    fn nearest_within(
        &self,
        q: [f64; 2],
        qz: Option<(f64, f64)>,
        max_sq: f64,
    ) -> Option<(usize, [f64; 2], f64)> {
        let (i, dist_sq) = match self.grid.as_ref() {
            Some(grid) => grid.nearest_within(q, qz, max_sq)?,
            None => {
                let hit = self
                    .tree()?
                    .query(&q)
                    .nearest_one::<SquaredEuclidean<f64>>()
                    .execute();
                (hit.item as usize, hit.distance)
            }
        };
        (dist_sq <= max_sq).then_some((i, *self.points.get(i)?, dist_sq))
    }
}

/// Exact nearest-neighbour search within a radius over BEV points binned in a uniform grid (cells
/// in CSR form, the side 0.6 times the mean spacing the points would have if they filled their
/// bounding box, at most 4 cells a point): the 3 x 3 cells around the query first, then ring by
/// ring until the next ring is farther than the best distance so far or than the radius. Each
/// row of a ring is one contiguous run of points. Ties go to the lower point index. For the ICP's
/// gated queries on a few hundred points this is cheaper than the k-d tree (whose leaves hold up
/// to 32 points, each scanned).
#[derive(Debug)]
struct BevGrid {
    origin: [f64; 2],
    cell_m: f64,
    inv_cell: f64,
    nx: i64,
    ny: i64,
    /// `starts[c]..starts[c + 1]` are cell `c`'s entries (`c = iy * nx + ix`).
    starts: Vec<u32>,
    /// The points, ordered by cell and within a cell by index.
    points: Vec<[f64; 2]>,
    /// Each entry's index into the target's points.
    index: Vec<u32>,
    /// Each entry's height (empty: none).
    heights: Vec<f64>,
}

/// Cell side over the mean spacing of the points if they filled their bounding box.
const GRID_CELL_FACTOR: f64 = 0.6;

/// Margin on the ring distance bounds, cells (far above the rounding of the cell lookups).
const GRID_MARGIN_CELLS: f64 = 1e-6;

impl BevGrid {
    /// The grid of `points`; `None` when empty, a coordinate is not finite, or too many.
    fn new(points: &[[f64; 2]], heights: &[f64]) -> Option<Self> {
        if points.is_empty() || points.len() >= u32::MAX as usize {
            return None;
        }
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in points {
            if !(p[0].is_finite() && p[1].is_finite()) {
                return None;
            }
            for a in 0..2 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        let ext = [hi[0] - lo[0], hi[1] - lo[1]];
        if !(ext[0].is_finite() && ext[1].is_finite()) {
            return None;
        }
        let n = points.len() as f64;
        let max_cells = 4.0 * n + 64.0;
        let mut cell_m = (GRID_CELL_FACTOR * (ext[0] * ext[1] / n).sqrt()).max(1e-3);
        while (ext[0] / cell_m + 1.0) * (ext[1] / cell_m + 1.0) > max_cells {
            cell_m *= 1.5;
        }
        let inv_cell = 1.0 / cell_m;
        let nx = (ext[0] * inv_cell) as i64 + 1;
        let ny = (ext[1] * inv_cell) as i64 + 1;
        let cell_of = |p: &[f64; 2]| -> usize {
            let ix = (((p[0] - lo[0]) * inv_cell) as i64).clamp(0, nx - 1);
            let iy = (((p[1] - lo[1]) * inv_cell) as i64).clamp(0, ny - 1);
            (iy * nx + ix) as usize
        };
        let cells: Vec<usize> = points.iter().map(cell_of).collect();
        let mut starts = vec![0_u32; (nx * ny) as usize + 1];
        for &c in &cells {
            starts[c + 1] += 1;
        }
        for c in 1..starts.len() {
            starts[c] += starts[c - 1];
        }
        let mut fill = starts.clone();
        let mut sorted = vec![[0.0; 2]; points.len()];
        let mut index = vec![0_u32; points.len()];
        for (i, (p, &c)) in points.iter().zip(&cells).enumerate() {
            let slot = fill[c] as usize;
            fill[c] += 1;
            sorted[slot] = *p;
            index[slot] = i as u32;
        }
        let heights = if heights.len() == points.len() {
            index.iter().map(|&i| heights[i as usize]).collect()
        } else {
            Vec::new()
        };
        Some(Self {
            origin: lo,
            cell_m,
            inv_cell,
            nx,
            ny,
            starts,
            points: sorted,
            index,
            heights,
        })
    }

    /// Index and squared distance of the point nearest to `q` with a squared distance at most
    /// `max_sq` (ties: the lower index).
    fn nearest_within(
        &self,
        q: [f64; 2],
        qz: Option<(f64, f64)>,
        max_sq: f64,
    ) -> Option<(usize, f64)> {
        // With heights, the distances count the weighted height difference: never less than the
        // BEV distance, so the ring bounds below hold as they are.
        let qz = qz.filter(|_| !self.heights.is_empty());
        // Nothing can be in range when the grid's box (one cell wider) is not; the relative margin
        // is far above the rounding of the distances.
        let hi = [
            self.origin[0] + (self.nx + 1) as f64 * self.cell_m,
            self.origin[1] + (self.ny + 1) as f64 * self.cell_m,
        ];
        let out = |a: usize| (self.origin[a] - q[a]).max(q[a] - hi[a]).max(0.0);
        let (ox, oy) = (out(0), out(1));
        if ox * ox + oy * oy > max_sq * (1.0 + 1e-9) {
            return None;
        }
        let fx = (q[0] - self.origin[0]) * self.inv_cell;
        let fy = (q[1] - self.origin[1]) * self.inv_cell;
        let mut best = Best {
            index: u32::MAX,
            sq: max_sq,
        };
        // A query that is not finite, or so far out that cell arithmetic could overflow (only with
        // a huge radius): every point.
        const FAR_CELLS: f64 = (1_u64 << 40) as f64;
        if !(fx.abs() < FAR_CELLS && fy.abs() < FAR_CELLS) {
            for (slot, (p, &i)) in self.points.iter().zip(&self.index).enumerate() {
                best.consider(q, p, i, self.dz_sq(qz, slot));
            }
            return best.hit();
        }
        let (cx, cy) = (fx.floor() as i64, fy.floor() as i64);
        // Distance from `q` to its cell's nearest side, in cells.
        let (rx, ry) = (fx - cx as f64, fy - cy as f64);
        let inset = rx.min(1.0 - rx).min(ry).min(1.0 - ry).max(0.0);
        // Rings nearer than this lie entirely outside the grid.
        let k_out = [-cx, cx - (self.nx - 1), -cy, cy - (self.ny - 1), 0]
            .into_iter()
            .max()
            .unwrap_or(0);
        // Every point of ring k (k >= 1) is at least k - 1 cells plus the inset away.
        let ring_is_out = |k: i64, best_sq: f64| {
            let bound_m = ((k - 1) as f64 + inset - GRID_MARGIN_CELLS) * self.cell_m;
            bound_m > 0.0 && bound_m * bound_m > best_sq
        };
        // Cells `ix0..=ix1` of row `iy` (clipped to the grid) are one run of entries.
        let scan_row = |best: &mut Best, iy: i64, ix0: i64, ix1: i64| {
            let (ix0, ix1) = (ix0.max(0), ix1.min(self.nx - 1));
            if iy < 0 || iy >= self.ny || ix0 > ix1 {
                return;
            }
            let row = iy * self.nx;
            let a = self.starts[(row + ix0) as usize] as usize;
            let b = self.starts[(row + ix1 + 1) as usize] as usize;
            for (slot, (p, &i)) in (a..b).zip(self.points[a..b].iter().zip(&self.index[a..b])) {
                best.consider(q, p, i, self.dz_sq(qz, slot));
            }
        };
        let covers_grid =
            |k: i64| cx - k <= 0 && cy - k <= 0 && cx + k >= self.nx - 1 && cy + k >= self.ny - 1;
        // First the whole block of rings up to `k` (at least the 3 x 3 cells around `q`: the
        // nearest point is rarely in `q`'s cell alone), then ring by ring.
        if k_out >= 1 && ring_is_out(k_out, best.sq) {
            return None;
        }
        let mut k = k_out.max(1);
        for iy in cy - k..=cy + k {
            scan_row(&mut best, iy, cx - k, cx + k);
        }
        while !covers_grid(k) {
            k += 1;
            if ring_is_out(k, best.sq) {
                break;
            }
            scan_row(&mut best, cy - k, cx - k, cx + k);
            scan_row(&mut best, cy + k, cx - k, cx + k);
            for iy in cy - k + 1..=cy + k - 1 {
                scan_row(&mut best, iy, cx - k, cx - k);
                scan_row(&mut best, iy, cx + k, cx + k);
            }
        }
        best.hit()
    }
}

impl BevGrid {
    /// The squared weighted height difference of entry `slot` to the query's `(z, weight)`.
    #[inline]
    fn dz_sq(&self, qz: Option<(f64, f64)>, slot: usize) -> f64 {
        match qz {
            Some((z, w)) => {
                let d = w * (z - self.heights[slot]);
                d * d
            }
            None => 0.0,
        }
    }
}

/// The best candidate of a [`BevGrid`] query so far.
struct Best {
    /// Its index; `u32::MAX` while there is none.
    index: u32,
    /// Its squared distance, or the radius's while there is none.
    sq: f64,
}

impl Best {
    /// Takes point `i` at `p` if it is nearer to `q` (ties: the lower index; the first within
    /// the radius while there is none, as every index is below `u32::MAX`).
    #[inline]
    fn consider(&mut self, q: [f64; 2], p: &[f64; 2], i: u32, dz_sq: f64) {
        let (dx, dy) = (q[0] - p[0], q[1] - p[1]);
        let d = dx * dx + dy * dy + dz_sq;
        if d < self.sq || (d == self.sq && i < self.index) {
            self.index = i;
            self.sq = d;
        }
    }

    /// Index and squared distance, if any.
    fn hit(&self) -> Option<(usize, f64)> {
        (self.index != u32::MAX).then_some((self.index as usize, self.sq))
    }
}

/// Neighbours used for a target point's normal.
const NORMAL_NEIGHBOURS: usize = 6;

/// Unit normal of the line through `p` and its nearest neighbours (smallest principal axis).
fn local_normal(tree: &ImmutableKdTree<f64, 2>, points: &[[f64; 2]], p: [f64; 2]) -> [f64; 2] {
    let k = std::num::NonZeroUsize::MIN.saturating_add(NORMAL_NEIGHBOURS - 1);
    let near = tree
        .query(&p)
        .nearest_n::<SquaredEuclidean<f64>>(k)
        .execute();
    let nb: Vec<[f64; 2]> = near
        .iter()
        .filter_map(|h| points.get(h.item as usize).copied())
        .collect();
    let n = nb.len().max(1) as f64;
    let m = nb
        .iter()
        .fold([0.0, 0.0], |a, q| [a[0] + q[0] / n, a[1] + q[1] / n]);
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for q in &nb {
        let (dx, dy) = (q[0] - m[0], q[1] - m[1]);
        sxx += dx * dx;
        sxy += dx * dy;
        syy += dy * dy;
    }
    // Direction of the major axis; the normal is perpendicular to it.
    let major = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    [-major.sin(), major.cos()]
}

/// The increment minimising `sum (n . (R q + t - d))^2` (linearised in the rotation):
/// point-to-line ICP, which slides along edges where point-to-point ICP stalls.
/// `normals[i]` is the target normal at `pairs[i].1`.
fn point_to_line_step(pairs: &[([f64; 2], [f64; 2])], normals: &[[f64; 2]]) -> Option<Pose2> {
    let mut h = nalgebra::Matrix3::<f64>::zeros();
    let mut g = nalgebra::Vector3::<f64>::zeros();
    for ((q, d), n) in pairs.iter().zip(normals) {
        let j = nalgebra::Vector3::new(n[0], n[1], n[1] * q[0] - n[0] * q[1]);
        let r = n[0] * (q[0] - d[0]) + n[1] * (q[1] - d[1]);
        h += j * j.transpose();
        g += j * r;
    }
    let scale = (h.trace() / 3.0).max(1e-12);
    let damped = h + nalgebra::Matrix3::identity() * (1e-6 * scale);
    let x = damped.cholesky()?.solve(&(-g));
    Some(Pose2::new(x[0], x[1], x[2]))
}

/// Closed-form planar rigid transform minimising `sum |R s + t - d|^2` over pairs `(s, d)`.
pub fn procrustes_2d(pairs: &[([f64; 2], [f64; 2])]) -> Option<Pose2> {
    if pairs.is_empty() {
        return None;
    }
    let n = pairs.len() as f64;
    let (mut ms, mut md) = ([0.0; 2], [0.0; 2]);
    for (s, d) in pairs {
        ms[0] += s[0];
        ms[1] += s[1];
        md[0] += d[0];
        md[1] += d[1];
    }
    ms = [ms[0] / n, ms[1] / n];
    md = [md[0] / n, md[1] / n];
    let (mut sin_sum, mut cos_sum) = (0.0, 0.0);
    for (s, d) in pairs {
        let (sx, sy) = (s[0] - ms[0], s[1] - ms[1]);
        let (dx, dy) = (d[0] - md[0], d[1] - md[1]);
        sin_sum += sx * dy - sy * dx;
        cos_sum += sx * dx + sy * dy;
    }
    let yaw = if sin_sum == 0.0 && cos_sum == 0.0 {
        0.0
    } else {
        sin_sum.atan2(cos_sum)
    };
    let r = Pose2::new(0.0, 0.0, yaw);
    let rm = r.apply(ms);
    Some(Pose2::new(md[0] - rm[0], md[1] - rm[1], yaw))
}

/// Aligns `source` to `target` starting from `init` (see the module docs).
pub fn icp_bev(
    target: &BevTarget,
    source: &[[f64; 2]],
    init: Pose2,
    params: &IcpParams,
) -> IcpResult {
    icp_bev_with_heights(target, source, &[], init, params)
}

/// [`icp_bev`] with the source's heights (`heights` empty or one per point): with
/// `params.height_weight > 0` and a target with heights, correspondences are nearest in
/// `(x, y, weight * z)`, so a car's cabin matches its cabin and its body its body.
pub fn icp_bev_with_heights(
    target: &BevTarget,
    source: &[[f64; 2]],
    heights: &[f64],
    init: Pose2,
    params: &IcpParams,
) -> IcpResult {
    let failed = IcpResult {
        target_from_source: init,
        rmse_m: f64::INFINITY,
        inlier_fraction: 0.0,
        iterations: 0,
        converged: false,
    };
    if !target.searchable() {
        return failed;
    }
    let src = stride_subsample(source, params.max_source_points);
    let src_z = if params.height_weight > 0.0 && heights.len() == source.len() {
        stride_subsample(heights, params.max_source_points)
    } else {
        Vec::new()
    };
    if src.len() < 3 {
        return failed;
    }
    let iters = params.max_iterations.max(1);
    let ramp = (iters / 4).clamp(1, 5);
    let target_normals = if params.point_to_line {
        target.normals()
    } else {
        &[]
    };
    let mut pose = init;
    let mut pairs: Vec<([f64; 2], [f64; 2])> = Vec::with_capacity(src.len());
    let mut normals: Vec<[f64; 2]> = Vec::new();
    let mut result = failed;
    for it in 0..iters {
        let t = (it as f64 / ramp as f64).min(1.0);
        let gate_m = params.max_correspondence_m
            + (params.min_correspondence_m - params.max_correspondence_m) * t;
        let gate_sq = gate_m * gate_m;
        pairs.clear();
        normals.clear();
        let mut sq_sum = 0.0;
        let map = pose.mapper();
        for (k, s) in src.iter().enumerate() {
            let q = map(*s);
            let qz = src_z.get(k).map(|z| (*z, params.height_weight));
            if let Some((i, d, dist_sq)) = target.nearest_within(q, qz, gate_sq) {
                if params.point_to_line {
                    let Some(n) = target_normals.get(i) else {
                        continue;
                    };
                    normals.push(*n);
                }
                pairs.push((q, d));
                sq_sum += dist_sq;
            }
        }
        let inliers = pairs.len();
        result = IcpResult {
            target_from_source: pose,
            rmse_m: if inliers > 0 {
                (sq_sum / inliers as f64).sqrt()
            } else {
                f64::INFINITY
            },
            inlier_fraction: inliers as f64 / src.len() as f64,
            iterations: it + 1,
            converged: false,
        };
        if inliers < 3 {
            break;
        }
        let step = if params.point_to_line {
            point_to_line_step(&pairs, &normals)
        } else {
            procrustes_2d(&pairs)
        };
        let Some(step) = step else {
            break;
        };
        pose = step.compose(&pose);
        let moved = step.x_m.hypot(step.y_m) + 2.0 * step.yaw_rad.abs();
        if t >= 1.0 && moved < params.convergence_m {
            result.target_from_source = pose;
            break;
        }
        result.target_from_source = pose;
    }
    let rel = init.inverse().compose(&result.target_from_source);
    result.converged =
        result.inlier_fraction >= 0.5 && rel.yaw_rad.abs() <= params.max_rotation_rad;
    result
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;

    /// The BEV outline of a 4.5 x 1.8 m car seen from two sides (an L), 5 cm spacing.
    fn l_shape() -> Vec<[f64; 2]> {
        let mut pts = Vec::new();
        for i in 0..=90 {
            pts.push([-2.25 + i as f64 * 0.05, -0.9]);
        }
        for i in 1..=36 {
            pts.push([2.25, -0.9 + i as f64 * 0.05]);
        }
        pts
    }

    #[test]
    fn procrustes_recovers_exact_transform() {
        let truth = Pose2::new(0.4, -0.3, 0.1);
        let pairs: Vec<_> = l_shape().iter().map(|p| (*p, truth.apply(*p))).collect();
        let est = procrustes_2d(&pairs).unwrap();
        assert!((est.x_m - 0.4).abs() < 1e-9);
        assert!((est.y_m + 0.3).abs() < 1e-9);
        assert!((est.yaw_rad - 0.1).abs() < 1e-9);
    }

    /// The whole BEV outline of the car, 5 cm spacing.
    fn outline() -> Vec<[f64; 2]> {
        let mut pts = l_shape();
        for i in 0..90 {
            pts.push([-2.25 + i as f64 * 0.05, 0.9]);
        }
        for i in 0..36 {
            pts.push([-2.25, -0.9 + i as f64 * 0.05]);
        }
        pts
    }

    #[test]
    fn icp_aligns_a_rotated_and_translated_instance() {
        let target_pts = outline();
        let target = BevTarget::new(target_pts.clone());
        // The source is the target seen from a moved frame: p_src = truth^-1 p_target.
        // On a bare L (`l_shape`) the same motion stops 6 cm short along the long edge: with
        // points 5 cm apart, point-to-point matches along the edge hold the slide back (a known
        // local minimum; point-to-line ICP would not have it).
        let truth = Pose2::new(0.35, -0.2, 0.12);
        let source: Vec<[f64; 2]> = target_pts
            .iter()
            .map(|p| truth.inverse().apply(*p))
            .collect();
        let r = icp_bev(&target, &source, Pose2::IDENTITY, &IcpParams::default());
        assert!(r.converged, "{r:?}");
        let e = r.target_from_source;
        // Stalls 3.5 cm short along the long sides (see the module docs).
        assert!((e.x_m - truth.x_m).abs() < 0.05, "{e:?}");
        assert!((e.y_m - truth.y_m).abs() < 0.01, "{e:?}");
        assert!((e.yaw_rad - truth.yaw_rad).abs() < 0.005, "{e:?}");
        assert!(r.rmse_m < 0.03, "{r:?}");
    }

    /// The nearest point within `max_sq` by scanning every point (ties: the lower index).
    fn brute_nearest(points: &[[f64; 2]], q: [f64; 2], max_sq: f64) -> Option<(usize, f64)> {
        let mut best: Option<(usize, f64)> = None;
        for (i, p) in points.iter().enumerate() {
            let (dx, dy) = (q[0] - p[0], q[1] - p[1]);
            let d = dx * dx + dy * dy;
            if d <= max_sq && best.is_none_or(|(_, bd)| d < bd) {
                best = Some((i, d));
            }
        }
        best
    }

    #[test]
    fn grid_search_is_exact() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        // An aggregate-like outline with interior points and exact duplicates (ties), a line (a
        // degenerate bounding box) and a single point.
        let mut outline = outline();
        outline.extend((0..200).map(|_| [rng.gen_range(-2.0..2.0), rng.gen_range(-0.8..0.8)]));
        outline.extend_from_within(10..60);
        let line: Vec<[f64; 2]> = (0..50).map(|i| [i as f64 * 0.1, 0.0]).collect();
        // The outline in map coordinates (large values, coarse rounding).
        let far = [456_789.0, 5_332_109.0];
        let utm: Vec<[f64; 2]> = outline
            .iter()
            .map(|p| [p[0] + far[0], p[1] + far[1]])
            .collect();
        for (points, at) in [
            (outline, [0.0, 0.0]),
            (line, [0.0, 0.0]),
            (vec![[1.0, 2.0]], [0.0, 0.0]),
            (utm, far),
        ] {
            let target = BevTarget::new(points.clone());
            let grid = target.grid.as_ref().unwrap();
            for _ in 0..3000 {
                let q = [
                    at[0] + rng.gen_range(-4.0..7.0),
                    at[1] + rng.gen_range(-3.0..3.0),
                ];
                for gate_m in [0.05, 0.25, 1.0, 100.0] {
                    let max_sq = gate_m * gate_m;
                    assert_eq!(
                        grid.nearest_within(q, None, max_sq),
                        brute_nearest(&points, q, max_sq),
                        "{q:?} {gate_m}"
                    );
                }
            }
            // Target points queried exactly, and queries on cell corners.
            for p in points.iter().take(40) {
                assert_eq!(
                    grid.nearest_within(*p, None, 0.01),
                    brute_nearest(&points, *p, 0.01)
                );
            }
            for i in -2..12 {
                for j in -2..8 {
                    let q = [
                        grid.origin[0] + f64::from(i) * grid.cell_m,
                        grid.origin[1] + f64::from(j) * grid.cell_m,
                    ];
                    assert_eq!(
                        grid.nearest_within(q, None, 0.09),
                        brute_nearest(&points, q, 0.09)
                    );
                }
            }
            assert_eq!(grid.nearest_within([f64::NAN, 0.0], None, 1.0), None);
            assert_eq!(
                grid.nearest_within([1e300, 0.0], None, f64::INFINITY),
                brute_nearest(&points, [1e300, 0.0], f64::INFINITY)
            );
        }
    }

    #[test]
    fn target_with_a_non_finite_point_uses_the_tree() {
        let mut pts = outline();
        pts.push([f64::NAN, 0.0]);
        let target = BevTarget::new(pts);
        assert!(target.grid.is_none());
        let hit = target.nearest_within([2.26, 0.0], None, 0.01).unwrap();
        assert!(
            (hit.1[0] - 2.25).abs() < 1e-12 && hit.1[1].abs() < 0.03,
            "{hit:?}"
        );
    }

    #[test]
    fn grid_search_with_heights_is_exact() {
        // Nearest in (x, y, w z) within the gate, against brute force.
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let points: Vec<[f64; 2]> = (0..400)
            .map(|_| [rng.gen_range(-2.0..2.0), rng.gen_range(-0.8..0.8)])
            .collect();
        let heights: Vec<f64> = (0..400).map(|_| rng.gen_range(0.0..1.5)).collect();
        let target = BevTarget::with_heights(points.clone(), heights.clone());
        let grid = target.grid.as_ref().unwrap();
        for w in [0.5, 1.0, 3.0] {
            for _ in 0..2000 {
                let q = [rng.gen_range(-3.0..3.0), rng.gen_range(-1.5..1.5)];
                let qz = rng.gen_range(0.0..1.5);
                for gate_m in [0.1, 0.5, 2.0] {
                    let max_sq = gate_m * gate_m;
                    let mut best: Option<(usize, f64)> = None;
                    for (i, (p, z)) in points.iter().zip(&heights).enumerate() {
                        let d =
                            (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) + (w * (qz - z)).powi(2);
                        if d <= max_sq && best.is_none_or(|b| d < b.1) {
                            best = Some((i, d));
                        }
                    }
                    assert_eq!(
                        grid.nearest_within(q, Some((qz, w)), max_sq),
                        best,
                        "{q:?} {qz}"
                    );
                }
            }
        }
        // Heights of the wrong length are dropped: BEV distances.
        let flat = BevTarget::with_heights(points.clone(), vec![0.0; 3]);
        let q = [0.1, 0.2];
        assert_eq!(
            flat.grid
                .as_ref()
                .unwrap()
                .nearest_within(q, Some((5.0, 1.0)), 1.0),
            brute_nearest(&points, q, 1.0)
        );
    }

    #[test]
    fn height_weighted_icp_keeps_layers_apart() {
        // Two stacked outlines: a wide body below and a cabin 5 cm narrower on each side above,
        // its front set back. Shifted sideways by 4 cm, the source comes back onto the target
        // with every point on its own layer (the residual is the noise-free zero).
        let mut target_pts = Vec::new();
        let mut target_z = Vec::new();
        for (half_l, half_w, cx, z) in [(2.25, 0.9, 0.0, 0.5), (1.25, 0.85, -0.3, 1.2)] {
            for i in 0..=45 {
                let x = cx - half_l + 2.0 * half_l * f64::from(i) / 45.0;
                for y in [-half_w, half_w] {
                    target_pts.push([x, y]);
                    target_z.push(z);
                }
            }
        }
        let target = BevTarget::with_heights(target_pts.clone(), target_z.clone());
        let shift = Pose2::new(0.0, 0.04, 0.0);
        let source: Vec<[f64; 2]> = target_pts.iter().map(|p| shift.apply(*p)).collect();
        let params = IcpParams {
            height_weight: 1.0,
            ..IcpParams::default()
        };
        let r = icp_bev_with_heights(&target, &source, &target_z, Pose2::IDENTITY, &params);
        assert!(r.converged, "{r:?}");
        assert!((r.target_from_source.y_m + 0.04).abs() < 0.002, "{r:?}");
        assert!(r.rmse_m < 0.005, "{r:?}");
    }

    #[test]
    fn point_to_line_icp_aligns_too() {
        let target = BevTarget::new(outline());
        let truth = Pose2::new(0.2, -0.1, 0.05);
        let source: Vec<[f64; 2]> = outline()
            .iter()
            .map(|p| truth.inverse().apply(*p))
            .collect();
        let params = IcpParams {
            point_to_line: true,
            ..IcpParams::default()
        };
        let r = icp_bev(&target, &source, Pose2::IDENTITY, &params);
        assert!(r.converged, "{r:?}");
        let e = r.target_from_source;
        assert!(
            (e.x_m - truth.x_m).abs() < 0.02 && (e.y_m - truth.y_m).abs() < 0.02,
            "{e:?}"
        );
        assert!((e.yaw_rad - truth.yaw_rad).abs() < 0.005, "{e:?}");
    }

    #[test]
    fn icp_on_empty_target_reports_failure() {
        let r = icp_bev(
            &BevTarget::new(Vec::new()),
            &l_shape(),
            Pose2::IDENTITY,
            &IcpParams::default(),
        );
        assert!(!r.converged);
        assert_eq!(r.target_from_source, Pose2::IDENTITY);
    }
}
