//! Solidity check: a vehicle is opaque, so no ray that produced one of its points can have passed
//! *under* a measured surface on its way.
//!
//! Structures that become vehicle-sized clusters but are not solid (bus shelters with a roof over an
//! open front, canopies, tree crowns, fences seen through) show the LiDAR's rays passing beneath a
//! surface to hit something behind it: the back wall under a shelter's roof, the far branches of a
//! crown. A vehicle body runs from its under-body clearance to its top, and the sensors of an RSU look
//! down from a pole, so a descending ray that reaches one of its points comes over whatever lies in
//! front of it, never under it.
//!
//! The test uses each window frame's own non-ground points (a ray at time t is only blocked by what
//! was there at time t, so a moving car's earlier positions do not count):
//! - a BEV map of the frame: the *lowest* non-ground point per cell of side `cell_m`;
//! - for a point, the BEV segment from the point back towards its sensor is marched for at most
//!   `max_march_m`, skipping the first `skip_m` (the point's own surface); the point is *seen
//!   through* when the ray, at some cell, runs more than `margin_m` below everything measured in
//!   that cell (it passed under a roof with nothing beneath it);
//! - an object's see-through share is the fraction of its points seen through.
//!
//! The lowest point, not the highest, decides: a ray grazing a vehicle's side runs through cells that
//! hold the side's own low points, and a ray that reaches a hood comes down over it, never under the
//! cabin. The map covers the whole frame, not one cluster, because clustering may split a shelter's
//! roof from the wall beneath it. Known limit: a vehicle parked under an awning or a low canopy is
//! seen through too.

use crate::params::{ParamError, in_range, non_negative, positive};

/// Parameters of the solidity check.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SolidityParams {
    /// Map cell side, metres.
    pub cell_m: f32,
    /// How far below a cell's lowest point a ray must pass to count as running under it, metres.
    pub margin_m: f32,
    /// BEV distance from the point skipped before marching (its own surface), metres.
    pub skip_m: f32,
    /// BEV distance marched towards the sensor at most, metres.
    pub max_march_m: f32,
    /// Objects whose see-through share exceeds this are discarded (1 disables the check).
    pub max_see_through_share: f32,
}

impl Default for SolidityParams {
    fn default() -> Self {
        Self {
            cell_m: 0.4,
            margin_m: 0.4,
            skip_m: 0.3,
            max_march_m: 3.0,
            max_see_through_share: 0.2,
        }
    }
}

impl SolidityParams {
    /// Checks ranges; the error names the key, its value and the allowed range.
    pub fn validate(&self) -> Result<(), ParamError> {
        positive("cell_m", f64::from(self.cell_m))?;
        non_negative("margin_m", f64::from(self.margin_m))?;
        non_negative("skip_m", f64::from(self.skip_m))?;
        positive("max_march_m", f64::from(self.max_march_m))?;
        in_range(
            "max_see_through_share",
            f64::from(self.max_see_through_share),
            0.0,
            1.0,
        )
    }
}

/// The lowest point per BEV cell of one frame's non-ground points.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LowestPointMap {
    lo: [f32; 2],
    cell_m: f32,
    nx: usize,
    ny: usize,
    /// Lowest z per cell (`+inf` where empty), row-major in x.
    bottom: Vec<f32>,
}

impl LowestPointMap {
    /// The map of `points` (site frame) with cells of `cell_m`. Extents beyond 16 M cells give an
    /// empty map (nothing is ever seen through).
    pub fn build(points: &[[f32; 3]], cell_m: f32) -> Self {
        let cell_m = cell_m.max(1e-3);
        let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
        for p in points {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        if points.is_empty() {
            return Self::default();
        }
        let nx = ((hi[0] - lo[0]) / cell_m).floor() as usize + 1;
        let ny = ((hi[1] - lo[1]) / cell_m).floor() as usize + 1;
        if nx.saturating_mul(ny) > 16_000_000 {
            return Self::default();
        }
        let mut map = Self {
            lo,
            cell_m,
            nx,
            ny,
            bottom: vec![f32::INFINITY; nx * ny],
        };
        for p in points {
            if let Some(c) = map.cell(p[0], p[1]) {
                map.bottom[c] = map.bottom[c].min(p[2]);
            }
        }
        map
    }

    fn cell(&self, x: f32, y: f32) -> Option<usize> {
        let ix = ((x - self.lo[0]) / self.cell_m).floor();
        let iy = ((y - self.lo[1]) / self.cell_m).floor();
        if ix < 0.0 || iy < 0.0 || ix as usize >= self.nx || iy as usize >= self.ny {
            None
        } else {
            Some(ix as usize * self.ny + iy as usize)
        }
    }

    /// For every point of the frame (`origins[i]`: the position of the sensor that saw point `i`,
    /// `None` when unknown, never seen through), whether it was seen through.
    pub fn mark(
        &self,
        points: &[[f32; 3]],
        origins: &[Option<[f32; 3]>],
        params: &SolidityParams,
    ) -> Vec<bool> {
        points
            .iter()
            .zip(origins)
            .map(|(&p, o)| o.is_some_and(|o| self.seen_through(p, o, params)))
            .collect()
    }

    /// True when the ray from `origin` (the sensor, site frame) to `point` passes more than
    /// `margin_m` under the lowest measured point of some cell within `max_march_m` of the point.
    pub fn seen_through(&self, point: [f32; 3], origin: [f32; 3], params: &SolidityParams) -> bool {
        self.cell_passed_under(point, origin, params).is_some()
    }

    /// The first cell the ray passes under, if any.
    fn cell_passed_under(
        &self,
        point: [f32; 3],
        origin: [f32; 3],
        params: &SolidityParams,
    ) -> Option<usize> {
        if self.bottom.is_empty() {
            return None;
        }
        let (dx, dy, dz) = (
            origin[0] - point[0],
            origin[1] - point[1],
            origin[2] - point[2],
        );
        let bev = dx.hypot(dy);
        if bev < 1e-3 || dz <= 0.0 {
            return None;
        }
        let (ux, uy) = (dx / bev, dy / bev);
        let rise = dz / bev;
        let end = bev.min(params.max_march_m);
        // Half a cell per step: no crossed cell is missed by more than a corner.
        let step = 0.5 * self.cell_m;
        let mut s = params.skip_m;
        while s < end {
            if let Some(c) = self.cell(point[0] + ux * s, point[1] + uy * s)
                && self.bottom[c].is_finite()
                && point[2] + rise * s < self.bottom[c] - params.margin_m
            {
                return Some(c);
            }
            s += step;
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A sensor 6.5 m up, 25 m to the -y side of the object.
    const SENSOR: [f32; 3] = [0.0, -25.0, 6.5];

    /// Points of the surfaces a sensor at `SENSOR` sees of a solid box `l x w x h` at the origin
    /// (axis-aligned, length along x, bottom at `z0`): its top and its -y side.
    fn solid_box(l: f32, w: f32, z0: f32, h: f32) -> Vec<[f32; 3]> {
        let mut pts = Vec::new();
        let mut x = -l / 2.0;
        while x <= l / 2.0 {
            let mut y = -w / 2.0;
            while y <= w / 2.0 {
                pts.push([x, y, z0 + h]);
                y += 0.1;
            }
            let mut z = z0;
            while z < z0 + h {
                pts.push([x, -w / 2.0, z]);
                z += 0.1;
            }
            x += 0.1;
        }
        pts
    }

    fn share(object: &[[f32; 3]], scene: &[[f32; 3]]) -> f32 {
        let p = SolidityParams::default();
        let map = LowestPointMap::build(scene, p.cell_m);
        let n = object
            .iter()
            .filter(|&&q| map.seen_through(q, SENSOR, &p))
            .count();
        n as f32 / object.len() as f32
    }

    #[test]
    fn a_solid_car_with_a_low_hood_is_not_seen_through() {
        // Body 4.5 x 1.8 from 0.2 to 0.95 m and a cabin 2.5 x 1.7 from 0.95 to 1.5 m, set back.
        let mut pts = solid_box(4.5, 1.8, 0.2, 0.75);
        pts.retain(|p| !(p[0].abs() < 1.25 && p[2] > 0.9));
        pts.extend(
            solid_box(2.5, 1.7, 0.95, 0.55)
                .into_iter()
                .map(|p| [p[0] - 0.3, p[1], p[2]]),
        );
        let s = share(&pts, &pts);
        assert!(s < 0.02, "see-through share {s}");
    }

    #[test]
    fn a_wall_under_a_shelter_roof_is_seen_through_even_when_clustered_apart() {
        // Roof 4.5 x 1.6 at 2.45 m; back wall (at +y, away from the sensor) from 0.1 to 2.0 m.
        let roof: Vec<[f32; 3]> = solid_box(4.5, 1.6, 2.4, 0.05)
            .into_iter()
            .filter(|p| p[2] > 2.42)
            .collect();
        let mut wall = Vec::new();
        let mut x = -2.25;
        while x <= 2.25 {
            let mut z = 0.1;
            while z < 2.0 {
                wall.push([x, 0.8, z]);
                z += 0.1;
            }
            x += 0.1;
        }
        let scene: Vec<[f32; 3]> = roof.iter().chain(&wall).copied().collect();
        let s = share(&wall, &scene);
        assert!(s > 0.5, "see-through share of the wall {s}");
        // Marking the whole frame flags the same wall points and none of the roof.
        let p = SolidityParams::default();
        let map = LowestPointMap::build(&scene, p.cell_m);
        let flags = map.mark(&scene, &vec![Some(SENSOR); scene.len()], &p);
        assert!(flags[..roof.len()].iter().all(|&f| !f));
        let wall_flags = flags[roof.len()..].iter().filter(|&&f| f).count();
        assert_eq!(wall_flags as f32 / wall.len() as f32, s);
        // Without the roof in the frame, the same wall is solid.
        let s = share(&wall, &wall);
        assert_eq!(s, 0.0);
    }

    #[test]
    fn a_ray_from_below_or_straight_above_is_never_seen_through() {
        let p = SolidityParams::default();
        let map = LowestPointMap::build(&[[0.5, 0.0, 3.0]], p.cell_m);
        assert!(!map.seen_through([0.0, 0.0, 1.0], [0.0, 0.0, 6.0], &p));
        assert!(!map.seen_through([0.0, 0.0, 1.0], [10.0, 0.0, 0.5], &p));
        assert!(map.seen_through([0.0, 0.0, 1.0], [10.0, 0.0, 6.0], &p));
    }
}
