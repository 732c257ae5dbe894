//! Ground removal for fixed sensors: a per-site ground model learned from many frames.
//!
//! A roadside LiDAR sees the same ground forever, so instead of fitting the ground anew in every frame
//! (as Patchwork++ or Autoware's scan_ground_filter do for moving vehicles) the site learns a BEV
//! height grid:
//!
//! ```text
//!  frame points ─► per cell: low percentile z, spread ─► update cell height (fast down, slow up,
//!                                                        only from flat observations)
//!  model ─► smoothness check (cells far above their neighbourhood's median are not ground: parked
//!           cars, shelters) ─► holes filled from neighbours, then from a robust plane fit
//!  point is ground  ⇔  z − ground(x, y) < ground_tolerance_m   (bilinear interpolation of the grid)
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
    /// A cell higher than its neighbourhood median by more than this plus `max_slope` times the
    /// distance is not ground, metres.
    pub smooth_step_m: f32,
    /// Largest road slope the smoothness check tolerates (rise over run).
    pub max_slope: f32,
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
            smooth_step_m: 0.2,
            max_slope: 0.08,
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
        // Reject cells far above their neighbourhood's median (objects that never moved).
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
        let mut neigh = Vec::with_capacity((2 * r + 1) * (2 * r + 1));
        for cy in 0..side {
            for cx in 0..side {
                let z = raw[cy * side + cx];
                if z.is_nan() || z - lowest[cy * side + cx] <= allowed {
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
                // The low half of the neighbourhood: robust to objects covering up to half of it.
                let Some(ref_z) = lower_quartile_floor_rank_f32(&mut neigh) else {
                    continue;
                };
                if z - ref_z > allowed {
                    valid[cy * side + cx] = f32::NAN;
                }
            }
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

    /// The surface the direct way: every cell's whole neighbourhood gathered and selected, every
    /// hole's averaged (the order of the sums as in `build_surface`).
    fn reference_surface(m: &GroundModel, raw: &[f32]) -> Vec<f32> {
        let side = m.side as i64;
        let r = i64::from(m.params.smooth_radius_cells);
        let neighbours = |grid: &[f32], cx: i64, cy: i64| -> Vec<f32> {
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
        let allowed =
            m.params.smooth_step_m + m.params.max_slope * 0.5 * (r as f32) * m.params.cell_m;
        let mut valid = raw.to_vec();
        for cy in 0..side {
            for cx in 0..side {
                let z = raw[(cy * side + cx) as usize];
                if z.is_nan() {
                    continue;
                }
                let mut n = neighbours(raw, cx, cy);
                n.sort_by(f32::total_cmp);
                if z - n[(n.len() - 1) / 4] > allowed {
                    valid[(cy * side + cx) as usize] = f32::NAN;
                }
            }
        }
        let plane = fit_plane(&valid, m.side, m.params.cell_m, m.params.half_extent_m);
        let mut out = valid.clone();
        for cy in 0..side {
            for cx in 0..side {
                let i = (cy * side + cx) as usize;
                if valid[i].is_nan() {
                    let n = neighbours(&valid, cx, cy);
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
