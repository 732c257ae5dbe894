//! Ground removal for fixed sensors: a per-site ground model learned from many frames.
//!
//! A roadside LiDAR sees the same ground forever, so instead of fitting the ground anew in every frame
//! (as Patchwork++ or Autoware's scan_ground_filter do for moving vehicles) the site learns a BEV
//! height grid:
//!
//! ```text
//!  frame points ─► per cell: low percentile z, spread ─► update cell height (fast down, slow up,
//!                                                        only from flat observations)
//!  model ─► smoothness check (cells far above the lower quartile of their neighbourhood, within 4
//!           and within 15 cells, are not ground: parked cars, shelters, a lane of queued roofs)
//!           ─► holes filled from neighbours, then from a robust plane fit
//!  point is ground  ⇔  z − ground(x, y) < ground_tolerance_m   (bilinear interpolation of the grid)
//! island cells: observed cells with too few observed cells around them, higher than their nearest
//!   observed cells by more than the road's slope allows (the flat top of a hedge, a roof, a
//!   gantry seen where no ground is): still ground for classification, but no vehicle stands there
//! ```
//!
//! No height threshold is tied to a known ground plane: the only heights are relative to the learned
//! surface. Before a model has seen enough frames, the same estimate from the current frame alone is
//! used (the per-frame fallback).

use serde::{Deserialize, Serialize};

use crate::params::{ParamError, at_least, in_range_open_min, positive};
use crate::stats::{lower_quartile_floor_rank_f32, quantile_nearest_rank_sorted_f32};

/// Parameters of the ground model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GroundParams {
    /// Side of a BEV cell, metres.
    pub cell_m: f32,
    /// Half side of the square region the grid covers around the site origin, metres.
    pub half_extent_m: f32,
    /// Per-frame observation of a cell: this quantile of its points' z (0..1).
    pub low_quantile: f32,
    /// A cell observation counts as flat when the 90th minus the 10th z percentile is below this, metres.
    pub flat_spread_m: f32,
    /// Fewest points in a cell for an observation.
    pub min_cell_points: u32,
    /// Weight of an observation below the current estimate (fast descent), 0..1.
    pub alpha_down: f32,
    /// Weight of a flat observation above the current estimate (slow rise), 0..1.
    pub alpha_up: f32,
    /// Neighbourhood radius of the smoothness check, cells.
    pub smooth_radius_cells: u32,
    /// Radius of the wide smoothness check, cells (0: none): a cell is also judged against the
    /// lower quartile of this larger neighbourhood, so that a patch wider than the narrow
    /// neighbourhood whose ground is never seen (a lane of queued buses, the roofs that pass
    /// where a tilted sensor's beams never reach the road) is not taken for ground.
    pub smooth_wide_radius_cells: u32,
    /// A cell higher than its neighbourhood's lower quartile by more than this plus `max_slope`
    /// times half the neighbourhood's radius is not ground, metres.
    pub smooth_step_m: f32,
    /// Largest road slope the smoothness check tolerates (rise over run).
    pub max_slope: f32,
    /// Islands: an observed cell with fewer than this many other observed cells within
    /// `smooth_radius_cells` is judged against its nearest observed cells (at least this many)
    /// instead, and is an island when higher than their lower quartile by more than
    /// `smooth_step_m` plus `max_slope` times their median distance (no vehicle stands on it:
    /// [`GroundModel::is_island`]); 0: no islands.
    pub island_neighbours: u32,
    /// How far the island test looks for a cell's nearest observed cells, metres; a cell with none
    /// that near is no island (no evidence).
    pub island_search_m: f32,
    /// A point is ground when it lies less than this above the learned surface, metres.
    pub ground_tolerance_m: f32,
    /// Frames before the learned model replaces the per-frame fallback.
    pub min_frames: u32,
    /// Once learned, the classification surface is rebuilt from the running heights every this many
    /// frames (the ground changes slowly; rebuilding is the model's most expensive step).
    pub surface_every_frames: u32,
}

impl Default for GroundParams {
    fn default() -> Self {
        Self {
            cell_m: 1.0,
            half_extent_m: 80.0,
            low_quantile: 0.05,
            flat_spread_m: 0.25,
            min_cell_points: 3,
            alpha_down: 0.5,
            alpha_up: 0.02,
            smooth_radius_cells: 4,
            smooth_wide_radius_cells: 15,
            smooth_step_m: 0.2,
            max_slope: 0.08,
            island_neighbours: 8,
            island_search_m: 30.0,
            ground_tolerance_m: 0.2,
            min_frames: 10,
            surface_every_frames: 10,
        }
    }
}

/// Invalid ground parameters (the crate-wide [`ParamError`]; kept under this name for callers).
pub type GroundParamsError = ParamError;

impl GroundParams {
    /// Checks ranges; the error names the key, its value and the allowed range.
    pub fn validate(&self) -> Result<(), ParamError> {
        positive("cell_m", f64::from(self.cell_m))?;
        positive("half_extent_m", f64::from(self.half_extent_m))?;
        positive("flat_spread_m", f64::from(self.flat_spread_m))?;
        positive("smooth_step_m", f64::from(self.smooth_step_m))?;
        positive("ground_tolerance_m", f64::from(self.ground_tolerance_m))?;
        positive("island_search_m", f64::from(self.island_search_m))?;
        in_range_open_min("low_quantile", f64::from(self.low_quantile), 0.0, 1.0)?;
        in_range_open_min("alpha_down", f64::from(self.alpha_down), 0.0, 1.0)?;
        in_range_open_min("alpha_up", f64::from(self.alpha_up), 0.0, 1.0)?;
        if !(0.0..1.0).contains(&self.max_slope) {
            return Err(ParamError::new("max_slope", self.max_slope, "in [0, 1)"));
        }
        // The surface rebuild runs every `surface_every_frames` frames: 0 has no meaning (the
        // model used to clamp it to 1 silently).
        at_least(
            "surface_every_frames",
            u64::from(self.surface_every_frames),
            1,
        )?;
        let cells = 2.0 * self.half_extent_m / self.cell_m;
        if cells > 4096.0 {
            return Err(ParamError::new(
                "cell_m",
                self.cell_m,
                "large enough for 2 half_extent_m / cell_m <= 4096 cells per side",
            ));
        }
        Ok(())
    }
}

/// One cell's per-frame observation.
#[derive(Debug, Clone, Copy)]
struct CellObs {
    low_z: f32,
    spread: f32,
}

/// A learned BEV ground height grid for one site (site frame, z up).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct GroundModel {
    params: GroundParams,
    side: usize,
    /// Raw running height per cell (NaN = never observed; `null` in JSON).
    #[serde(with = "nan_as_null")]
    raw_z: Vec<f32>,
    /// Frames integrated so far.
    frames: u32,
    /// The surface used for classification (raw heights after the smoothness check and hole filling).
    #[serde(skip)]
    surface: Vec<f32>,
    /// Island cells of the raw heights (see [`GroundParams::island_neighbours`]), rebuilt with the
    /// surface.
    #[serde(skip)]
    islands: Vec<bool>,
}

impl GroundModel {
    /// An empty model; the parameters are validated first.
    pub fn new(params: GroundParams) -> Result<Self, GroundParamsError> {
        params.validate()?;
        let side = (2.0 * params.half_extent_m / params.cell_m).ceil() as usize;
        Ok(Self {
            params,
            side,
            raw_z: vec![f32::NAN; side * side],
            frames: 0,
            surface: Vec::new(),
            islands: Vec::new(),
        })
    }

    /// The parameters.
    pub fn params(&self) -> &GroundParams {
        &self.params
    }

    /// Frames integrated so far.
    pub fn frames(&self) -> u32 {
        self.frames
    }

    /// True once enough frames were integrated for the model to replace the per-frame fallback.
    pub fn is_learned(&self) -> bool {
        self.frames >= self.params.min_frames
    }

    fn cell_of(&self, x: f32, y: f32) -> Option<usize> {
        let h = self.params.half_extent_m;
        let cx = ((x + h) / self.params.cell_m).floor();
        let cy = ((y + h) / self.params.cell_m).floor();
        if cx < 0.0
            || cy < 0.0
            || cx >= self.side as f32
            || cy >= self.side as f32
            || !cx.is_finite()
            || !cy.is_finite()
        {
            return None;
        }
        Some(cy as usize * self.side + cx as usize)
    }

    /// Per-cell observations of one frame (site-frame points).
    fn observe(&self, points: &[[f32; 3]]) -> Vec<Option<CellObs>> {
        let n_cells = self.side * self.side;
        // Counting sort of the points' z by cell.
        let mut counts = vec![0_u32; n_cells + 1];
        let cells: Vec<Option<usize>> = points.iter().map(|p| self.cell_of(p[0], p[1])).collect();
        for c in cells.iter().flatten() {
            counts[*c + 1] += 1;
        }
        for i in 0..n_cells {
            counts[i + 1] += counts[i];
        }
        let mut fill = counts.clone();
        let mut zs = vec![0.0_f32; counts[n_cells] as usize];
        for (p, c) in points.iter().zip(&cells) {
            if let Some(c) = *c {
                zs[fill[c] as usize] = p[2];
                fill[c] += 1;
            }
        }
        let q = self.params.low_quantile;
        (0..n_cells)
            .map(|c| {
                let s = &mut zs[counts[c] as usize..counts[c + 1] as usize];
                if (s.len() as u32) < self.params.min_cell_points
                    || s.iter().any(|z| !z.is_finite())
                {
                    return None;
                }
                s.sort_unstable_by(f32::total_cmp);
                let at = |f: f32| quantile_nearest_rank_sorted_f32(s, f);
                Some(CellObs {
                    low_z: at(q)?,
                    spread: at(0.9)? - at(0.1)?,
                })
            })
            .collect()
    }

    /// Integrates one frame of site-frame points into the model and refreshes the surface.
    pub fn update(&mut self, points: &[[f32; 3]]) {
        let obs = self.observe(points);
        for (z, o) in self.raw_z.iter_mut().zip(obs) {
            let Some(o) = o else { continue };
            if z.is_nan() {
                // A cell's first height comes only from a flat observation: a cell first seen under
                // a vehicle (or at a wall's foot) stays unknown and is filled from its neighbours.
                if o.spread < self.params.flat_spread_m {
                    *z = o.low_z;
                }
            } else if o.low_z < *z {
                *z += self.params.alpha_down * (o.low_z - *z);
            } else if o.spread < self.params.flat_spread_m {
                *z += self.params.alpha_up * (o.low_z - *z);
            }
        }
        self.frames += 1;
        let every = self.params.surface_every_frames.max(1);
        if self.surface.is_empty()
            || self.frames <= self.params.min_frames
            || self.frames.is_multiple_of(every)
        {
            self.surface = self.build_surface(&self.raw_z);
            self.islands = self.find_islands(&self.raw_z);
        }
    }

    /// Builds a single-frame model (the per-frame fallback) from one frame.
    pub fn from_single_frame(
        params: GroundParams,
        points: &[[f32; 3]],
    ) -> Result<Self, GroundParamsError> {
        let mut m = Self::new(params)?;
        m.update(points);
        Ok(m)
    }

    /// Smoothness check, hole filling and plane fallback on raw heights.
    fn build_surface(&self, raw: &[f32]) -> Vec<f32> {
        let side = self.side;
        let r = self.params.smooth_radius_cells as usize;
        let cell = self.params.cell_m;
        // The neighbourhood of a cell: the cells within `r` of it on the grid, row by row.
        let rows = |c: usize| window(c, r, side);
        let mut valid: Vec<f32> = raw.to_vec();
        // Reject cells far above their neighbourhood's lower quartile (objects that never moved),
        // in the narrow neighbourhood and in the wide one.
        self.reject_above_neighbourhood(raw, r, &mut valid);
        let wide = self.params.smooth_wide_radius_cells as usize;
        if wide > r {
            self.reject_above_neighbourhood(raw, wide, &mut valid);
        }
        // Plane fallback for cells no valid neighbour reaches.
        let plane = fit_plane(&valid, side, cell, self.params.half_extent_m);
        let reached = window_reduce(
            &valid
                .iter()
                .map(|z| u32::from(!z.is_nan()))
                .collect::<Vec<_>>(),
            side,
            r,
            |a, b| a + b,
        );
        // Fill holes by the mean of valid cells within the radius, else the plane.
        let mut out = valid.clone();
        for cy in 0..side {
            for cx in 0..side {
                let i = cy * side + cx;
                if !valid[i].is_nan() {
                    continue;
                }
                out[i] = if reached[i] > 0 {
                    // Row by row; a rejected or unseen cell adds -0.0, the exact identity of an
                    // f32 sum, so the loop has no branch.
                    let mut sum = 0.0_f32;
                    for y in rows(cy) {
                        for &v in &valid[y * side + rows(cx).start..y * side + rows(cx).end] {
                            sum += if v.is_nan() { -0.0 } else { v };
                        }
                    }
                    sum / reached[i] as f32
                } else {
                    let (x, y) = self.cell_centre(cx, cy);
                    plane.map_or(0.0, |[a, b, c]| a * x + b * y + c)
                };
            }
        }
        out
    }

    /// Marks in `valid` (as NaN) the observed cells of `raw` higher than the lower quartile of
    /// their neighbourhood within `r` cells by more than `smooth_step_m` plus `max_slope` times
    /// half the radius (a uniform slope at `max_slope` stays within that).
    fn reject_above_neighbourhood(&self, raw: &[f32], r: usize, valid: &mut [f32]) {
        let side = self.side;
        let cell = self.params.cell_m;
        let rows = |c: usize| window(c, r, side);
        let allowed = self.params.smooth_step_m + self.params.max_slope * 0.5 * (r as f32) * cell;
        // A cell within `allowed` of its neighbourhood's lowest height is within it of any higher
        // reference (rounding is monotonic): most cells skip the selection below.
        let lowest = window_reduce(
            &raw.iter()
                .map(|&z| if z.is_nan() { f32::INFINITY } else { z })
                .collect::<Vec<_>>(),
            side,
            r,
            f32::min,
        );
        let mut neigh = Vec::with_capacity((2 * r + 1).min(side).pow(2));
        for cy in 0..side {
            for cx in 0..side {
                let z = raw[cy * side + cx];
                // Unobserved, rejected already (by a pass at another radius), or near the lowest.
                if z.is_nan()
                    || valid[cy * side + cx].is_nan()
                    || z - lowest[cy * side + cx] <= allowed
                {
                    continue;
                }
                neigh.clear();
                for y in rows(cy) {
                    neigh.extend(
                        raw[y * side + rows(cx).start..y * side + rows(cx).end]
                            .iter()
                            .filter(|v| !v.is_nan()),
                    );
                }
                // The low quarter of the neighbourhood: robust to objects covering up to three
                // quarters of its observed cells.
                let Some(ref_z) = lower_quartile_floor_rank_f32(&mut neigh) else {
                    continue;
                };
                if z - ref_z > allowed {
                    valid[cy * side + cx] = f32::NAN;
                }
            }
        }
    }

    /// The island cells of `raw` (see [`GroundParams::island_neighbours`]).
    fn find_islands(&self, raw: &[f32]) -> Vec<bool> {
        let k = self.params.island_neighbours as usize;
        let mut islands = vec![false; raw.len()];
        if k == 0 {
            return islands;
        }
        let side = self.side;
        let cell = self.params.cell_m;
        let support = window_reduce(
            &raw.iter()
                .map(|z| u32::from(!z.is_nan()))
                .collect::<Vec<_>>(),
            side,
            self.params.smooth_radius_cells as usize,
            |a, b| a + b,
        );
        let reach = (self.params.island_search_m / cell).floor() as usize;
        let mut near: Vec<(f32, f32)> = Vec::new();
        for (i, island) in islands.iter_mut().enumerate() {
            // `support` counts the cell itself.
            if raw[i].is_nan() || (support[i] as usize) > k {
                continue;
            }
            nearest_observed(raw, side, (i % side, i / side), k, reach, &mut near);
            if near.is_empty() {
                continue;
            }
            let mut dist: Vec<f32> = near.iter().map(|&(d, _)| d).collect();
            let mut z: Vec<f32> = near.iter().map(|&(_, z)| z).collect();
            dist.sort_unstable_by(f32::total_cmp);
            let median_m = dist[(dist.len() - 1) / 2] * cell;
            let Some(ref_z) = lower_quartile_floor_rank_f32(&mut z) else {
                continue;
            };
            *island = raw[i] - ref_z > self.params.smooth_step_m + self.params.max_slope * median_m;
        }
        islands
    }

    /// Whether the cell under a site-frame BEV position is an island: an observed flat patch
    /// higher than the observed ground around it by more than the road's slope allows, with too
    /// little observed around it to be judged by its neighbourhood (see
    /// [`GroundParams::island_neighbours`]). No vehicle stands there. False outside the grid.
    pub fn is_island(&self, x: f32, y: f32) -> bool {
        self.cell_of(x, y)
            .and_then(|c| self.islands.get(c).copied())
            .unwrap_or(false)
    }

    /// Whether an island cell's centre lies in the BEV rectangle `[min, max]` (site frame).
    pub fn island_within(&self, min: [f32; 2], max: [f32; 2]) -> bool {
        if self.islands.is_empty() || !(min[0] <= max[0] && min[1] <= max[1]) {
            return false;
        }
        let h = self.params.half_extent_m;
        let c = self.params.cell_m;
        let last = self.side as f32 - 1.0;
        // Cells whose centre (k + 0.5) c - h is in [lo, hi].
        let range = |lo: f32, hi: f32| {
            let a = ((lo + h) / c - 0.5).ceil().clamp(0.0, last + 1.0) as usize;
            let b = ((hi + h) / c - 0.5).floor().clamp(-1.0, last) as i64;
            (a, b)
        };
        let (x0, x1) = range(min[0], max[0]);
        let (y0, y1) = range(min[1], max[1]);
        (y0 as i64..=y1)
            .any(|y| (x0 as i64..=x1).any(|x| self.islands[y as usize * self.side + x as usize]))
    }

    fn cell_centre(&self, cx: usize, cy: usize) -> (f32, f32) {
        let h = self.params.half_extent_m;
        let c = self.params.cell_m;
        ((cx as f32 + 0.5) * c - h, (cy as f32 + 0.5) * c - h)
    }

    /// Ground height at a site-frame BEV position, bilinear between cell centres; `None` outside the
    /// grid or before any frame was integrated.
    pub fn height_at(&self, x: f32, y: f32) -> Option<f32> {
        if self.surface.is_empty() {
            return None;
        }
        let h = self.params.half_extent_m;
        let c = self.params.cell_m;
        let fx = (x + h) / c - 0.5;
        let fy = (y + h) / c - 0.5;
        let max = (self.side - 1) as f32;
        if !(fx.is_finite() && fy.is_finite())
            || fx < -0.5
            || fy < -0.5
            || fx > max + 0.5
            || fy > max + 0.5
        {
            return None;
        }
        let fx = fx.clamp(0.0, max);
        let fy = fy.clamp(0.0, max);
        let (x0, y0) = (fx.floor() as usize, fy.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(self.side - 1), (y0 + 1).min(self.side - 1));
        let (tx, ty) = (fx - x0 as f32, fy - y0 as f32);
        let s = |x: usize, y: usize| self.surface[y * self.side + x];
        let a = s(x0, y0) * (1.0 - tx) + s(x1, y0) * tx;
        let b = s(x0, y1) * (1.0 - tx) + s(x1, y1) * tx;
        Some(a * (1.0 - ty) + b * ty)
    }

    /// Flags ground points (true = ground). Points outside the grid are not ground (kept).
    pub fn classify(&self, points: &[[f32; 3]]) -> Vec<bool> {
        let tol = self.params.ground_tolerance_m;
        points
            .iter()
            .map(|p| self.height_at(p[0], p[1]).is_some_and(|g| p[2] - g < tol))
            .collect()
    }

    /// Serialises the model (parameters and raw heights) to JSON.
    pub fn to_json(&self) -> Result<String, serde_json::Error> {
        serde_json::to_string(self)
    }

    /// Loads a model saved by [`GroundModel::to_json`]; the surface is rebuilt.
    pub fn from_json(text: &str) -> Result<Self, serde_json::Error> {
        let mut m: Self = serde_json::from_str(text)?;
        if m.raw_z.len() != m.side * m.side {
            return Err(serde::de::Error::custom(format!(
                "ground model has {} cells for a {} x {} grid",
                m.raw_z.len(),
                m.side,
                m.side
            )));
        }
        m.surface = m.build_surface(&m.raw_z);
        m.islands = m.find_islands(&m.raw_z);
        Ok(m)
    }
}

/// Serialises NaN cells as JSON `null` (JSON has no NaN).
mod nan_as_null {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(v: &[f32], s: S) -> Result<S::Ok, S::Error> {
        let opt: Vec<Option<f32>> = v.iter().map(|z| (!z.is_nan()).then_some(*z)).collect();
        opt.serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f32>, D::Error> {
        let opt = Vec::<Option<f32>>::deserialize(d)?;
        Ok(opt.into_iter().map(|z| z.unwrap_or(f32::NAN)).collect())
    }
}

/// The cells within `r` of cell `c` along one axis of a grid of `side` cells (clipped at the edges).
fn window(c: usize, r: usize, side: usize) -> std::ops::Range<usize> {
    c.saturating_sub(r)..(c + r + 1).min(side)
}

/// `f` folded over the cells within `r` of each cell of a `side` x `side` grid ([`window`] along
/// each axis): along the rows, then along the columns. `f` must be associative and commutative (a
/// minimum, a count), so the result is that of a direct fold over each neighbourhood.
fn window_reduce<T: Copy>(grid: &[T], side: usize, r: usize, f: impl Fn(T, T) -> T) -> Vec<T> {
    let fold = |cells: &mut dyn Iterator<Item = T>| {
        let first = cells.next().expect("a neighbourhood holds its own cell");
        cells.fold(first, &f)
    };
    let along_rows: Vec<T> = grid
        .chunks_exact(side)
        .flat_map(|row| (0..side).map(move |x| (row, x)))
        .map(|(row, x)| fold(&mut row[window(x, r, side)].iter().copied()))
        .collect();
    (0..side * side)
        .map(|i| {
            let (y, x) = (i / side, i % side);
            fold(&mut window(y, r, side).map(|y| along_rows[y * side + x]))
        })
        .collect()
}

/// The observed cells of `raw` nearest to cell `at` other than itself, as (distance in cells,
/// height): every cell within the distance of the `k`-th nearest (so ties at that distance are all
/// in, and the set does not depend on the search order), or all found within `reach` cells (Chebyshev)
/// when fewer. `out` is cleared first.
fn nearest_observed(
    raw: &[f32],
    side: usize,
    at: (usize, usize),
    k: usize,
    reach: usize,
    out: &mut Vec<(f32, f32)>,
) {
    out.clear();
    let (cx, cy) = (at.0 as i64, at.1 as i64);
    let n = side as i64;
    let mut kth = f32::INFINITY;
    for ring in 1..=reach as i64 {
        // Every cell within Euclidean `kth` is within Chebyshev `kth`: once the rings passed it,
        // no nearer cell is left.
        if ring as f32 > kth {
            break;
        }
        for y in cy - ring..=cy + ring {
            if !(0..n).contains(&y) {
                continue;
            }
            let edge = y == cy - ring || y == cy + ring;
            let step = if edge { 1 } else { 2 * ring as usize };
            for x in (cx - ring..=cx + ring).step_by(step) {
                if !(0..n).contains(&x) {
                    continue;
                }
                let z = raw[(y * n + x) as usize];
                if !z.is_nan() {
                    let d = (((x - cx).pow(2) + (y - cy).pow(2)) as f32).sqrt();
                    out.push((d, z));
                }
            }
        }
        if out.len() >= k {
            let mut d: Vec<f32> = out.iter().map(|p| p.0).collect();
            let (_, &mut v, _) = d.select_nth_unstable_by(k - 1, f32::total_cmp);
            kth = v;
        }
    }
    if out.len() >= k {
        out.retain(|p| p.0 <= kth);
    }
}
/// Least-squares plane z = a x + b y + c through the valid cell heights, `None` with fewer than 3.
fn fit_plane(z: &[f32], side: usize, cell: f32, half: f32) -> Option<[f32; 3]> {
    let mut ata = nalgebra::Matrix3::<f64>::zeros();
    let mut atb = nalgebra::Vector3::<f64>::zeros();
    let mut n = 0;
    for cy in 0..side {
        for cx in 0..side {
            let v = z[cy * side + cx];
            if v.is_nan() {
                continue;
            }
            let x = f64::from((cx as f32 + 0.5) * cell - half);
            let y = f64::from((cy as f32 + 0.5) * cell - half);
            let row = nalgebra::Vector3::new(x, y, 1.0);
            ata += row * row.transpose();
            atb += row * f64::from(v);
            n += 1;
        }
    }
    if n < 3 {
        return None;
    }
    let s = ata.lu().solve(&atb)?;
    Some([s.x as f32, s.y as f32, s.z as f32])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deterministic pseudo-random in [0, 1) (tests only; no RNG dependency needed).
    fn lcg(state: &mut u64) -> f32 {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*state >> 40) as f32) / (1u64 << 24) as f32
    }

    const SEED: u64 = 0x5EED_6A0D;

    /// A gently sloped road (z = 0.02 x - 0.5), a parked car (never moves) and a car moving over
    /// the frames.
    fn frame(k: usize, rng: &mut u64) -> (Vec<[f32; 3]>, Vec<bool>) {
        let ground = |x: f32, _y: f32| 0.02 * x - 0.5;
        let mut pts = Vec::new();
        let mut is_ground = Vec::new();
        for _ in 0..20_000 {
            let x = lcg(rng) * 60.0 - 30.0;
            let y = lcg(rng) * 60.0 - 30.0;
            let in_parked = (5.0..9.5).contains(&x) && (2.0..4.0).contains(&y);
            let moving_x = -20.0 + k as f32 * 1.5;
            let in_moving = (moving_x..moving_x + 4.5).contains(&x) && (-4.0..-2.0).contains(&y);
            if in_parked || in_moving {
                continue; // occluded ground under a car
            }
            pts.push([x, y, ground(x, y) + (lcg(rng) - 0.5) * 0.04]);
            is_ground.push(true);
        }
        for (x0, y0) in [(5.0_f32, 2.0_f32), (-20.0 + k as f32 * 1.5, -4.0)] {
            for _ in 0..600 {
                let x = x0 + lcg(rng) * 4.5;
                let y = y0 + lcg(rng) * 2.0;
                let z = ground(x, y) + 0.3 + lcg(rng) * 1.2;
                pts.push([x, y, z]);
                is_ground.push(false);
            }
        }
        (pts, is_ground)
    }

    #[test]
    fn learned_model_separates_ground_from_parked_and_moving_cars() {
        let mut rng = SEED;
        let params = GroundParams {
            half_extent_m: 40.0,
            ..GroundParams::default()
        };
        let mut model = GroundModel::new(params).unwrap();
        for k in 0..20 {
            let (pts, _) = frame(k, &mut rng);
            model.update(&pts);
        }
        assert!(model.is_learned());
        let (pts, truth) = frame(7, &mut rng);
        let flags = model.classify(&pts);
        let (mut tp, mut fp, mut fneg, mut kept_obj, mut n_obj) = (0, 0, 0, 0, 0);
        for (&f, &t) in flags.iter().zip(&truth) {
            match (f, t) {
                (true, true) => tp += 1,
                (true, false) => fp += 1,
                (false, true) => fneg += 1,
                _ => {}
            }
            if !t {
                n_obj += 1;
                kept_obj += usize::from(!f);
            }
        }
        let precision = tp as f64 / (tp + fp) as f64;
        let recall = tp as f64 / (tp + fneg) as f64;
        assert!(precision > 0.999, "precision {precision}");
        assert!(recall > 0.99, "recall {recall}");
        assert_eq!(
            kept_obj, n_obj,
            "every car point (>= 0.3 m above the road) survives"
        );
        // The parked car's cells are not taken as ground: the surface follows the slope beneath it.
        let g = model.height_at(7.0, 3.0).unwrap();
        assert!(
            (g - (0.02 * 7.0 - 0.5)).abs() < 0.1,
            "ground under parked car {g}"
        );
    }

    #[test]
    fn single_frame_fallback_works_and_model_round_trips_json() {
        let mut rng = SEED ^ 1;
        let (pts, truth) = frame(0, &mut rng);
        let params = GroundParams {
            half_extent_m: 40.0,
            ..GroundParams::default()
        };
        let m = GroundModel::from_single_frame(params, &pts).unwrap();
        assert!(!m.is_learned());
        let flags = m.classify(&pts);
        let wrong = flags.iter().zip(&truth).filter(|(f, t)| f != t).count();
        assert!(
            (wrong as f64) < 0.01 * pts.len() as f64,
            "{wrong} wrong of {}",
            pts.len()
        );
        let back = GroundModel::from_json(&m.to_json().unwrap()).unwrap();
        assert_eq!(back.classify(&pts), flags);
    }

    #[test]
    fn invalid_params_name_the_key() {
        let e = GroundModel::new(GroundParams {
            alpha_up: 0.0,
            ..GroundParams::default()
        })
        .unwrap_err();
        assert_eq!(e.key, "alpha_up");
        let e = GroundModel::new(GroundParams {
            cell_m: 0.01,
            ..GroundParams::default()
        })
        .unwrap_err();
        assert_eq!(e.key, "cell_m");
        let e = GroundParams {
            max_slope: 1.5,
            ..GroundParams::default()
        }
        .validate()
        .unwrap_err();
        assert!(e.to_string().contains("max_slope"), "{e}");
    }

    #[test]
    fn points_outside_the_grid_are_kept_and_nan_never_panics() {
        let m =
            GroundModel::from_single_frame(GroundParams::default(), &[[0.0, 0.0, 0.0]; 5]).unwrap();
        assert_eq!(
            m.classify(&[[500.0, 0.0, 0.0], [f32::NAN, 0.0, 0.0]]),
            vec![false, false]
        );
    }

    /// Ground rings as a pole-mounted LiDAR sees them far out (a ring of cells every 3 m of range,
    /// on an 8 % slope), with one flat 3-cell patch 2.5 m above the road where no ring reaches:
    /// the patch is an island, the sparse rings on the slope are not, and with the test off
    /// nothing is.
    #[test]
    fn a_flat_patch_above_the_ground_around_it_is_an_island_but_sparse_rings_are_not() {
        let params = GroundParams {
            half_extent_m: 40.0,
            ..GroundParams::default()
        };
        let road = |x: f32| 0.08 * x - 1.0;
        let mut pts = Vec::new();
        for ring in 0..20 {
            let x = -30.0 + 3.0 * ring as f32 + 0.5;
            for yi in -35..35 {
                let y = yi as f32 + 0.5;
                // Nothing seen in x [5, 20), y [0, 20): behind the patch.
                if (5.0..20.0).contains(&x) && (0.0..20.0).contains(&y) {
                    continue;
                }
                for k in 0..4 {
                    pts.push([x + 0.1 * k as f32, y, road(x)]);
                }
            }
        }
        let patch = [(12.5_f32, 10.5_f32), (13.5, 10.5), (14.5, 10.5)];
        for &(x, y) in &patch {
            for k in 0..4 {
                pts.push([x + 0.1 * k as f32, y, road(x) + 2.5]);
            }
        }
        let on = GroundModel::from_single_frame(params.clone(), &pts).unwrap();
        let off = GroundModel::from_single_frame(
            GroundParams {
                island_neighbours: 0,
                ..params
            },
            &pts,
        )
        .unwrap();
        for &(x, y) in &patch {
            assert!(on.is_island(x, y), "({x}, {y})");
            assert!(!off.is_island(x, y));
        }
        let mut rings = 0;
        for ring in 0..20 {
            for yi in -35..35 {
                let (x, y) = (-30.0 + 3.0 * ring as f32 + 0.5, yi as f32 + 0.5);
                if !((5.0..20.0).contains(&x) && (0.0..20.0).contains(&y)) {
                    rings += usize::from(on.is_island(x, y));
                }
            }
        }
        assert_eq!(rings, 0, "no ring cell is an island");
        assert!(on.island_within([12.0, 10.0], [13.0, 11.0]));
        assert!(on.island_within([10.0, 8.0], [20.0, 12.0]));
        assert!(
            !on.island_within([10.0, 12.0], [20.0, 15.0]),
            "beside the patch"
        );
        assert!(!off.island_within([10.0, 8.0], [20.0, 12.0]));
        // The islands survive a save and a load.
        let back = GroundModel::from_json(&on.to_json().unwrap()).unwrap();
        assert!(back.is_island(13.5, 10.5));
        assert!(!on.is_island(500.0, 0.0), "outside the grid");
    }

    /// The surface the direct way: every cell's whole neighbourhood gathered and selected, every
    /// hole's averaged (the order of the sums as in `build_surface`).
    fn reference_surface(m: &GroundModel, raw: &[f32]) -> Vec<f32> {
        let side = m.side as i64;
        let r = i64::from(m.params.smooth_radius_cells);
        let neighbours = |grid: &[f32], cx: i64, cy: i64, r: i64| -> Vec<f32> {
            let mut out = Vec::new();
            for y in cy - r..=cy + r {
                for x in cx - r..=cx + r {
                    if (0..side).contains(&x) && (0..side).contains(&y) {
                        let v = grid[(y * side + x) as usize];
                        if !v.is_nan() {
                            out.push(v);
                        }
                    }
                }
            }
            out
        };
        let mut valid = raw.to_vec();
        let wide = i64::from(m.params.smooth_wide_radius_cells);
        let radii = if wide > r { vec![r, wide] } else { vec![r] };
        for radius in radii {
            let allowed = m.params.smooth_step_m
                + m.params.max_slope * 0.5 * (radius as f32) * m.params.cell_m;
            for cy in 0..side {
                for cx in 0..side {
                    let z = raw[(cy * side + cx) as usize];
                    if z.is_nan() {
                        continue;
                    }
                    let mut n = neighbours(raw, cx, cy, radius);
                    n.sort_by(f32::total_cmp);
                    if z - n[(n.len() - 1) / 4] > allowed {
                        valid[(cy * side + cx) as usize] = f32::NAN;
                    }
                }
            }
        }
        let plane = fit_plane(&valid, m.side, m.params.cell_m, m.params.half_extent_m);
        let mut out = valid.clone();
        for cy in 0..side {
            for cx in 0..side {
                let i = (cy * side + cx) as usize;
                if valid[i].is_nan() {
                    let n = neighbours(&valid, cx, cy, r);
                    out[i] = if n.is_empty() {
                        let (x, y) = m.cell_centre(cx as usize, cy as usize);
                        plane.map_or(0.0, |[a, b, c]| a * x + b * y + c)
                    } else {
                        n.iter().sum::<f32>() / n.len() as f32
                    };
                }
            }
        }
        out
    }

    /// A road at z = 0.03 x whose west part (a 12 x 10 m patch) is never seen, only the roofs
    /// (3 m up) of the buses queued or passing there, observed road around it.
    fn queued_roofs() -> (GroundModel, Vec<f32>, impl Fn(f32, f32) -> bool) {
        let m = GroundModel::new(GroundParams {
            half_extent_m: 20.0,
            ..GroundParams::default()
        })
        .unwrap();
        let in_patch = |x: f32, y: f32| (-14.0..-2.0).contains(&x) && (-5.0..5.0).contains(&y);
        let raw = (0..m.side * m.side)
            .map(|i| {
                let (x, y) = m.cell_centre(i % m.side, i / m.side);
                0.03 * x + if in_patch(x, y) { 3.0 } else { 0.0 }
            })
            .collect();
        (m, raw, in_patch)
    }

    #[test]
    fn a_patch_of_roofs_wider_than_the_narrow_neighbourhood_is_not_ground() {
        let (m, raw, in_patch) = queued_roofs();
        let off = GroundModel::new(GroundParams {
            smooth_wide_radius_cells: 0,
            ..m.params.clone()
        })
        .unwrap();
        // Judged at 4 cells only, the patch's inner cells see roofs around them and stay ground.
        let err = |surface: &[f32]| -> f32 {
            (0..m.side * m.side)
                .filter(|&i| {
                    let (x, y) = m.cell_centre(i % m.side, i / m.side);
                    in_patch(x, y)
                })
                .map(|i| {
                    let (x, _) = m.cell_centre(i % m.side, i / m.side);
                    (surface[i] - 0.03 * x).abs()
                })
                .fold(0.0, f32::max)
        };
        assert!(err(&off.build_surface(&raw)) > 2.5);
        // The wide check rejects them, and the holes are filled from the road around (its mean
        // within 4 cells, off by the slope over the one-sided offset at the patch's edge).
        let on = m.build_surface(&raw);
        assert!(err(&on) < 0.15, "{}", err(&on));
        // The road stays as observed.
        for (i, (&r, &s)) in raw.iter().zip(&on).enumerate() {
            let (x, y) = m.cell_centre(i % m.side, i / m.side);
            if !in_patch(x, y) {
                assert_eq!(r, s, "road cell at ({x}, {y})");
            }
        }
    }

    #[test]
    fn surface_matches_the_direct_neighbourhood_computation() {
        // Heights on a slope with holes, kerbs and parked objects: the windowed shortcuts (lowest
        // neighbour, reached holes) must give the direct computation's surface bit for bit.
        let m = GroundModel::new(GroundParams {
            half_extent_m: 20.0,
            ..GroundParams::default()
        })
        .unwrap();
        let mut rng = SEED;
        let raw: Vec<f32> = (0..m.side * m.side)
            .map(|i| {
                let (x, y) = ((i % m.side) as f32, (i / m.side) as f32);
                let u = lcg(&mut rng);
                if u < 0.3 || (x > 28.0 && y > 28.0) {
                    f32::NAN
                } else if u < 0.36 {
                    0.05 * x + 1.0 + lcg(&mut rng) * 2.0
                } else if u < 0.4 {
                    0.05 * x + 0.15
                } else {
                    0.05 * x + (lcg(&mut rng) - 0.5) * 0.05
                }
            })
            .collect();
        let bits = |v: &[f32]| v.iter().map(|z| z.to_bits()).collect::<Vec<_>>();
        let surface = m.build_surface(&raw);
        assert_eq!(bits(&surface), bits(&reference_surface(&m, &raw)));
        // Some cells were rejected and some holes filled from the plane, or the test says little.
        let rejected = raw
            .iter()
            .zip(&surface)
            .filter(|(r, s)| !r.is_nan() && *r != *s);
        assert!(rejected.count() > 20);
        assert!(raw.iter().filter(|z| z.is_nan()).count() > 200);
    }
}
