//! BEV rigid poses and deterministic voxel downsampling for refinement.

use crate::track::wrap_pi;

/// A rigid BEV transform `b_from_a`: a rotation by `yaw_rad` about +z, then a translation
/// `(x_m, y_m)`; `p_b = b_from_a.apply(p_a)`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose2 {
    /// Translation along x, metres.
    pub x_m: f64,
    /// Translation along y, metres.
    pub y_m: f64,
    /// Rotation about +z, radians.
    pub yaw_rad: f64,
}

impl Pose2 {
    /// The identity.
    pub const IDENTITY: Self = Self {
        x_m: 0.0,
        y_m: 0.0,
        yaw_rad: 0.0,
    };

    /// A pose from its parts.
    pub fn new(x_m: f64, y_m: f64, yaw_rad: f64) -> Self {
        Self { x_m, y_m, yaw_rad }
    }

    /// Maps a BEV point: `R(yaw) p + t`.
    pub fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.yaw_rad.sin_cos();
        [
            c * p[0] - s * p[1] + self.x_m,
            s * p[0] + c * p[1] + self.y_m,
        ]
    }

    /// `c_from_a = self (c_from_b) * other (b_from_a)`; the yaw is wrapped to `(-pi, pi]`.
    pub fn compose(&self, other: &Self) -> Self {
        let [x_m, y_m] = self.apply([other.x_m, other.y_m]);
        Self {
            x_m,
            y_m,
            yaw_rad: wrap_pi(self.yaw_rad + other.yaw_rad),
        }
    }

    /// `a_from_b` of `self = b_from_a`.
    pub fn inverse(&self) -> Self {
        let (s, c) = self.yaw_rad.sin_cos();
        Self {
            x_m: -(c * self.x_m + s * self.y_m),
            y_m: -(-s * self.x_m + c * self.y_m),
            yaw_rad: wrap_pi(-self.yaw_rad),
        }
    }
}

/// One point per occupied voxel of side `cell_m` (the centroid of its points), in voxel order;
/// the input unchanged when `cell_m <= 0`.
pub fn voxel_downsample(points: &[[f32; 3]], cell_m: f64) -> Vec<[f32; 3]> {
    if !(cell_m.is_finite() && cell_m > 0.0) {
        return points.to_vec();
    }
    let inv = 1.0 / cell_m;
    let mut keyed: Vec<([i64; 3], [f32; 3])> = points
        .iter()
        .map(|p| {
            (
                [
                    (f64::from(p[0]) * inv).floor() as i64,
                    (f64::from(p[1]) * inv).floor() as i64,
                    (f64::from(p[2]) * inv).floor() as i64,
                ],
                *p,
            )
        })
        .collect();
    keyed.sort_unstable_by(|a, b| {
        a.0.cmp(&b.0).then(
            a.1.iter()
                .zip(&b.1)
                .map(|(x, y)| x.total_cmp(y))
                .find(|o| o.is_ne())
                .unwrap_or(std::cmp::Ordering::Equal),
        )
    });
    let mut out = Vec::new();
    let mut i = 0;
    while i < keyed.len() {
        let mut j = i;
        let mut sum = [0.0_f64; 3];
        while j < keyed.len() && keyed[j].0 == keyed[i].0 {
            for (k, s) in sum.iter_mut().enumerate() {
                *s += f64::from(keyed[j].1[k]);
            }
            j += 1;
        }
        let n = (j - i) as f64;
        out.push(sum.map(|s| (s / n) as f32));
        i = j;
    }
    out
}

/// Downsamples `points` to at most `max_points`: voxels of side `cell_m`; when that leaves too
/// many, once more with the side scaled by the square root of the excess (points of a vehicle lie
/// on surfaces), then every k-th point if still needed. Deterministic.
pub fn cap_points(points: &[[f32; 3]], cell_m: f64, max_points: usize) -> Vec<[f32; 3]> {
    let mut out = voxel_downsample(points, cell_m);
    if out.len() > max_points && cell_m > 0.0 && max_points > 0 {
        let scale = (out.len() as f64 / max_points as f64).sqrt() * 1.1;
        out = voxel_downsample(&out, cell_m * scale);
    }
    stride_subsample(&out, max_points)
}

/// Every k-th point so that at most `max_points` remain (`max_points == 0`: no cap).
pub fn stride_subsample<T: Copy>(points: &[T], max_points: usize) -> Vec<T> {
    if max_points == 0 || points.len() <= max_points {
        return points.to_vec();
    }
    let stride = points.len().div_ceil(max_points);
    points.iter().step_by(stride).copied().collect()
}

/// The `q`-quantile (0..1, nearest rank) of `values`; `None` when empty.
pub fn quantile(values: &mut [f64], q: f64) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    values.sort_unstable_by(f64::total_cmp);
    let k = ((values.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
    values.get(k).copied()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compose_with_inverse_is_identity() {
        let a = Pose2::new(3.0, -2.0, 2.5);
        let id = a.compose(&a.inverse());
        assert!(id.x_m.abs() < 1e-12 && id.y_m.abs() < 1e-12 && id.yaw_rad.abs() < 1e-12);
        let p = [1.5, 0.25];
        let q = a.inverse().apply(a.apply(p));
        assert!((q[0] - p[0]).abs() < 1e-12 && (q[1] - p[1]).abs() < 1e-12);
    }

    #[test]
    fn compose_applies_right_operand_first() {
        let b_from_a = Pose2::new(1.0, 0.0, std::f64::consts::FRAC_PI_2);
        let c_from_b = Pose2::new(0.0, 2.0, 0.0);
        let p = [1.0, 0.0];
        let direct = c_from_b.apply(b_from_a.apply(p));
        let composed = c_from_b.compose(&b_from_a).apply(p);
        assert!((direct[0] - composed[0]).abs() < 1e-12);
        assert!((direct[1] - composed[1]).abs() < 1e-12);
    }

    #[test]
    fn cap_points_bounds_the_count_and_is_deterministic() {
        let pts: Vec<[f32; 3]> = (0..5000)
            .map(|i| {
                let t = i as f32 * 0.001;
                [t * 4.0, (t * 7.0).sin(), (t * 3.0).cos()]
            })
            .collect();
        let a = cap_points(&pts, 0.01, 300);
        let b = cap_points(&pts, 0.01, 300);
        assert!(a.len() <= 300 && a.len() > 50, "{}", a.len());
        assert_eq!(a, b);
    }
}
