//! Exact DBSCAN over a uniform 3D grid (cell lists in CSR form, a lock-free union-find over cells, rayon).
//!
//! Semantics are scikit-learn's `DBSCAN`: the neighbourhood of a point is every point at Euclidean
//! distance `<= eps` *including the point itself*; a point is core when its neighbourhood holds at least
//! `min_points` points; clusters are the connected components of core points (two core points are linked
//! when they are within `eps`); a non-core point within `eps` of some core point is a border point and
//! joins a cluster; every other point is noise. Distances are computed in `f64` from the `f32`
//! coordinates, so feeding the same coordinates as `float64` to scikit-learn gives the same core flags.
//!
//! Exactness contract: the core flags, the partition of core points into clusters and the noise set are
//! exactly DBSCAN's. Border points are assigned by a rule that does not depend on visiting order: a
//! border point joins the cluster of its **nearest core point**, ties broken by the lowest point index
//! (scikit-learn assigns it to whichever core reaches it first, which depends on its expansion order).
//!
//! Labels are canonical: clusters are numbered `0, 1, ...` in increasing order of the lowest point index
//! among their members (core and border), noise is [`NOISE`]. The output is therefore identical for any
//! number of rayon threads.
//!
//! How it works. Cells have side `eps / sqrt(3)` (shrunk by a relative 1e-7 so that rounding can never
//! break the next property): any two points in one cell are then within `eps` of each other, so
//! - a cell holding at least `min_points` points makes all of them core without any distance test, and
//! - all core points of one cell belong to the same cluster, so union-find runs over *cells*, not points.
//!
//! Points at distance `<= eps` lie at most two cells apart on every axis, so the candidates of a cell are
//! its 5 x 5 x 5 block. Points are sorted by cell key `(ix, iy, iz)` with `iz` in the low bits, so the
//! five cells `iz-2..=iz+2` of a neighbouring column are one contiguous run of the sorted points:
//! a cell's neighbourhood is at most 25 contiguous point ranges. Passes: (1) core flags per point in
//! parallel (early exit at `min_points`); (2) for every pair of neighbouring cells holding core points
//! and not yet in one set, search for one core-core pair within `eps` and unite the cells (lock-free
//! union by index: a root is only ever linked to a smaller root with a compare-exchange, so the forest
//! stays acyclic under any interleaving, and the final sets, the connected components, are unique);
//! (3) border points find their nearest core point in parallel; (4) canonical relabelling.

use std::sync::atomic::{AtomicU32, Ordering};

use rayon::prelude::*;

/// Label of a noise point.
pub const NOISE: i32 = -1;

/// Shrink of the cell side below `eps / sqrt(3)`, relative; keeps "same cell implies within eps"
/// true under floating-point rounding of the cell computation.
const CELL_SHRINK: f64 = 1.0 - 1e-7;

/// Bits per axis in a packed cell key.
const AXIS_BITS: u32 = 21;

/// Cell coordinates are offset by this many cells so that `i - 2` never underflows.
const CELL_MARGIN: u64 = 2;

/// DBSCAN parameters.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DbscanParams {
    /// Neighbourhood radius on the original coordinates at scale 1, metres (inclusive: `d <= eps`).
    pub eps_m: f32,
    /// Minimum neighbourhood size (the point itself included) for a core point, as scikit-learn's
    /// `min_samples`.
    pub min_points: usize,
}

impl Default for DbscanParams {
    /// `eps_m = 0.7`, `min_points = 5`: the single-scale DBSCAN baselines' values.
    fn default() -> Self {
        Self {
            eps_m: 0.7,
            min_points: 5,
        }
    }
}

impl DbscanParams {
    /// Checks ranges; the error names the key, its value and the allowed range.
    pub fn validate(&self) -> Result<(), crate::params::ParamError> {
        crate::params::positive("eps_m", f64::from(self.eps_m))?;
        crate::params::at_least("min_points", self.min_points as u64, 1)
    }
}

/// Errors of [`dbscan`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ClusterError {
    /// `eps_m` is not a finite positive number.
    #[error("eps_m must be finite and > 0, got {0}")]
    InvalidEps(f32),
    /// `min_points` is zero.
    #[error("min_points must be >= 1")]
    InvalidMinPoints,
    /// The scale factor is not a finite positive number.
    #[error("scale must be finite and > 0, got {0}")]
    InvalidScale(f32),
    /// A subset index points past the end of the cloud.
    #[error("subset index {index} out of range for a cloud of {len} points")]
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
    /// The cloud's extent divided by the cell side does not fit the packed cell key.
    #[error(
        "cloud extent {extent_m} m is too large for cell side {cell_m} m (at most {max_cells} cells per axis)"
    )]
    ExtentTooLarge {
        /// The largest extent over the three axes, metres.
        extent_m: f64,
        /// The cell side, metres.
        cell_m: f64,
        /// The largest number of cells per axis.
        max_cells: u64,
    },
    /// The cloud holds more points than `u32` indices address.
    #[error("too many points: {0}")]
    TooManyPoints(usize),
}

impl ClusterError {
    /// The variant's name, for counters and logs that must not allocate (e.g. `"InvalidEps"`).
    pub fn kind(&self) -> &'static str {
        match self {
            Self::InvalidEps(_) => "InvalidEps",
            Self::InvalidMinPoints => "InvalidMinPoints",
            Self::InvalidScale(_) => "InvalidScale",
            Self::IndexOutOfRange { .. } => "IndexOutOfRange",
            Self::NonFinitePoint { .. } => "NonFinitePoint",
            Self::ExtentTooLarge { .. } => "ExtentTooLarge",
            Self::TooManyPoints(_) => "TooManyPoints",
        }
    }
}

/// Result of one DBSCAN run. Every vector is indexed by position in the clustered set (the subset
/// order, or the cloud order when no subset was given).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Clustering {
    /// Canonical cluster label per point, or [`NOISE`].
    pub labels: Vec<i32>,
    /// Core flag per point.
    pub core: Vec<bool>,
    /// Number of clusters (labels run `0..num_clusters`).
    pub num_clusters: usize,
}

impl Clustering {
    /// Members of every cluster as positions in the clustered set, cluster by cluster in label order,
    /// each list ascending.
    pub fn members(&self) -> Vec<Vec<u32>> {
        let mut out = vec![Vec::new(); self.num_clusters];
        for (pos, &label) in self.labels.iter().enumerate() {
            if let Ok(l) = usize::try_from(label) {
                out[l].push(pos as u32);
            }
        }
        out
    }
}

/// Lock-free union-find with path halving; roots are only ever linked to a smaller root.
struct AtomicUnionFind {
    parent: Vec<AtomicU32>,
}

impl AtomicUnionFind {
    fn new(n: usize) -> Self {
        Self {
            parent: (0..n as u32).map(AtomicU32::new).collect(),
        }
    }

    fn find(&self, mut x: u32) -> u32 {
        loop {
            let p = self.parent[x as usize].load(Ordering::Acquire);
            if p == x {
                return x;
            }
            let gp = self.parent[p as usize].load(Ordering::Acquire);
            if gp != p {
                // Path halving; losing the race is harmless (someone else shortened it).
                let _ = self.parent[x as usize].compare_exchange_weak(
                    p,
                    gp,
                    Ordering::AcqRel,
                    Ordering::Relaxed,
                );
            }
            x = p;
        }
    }

    fn union(&self, a: u32, b: u32) {
        loop {
            let ra = self.find(a);
            let rb = self.find(b);
            if ra == rb {
                return;
            }
            let (hi, lo) = if ra > rb { (ra, rb) } else { (rb, ra) };
            if self.parent[hi as usize]
                .compare_exchange(hi, lo, Ordering::AcqRel, Ordering::Acquire)
                .is_ok()
            {
                return;
            }
        }
    }
}

/// The grid: points sorted by cell, cells in CSR form, columns of cells.
struct Grid {
    /// Coordinates in sorted (cell) order.
    xyz: Vec<[f32; 3]>,
    /// Cloud index of each sorted point.
    point_index: Vec<u32>,
    /// Position in the clustered set of each sorted point.
    position: Vec<u32>,
    /// Packed key of each cell, ascending.
    cell_key: Vec<u64>,
    /// First sorted point of each cell; `len = cells + 1`.
    cell_start: Vec<u32>,
    /// First cell of each column; `len = columns + 1`.
    col_start: Vec<u32>,
    /// Column lookup by `(ix, iy)`.
    columns: ColumnIndex,
}

/// Column lookup: a dense bird's-eye-view table when it is small enough, else binary search.
enum ColumnIndex {
    /// `table[(ix + 2 - CELL_MARGIN) * ny + (iy + 2 - CELL_MARGIN)]`, padded by 2 cells on each
    /// side so that every neighbour offset stays inside; `u32::MAX` marks an empty column.
    Dense { ny: u64, table: Vec<u32> },
    /// Sorted packed column keys `ix << AXIS_BITS | iy`.
    Sorted(Vec<u64>),
}

/// Largest dense column table, entries (16 MiB of `u32`).
const MAX_DENSE_COLUMNS: u64 = 1 << 22;

/// The 25 column offsets `(dx, dy)` in `-2..=2`, nearest first (so counts reach `min_points` early).
const COLUMN_OFFSETS: [(i64, i64); 25] = {
    let mut out = [(0i64, 0i64); 25];
    let mut k = 0;
    let mut r2 = 0;
    while r2 <= 8 {
        let mut dx = -2;
        while dx <= 2 {
            let mut dy = -2;
            while dy <= 2 {
                if dx * dx + dy * dy == r2 {
                    out[k] = (dx, dy);
                    k += 1;
                }
                dy += 1;
            }
            dx += 1;
        }
        r2 += 1;
    }
    out
};

impl ColumnIndex {
    fn lookup(&self, ix: u64, iy: u64) -> Option<usize> {
        match self {
            ColumnIndex::Dense { ny, table } => {
                let slot = (ix + 2 - CELL_MARGIN) * ny + (iy + 2 - CELL_MARGIN);
                let c = table[slot as usize];
                (c != u32::MAX).then_some(c as usize)
            }
            ColumnIndex::Sorted(keys) => keys.binary_search(&((ix << AXIS_BITS) | iy)).ok(),
        }
    }
}

/// Neighbouring cells of one cell: up to 25 runs of consecutive cell indices `first..end`.
struct CellRuns {
    len: usize,
    runs: [(u32, u32); 25],
}

impl CellRuns {
    fn iter(&self) -> impl Iterator<Item = std::ops::Range<usize>> + '_ {
        self.runs[..self.len]
            .iter()
            .map(|&(a, b)| a as usize..b as usize)
    }
}

impl Grid {
    fn cells(&self) -> usize {
        self.cell_key.len()
    }

    fn columns(&self) -> usize {
        self.col_start.len() - 1
    }

    fn cell_points(&self, c: usize) -> std::ops::Range<usize> {
        self.cell_start[c] as usize..self.cell_start[c + 1] as usize
    }

    /// The sorted points of column `col`, one contiguous range.
    fn column_points(&self, col: usize) -> std::ops::Range<usize> {
        self.cell_start[self.col_start[col] as usize] as usize
            ..self.cell_start[self.col_start[col + 1] as usize] as usize
    }

    /// Sweeps the cells of column `col` bottom to top and calls `f(cell, runs)` with the runs of its
    /// neighbouring cells: cells `iz-2..=iz+2` of each of the 25 neighbouring columns (its own column
    /// included), nearest columns first. The 25 column lookups are done once per column and the run
    /// bounds only move up as `iz` grows (a merge, no search per cell).
    fn sweep_column(&self, col: usize, mut f: impl FnMut(usize, &CellRuns)) {
        let first = self.col_start[col] as usize;
        let end = self.col_start[col + 1] as usize;
        let key = self.cell_key[first];
        let iy = (key >> AXIS_BITS) & axis_mask();
        let ix = key >> (2 * AXIS_BITS);
        // Per neighbouring column: (lo, hi, end) cell cursors.
        let mut cursors = [(0usize, 0usize, 0usize); 25];
        let mut n_cols = 0;
        for (dx, dy) in COLUMN_OFFSETS {
            if let Some(nc) = self
                .columns
                .lookup(ix.wrapping_add_signed(dx), iy.wrapping_add_signed(dy))
            {
                let s = self.col_start[nc] as usize;
                cursors[n_cols] = (s, s, self.col_start[nc + 1] as usize);
                n_cols += 1;
            }
        }
        let mut runs = CellRuns {
            len: 0,
            runs: [(0, 0); 25],
        };
        for c in first..end {
            let iz = self.cell_key[c] & axis_mask();
            runs.len = 0;
            for (lo, hi, stop) in &mut cursors[..n_cols] {
                while *lo < *stop && (self.cell_key[*lo] & axis_mask()) + 2 < iz {
                    *lo += 1;
                }
                *hi = (*hi).max(*lo);
                while *hi < *stop && (self.cell_key[*hi] & axis_mask()) <= iz + 2 {
                    *hi += 1;
                }
                if *lo < *hi {
                    runs.runs[runs.len] = (*lo as u32, *hi as u32);
                    runs.len += 1;
                }
            }
            f(c, &runs);
        }
    }
}

const fn axis_mask() -> u64 {
    (1u64 << AXIS_BITS) - 1
}

#[inline]
fn dist_sq(a: &[f32; 3], b: &[f32; 3]) -> f64 {
    let dx = f64::from(a[0]) - f64::from(b[0]);
    let dy = f64::from(a[1]) - f64::from(b[1]);
    let dz = f64::from(a[2]) - f64::from(b[2]);
    dx * dx + dy * dy + dz * dz
}

fn build_grid(xyz: &[[f32; 3]], subset: Option<&[u32]>, cell_m: f64) -> Result<Grid, ClusterError> {
    let n = subset.map_or(xyz.len(), <[u32]>::len);
    if n > u32::MAX as usize - 1 || xyz.len() > u32::MAX as usize {
        return Err(ClusterError::TooManyPoints(n.max(xyz.len())));
    }
    let index_at = |pos: usize| -> u32 { subset.map_or(pos as u32, |s| s[pos]) };
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for pos in 0..n {
        let i = index_at(pos);
        let p = xyz.get(i as usize).ok_or(ClusterError::IndexOutOfRange {
            index: i,
            len: xyz.len(),
        })?;
        for a in 0..3 {
            let v = f64::from(p[a]);
            if !v.is_finite() {
                return Err(ClusterError::NonFinitePoint { index: i });
            }
            lo[a] = lo[a].min(v);
            hi[a] = hi[a].max(v);
        }
    }
    let max_cells = (1u64 << AXIS_BITS) - 2 * CELL_MARGIN - 1;
    if n > 0 {
        let extent_m = (0..3).map(|a| hi[a] - lo[a]).fold(0.0, f64::max);
        if extent_m / cell_m >= max_cells as f64 {
            return Err(ClusterError::ExtentTooLarge {
                extent_m,
                cell_m,
                max_cells,
            });
        }
    }
    let inv = 1.0 / cell_m;
    let mut keyed: Vec<(u64, u32)> = (0..n)
        .into_par_iter()
        .map(|pos| {
            let p = &xyz[index_at(pos) as usize];
            let mut key = 0u64;
            for a in 0..3 {
                let c = ((f64::from(p[a]) - lo[a]) * inv).floor() as u64 + CELL_MARGIN;
                key = (key << AXIS_BITS) | c;
            }
            (key, pos as u32)
        })
        .collect();
    keyed.par_sort_unstable();

    let position: Vec<u32> = keyed.iter().map(|&(_, p)| p).collect();
    let point_index: Vec<u32> = position.iter().map(|&p| index_at(p as usize)).collect();
    let sorted_xyz: Vec<[f32; 3]> = point_index.iter().map(|&i| xyz[i as usize]).collect();
    let mut cell_key = Vec::new();
    let mut cell_start = Vec::new();
    for (k, &(key, _)) in keyed.iter().enumerate() {
        if cell_key.last() != Some(&key) {
            cell_key.push(key);
            cell_start.push(k as u32);
        }
    }
    cell_start.push(n as u32);
    let mut col_key = Vec::new();
    let mut col_start = Vec::new();
    for (c, &key) in cell_key.iter().enumerate() {
        let ck = key >> AXIS_BITS;
        if col_key.last() != Some(&ck) {
            col_key.push(ck);
            col_start.push(c as u32);
        }
    }
    col_start.push(cell_key.len() as u32);
    let columns = dense_columns(&col_key).map_or(ColumnIndex::Sorted(col_key), |(ny, table)| {
        ColumnIndex::Dense { ny, table }
    });
    Ok(Grid {
        xyz: sorted_xyz,
        point_index,
        position,
        cell_key,
        cell_start,
        col_start,
        columns,
    })
}

/// A dense column table `(ny, table)` when the padded bird's-eye-view extent is small enough.
fn dense_columns(col_key: &[u64]) -> Option<(u64, Vec<u32>)> {
    let max_ix = col_key.iter().map(|&k| k >> AXIS_BITS).max()?;
    let max_iy = col_key.iter().map(|&k| k & axis_mask()).max()?;
    // Cell coordinates start at CELL_MARGIN; pad 2 columns each side.
    let nx = max_ix - CELL_MARGIN + 5;
    let ny = max_iy - CELL_MARGIN + 5;
    if nx.checked_mul(ny)? > MAX_DENSE_COLUMNS {
        return None;
    }
    let mut table = vec![u32::MAX; (nx * ny) as usize];
    for (c, &k) in col_key.iter().enumerate() {
        let slot =
            ((k >> AXIS_BITS) + 2 - CELL_MARGIN) * ny + ((k & axis_mask()) + 2 - CELL_MARGIN);
        table[slot as usize] = c as u32;
    }
    Some((ny, table))
}

/// Clusters `xyz` (or the points `subset` names) with DBSCAN at `scale`: the result equals DBSCAN with
/// `params.eps_m` on the cloud scaled by `scale`, i.e. DBSCAN with `eps_m / scale` on the original
/// coordinates; the cloud is never copied or scaled.
///
/// The returned vectors are indexed by position in `subset` (or in `xyz` when `subset` is `None`).
/// See the module documentation for the exact semantics, the border rule and label canonicity.
pub fn dbscan(
    xyz: &[[f32; 3]],
    subset: Option<&[u32]>,
    params: &DbscanParams,
    scale: f32,
) -> Result<Clustering, ClusterError> {
    if !(params.eps_m.is_finite() && params.eps_m > 0.0) {
        return Err(ClusterError::InvalidEps(params.eps_m));
    }
    if params.min_points == 0 {
        return Err(ClusterError::InvalidMinPoints);
    }
    if !(scale.is_finite() && scale > 0.0) {
        return Err(ClusterError::InvalidScale(scale));
    }
    let eps = f64::from(params.eps_m) / f64::from(scale);
    let eps_sq = eps * eps;
    let cell_m = eps / 3f64.sqrt() * CELL_SHRINK;
    let grid = build_grid(xyz, subset, cell_m)?;
    let n = grid.xyz.len();
    let min_points = params.min_points;

    // Pass 1: core flags (sorted order). A cell's own points are all within eps of each other, so
    // the count starts at the cell's size and only the other cells' points are tested.
    let core: Vec<bool> = (0..grid.columns())
        .into_par_iter()
        .flat_map_iter(|col| {
            let mut flags = Vec::with_capacity(grid.column_points(col).len());
            grid.sweep_column(col, |c, runs| {
                let own = grid.cell_points(c);
                if own.len() >= min_points {
                    flags.extend(own.map(|_| true));
                    return;
                }
                for k in own.clone() {
                    let p = &grid.xyz[k];
                    let mut count = own.len();
                    'runs: for cells in runs.iter() {
                        let points = grid.cell_start[cells.start] as usize
                            ..grid.cell_start[cells.end] as usize;
                        for (q, j) in grid.xyz[points.clone()].iter().zip(points) {
                            if (j < own.start || j >= own.end) && dist_sq(p, q) <= eps_sq {
                                count += 1;
                                if count >= min_points {
                                    break 'runs;
                                }
                            }
                        }
                    }
                    flags.push(count >= min_points);
                }
            });
            flags
        })
        .collect();

    // Core points of each cell, contiguous per cell (CSR over cells).
    let mut core_start = Vec::with_capacity(grid.cells() + 1);
    let mut core_xyz = Vec::new();
    let mut core_index = Vec::new();
    for c in 0..grid.cells() {
        core_start.push(core_xyz.len() as u32);
        for k in grid.cell_points(c) {
            if core[k] {
                core_xyz.push(grid.xyz[k]);
                core_index.push(grid.point_index[k]);
            }
        }
    }
    core_start.push(core_xyz.len() as u32);
    let core_range = |c: usize| core_start[c] as usize..core_start[c + 1] as usize;

    // Pass 2: unite neighbouring cells that share a core-core pair within eps.
    let uf = AtomicUnionFind::new(grid.cells());
    (0..grid.columns()).into_par_iter().for_each(|col| {
        grid.sweep_column(col, |c, runs| {
            let mine = &core_xyz[core_range(c)];
            if mine.is_empty() {
                return;
            }
            for cells in runs.iter() {
                for other in cells.start.max(c + 1)..cells.end {
                    let theirs = &core_xyz[core_range(other)];
                    if theirs.is_empty() || uf.find(c as u32) == uf.find(other as u32) {
                        continue;
                    }
                    if mine
                        .iter()
                        .any(|p| theirs.iter().any(|q| dist_sq(p, q) <= eps_sq))
                    {
                        uf.union(c as u32, other as u32);
                    }
                }
            }
        });
    });
    let root: Vec<u32> = (0..grid.cells() as u32)
        .into_par_iter()
        .map(|c| uf.find(c))
        .collect();

    // Pass 3: component (a cell root) of every point; border points take their nearest core's.
    let component: Vec<u32> = (0..grid.columns())
        .into_par_iter()
        .flat_map_iter(|col| {
            let mut comps = Vec::with_capacity(grid.column_points(col).len());
            grid.sweep_column(col, |c, runs| {
                for k in grid.cell_points(c) {
                    if core[k] {
                        comps.push(root[c]);
                        continue;
                    }
                    let p = &grid.xyz[k];
                    let mut best: Option<(f64, u32, u32)> = None;
                    for cells in runs.iter() {
                        for other in cells {
                            let r = core_range(other);
                            for (q, &qi) in core_xyz[r.clone()].iter().zip(&core_index[r]) {
                                let d = dist_sq(p, q);
                                if d <= eps_sq && best.is_none_or(|(bd, bi, _)| (d, qi) < (bd, bi))
                                {
                                    best = Some((d, qi, root[other]));
                                }
                            }
                        }
                    }
                    comps.push(best.map_or(u32::MAX, |(_, _, r)| r));
                }
            });
            comps
        })
        .collect();

    // Pass 4: canonical labels, by the lowest cloud index in each cluster.
    let mut lowest = vec![u32::MAX; grid.cells()];
    for (k, &comp) in component.iter().enumerate() {
        if comp != u32::MAX {
            let slot = &mut lowest[comp as usize];
            *slot = (*slot).min(grid.point_index[k]);
        }
    }
    let mut order: Vec<(u32, u32)> = lowest
        .iter()
        .enumerate()
        .filter(|&(_, &low)| low != u32::MAX)
        .map(|(comp, &low)| (low, comp as u32))
        .collect();
    order.sort_unstable();
    let mut label_of_comp = vec![NOISE; grid.cells()];
    for (label, &(_, comp)) in order.iter().enumerate() {
        label_of_comp[comp as usize] = label as i32;
    }
    let mut labels = vec![NOISE; n];
    let mut core_out = vec![false; n];
    for k in 0..n {
        let pos = grid.position[k] as usize;
        core_out[pos] = core[k];
        if component[k] != u32::MAX {
            labels[pos] = label_of_comp[component[k] as usize];
        }
    }
    Ok(Clustering {
        labels,
        core: core_out,
        num_clusters: order.len(),
    })
}

#[cfg(test)]
mod tests;
