//! Pose of a box of fixed size from one instance's points (the paper's Eq. 4), in BEV.
//!
//! With the object's dimension known (from the aggregate), the instance's pose `(x, y, yaw)` is
//! the one that puts the instance's BEV points on the rectangle's boundary: it minimises
//! `sum_i rho(d_i)`, `d_i` the signed distance of point `i` to the boundary (positive outside),
//! with a robust `rho`: quadratic up to `huber_m`, linear beyond, and zero weight beyond
//! `truncate_m` (roof and bonnet points fall inside the footprint, far from every edge, and must
//! not pull the box). Gauss-Newton with Levenberg damping, from the initial pose.

use crate::params::{ParamError, at_least, non_negative, ordered, positive};
use nalgebra::{Matrix3, Vector3};

use super::geom::{Pose2, stride_subsample};

/// Parameters of [`fit_fixed_size_pose`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PoseParams {
    /// Gauss-Newton iterations at most (default 10).
    pub max_iterations: usize,
    /// Residuals above this get linear (Huber) weight, metres (default 0.05: range noise).
    pub huber_m: f64,
    /// Residuals above this get no weight, metres (default 0.4).
    pub truncate_m: f64,
    /// Points used at most (every k-th beyond; default 400).
    pub max_points: usize,
    /// Levenberg damping, relative to the normal matrix's mean diagonal (default 1e-3); it holds
    /// the directions the points do not constrain (a box seen along one side only can slide
    /// along it) near the initial pose.
    pub damping: f64,
}

impl Default for PoseParams {
    fn default() -> Self {
        Self {
            max_iterations: 10,
            huber_m: 0.05,
            truncate_m: 0.4,
            max_points: 400,
            damping: 1e-3,
        }
    }
}

impl PoseParams {
    /// Checks ranges; the error names the key, its value and the allowed range.
    pub fn validate(&self) -> Result<(), ParamError> {
        at_least("max_iterations", self.max_iterations as u64, 1)?;
        positive("huber_m", self.huber_m)?;
        positive("truncate_m", self.truncate_m)?;
        ordered("huber_m", self.huber_m, "truncate_m", self.truncate_m)?;
        at_least("max_points", self.max_points as u64, 1)?;
        non_negative("damping", self.damping)
    }
}

/// The outcome of [`fit_fixed_size_pose`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseFit {
    /// `site_from_box`: the box centre and its yaw.
    pub pose: Pose2,
    /// RMS boundary distance of the points within `truncate_m`, metres.
    pub rmse_m: f64,
    /// Share of points within `truncate_m` of the boundary, 0..1.
    pub inlier_fraction: f64,
}

/// Signed distance of box-frame point `(u, v)` to the boundary of the `2a x 2b` rectangle centred
/// at the origin (positive outside), and its gradient with respect to `(u, v)`.
pub fn rectangle_sdf(u: f64, v: f64, a: f64, b: f64) -> (f64, [f64; 2]) {
    let (su, sv) = (
        if u >= 0.0 { 1.0 } else { -1.0 },
        if v >= 0.0 { 1.0 } else { -1.0 },
    );
    let dx = u.abs() - a;
    let dy = v.abs() - b;
    if dx > 0.0 || dy > 0.0 {
        let (ox, oy) = (dx.max(0.0), dy.max(0.0));
        let d = ox.hypot(oy);
        if d > 0.0 {
            return (d, [su * ox / d, sv * oy / d]);
        }
    }
    if dx > dy {
        (dx, [su, 0.0])
    } else {
        (dy, [0.0, sv])
    }
}

/// Solves the pose of a `length_m x width_m` box from `points` (BEV, site frame), from `init`.
pub fn fit_fixed_size_pose(
    points: &[[f64; 2]],
    length_m: f64,
    width_m: f64,
    init: Pose2,
    params: &PoseParams,
) -> PoseFit {
    let pts = stride_subsample(points, params.max_points);
    let (a, b) = (0.5 * length_m, 0.5 * width_m);
    let mut pose = init;
    let eval = |pose: &Pose2| -> (f64, f64, usize) {
        let inv = pose.inverse().mapper();
        let (mut cost, mut sq, mut n) = (0.0, 0.0, 0_usize);
        for p in &pts {
            let q = inv(*p);
            let (d, _) = rectangle_sdf(q[0], q[1], a, b);
            let r = d.abs();
            if r <= params.truncate_m {
                n += 1;
                sq += r * r;
                cost += if r <= params.huber_m {
                    0.5 * r * r
                } else {
                    params.huber_m * (r - 0.5 * params.huber_m)
                };
            } else {
                cost += params.huber_m * (params.truncate_m - 0.5 * params.huber_m);
            }
        }
        (cost, sq, n)
    };
    // The cost, squared residual sum and inliers of `pose`.
    let (mut cost, mut sq, mut n) = eval(&pose);
    let mut lambda = params.damping;
    for _ in 0..params.max_iterations {
        let inv = pose.inverse().mapper();
        let (s, c) = pose.yaw_rad.sin_cos();
        let mut h = Matrix3::<f64>::zeros();
        let mut g = Vector3::<f64>::zeros();
        for p in &pts {
            let q = inv(*p);
            let (d, [gu, gv]) = rectangle_sdf(q[0], q[1], a, b);
            let r = d.abs();
            if r > params.truncate_m {
                continue;
            }
            let w = if r <= params.huber_m {
                1.0
            } else {
                params.huber_m / r
            };
            // d(u, v)/d(cx, cy) = -R(-yaw); d(u, v)/d yaw = (v, -u).
            let j = Vector3::new(-gu * c + gv * s, -gu * s - gv * c, gu * q[1] - gv * q[0]);
            h += w * j * j.transpose();
            g += w * d * j;
        }
        let scale = (h.trace() / 3.0).max(1e-9);
        let mut improved = false;
        for _ in 0..4 {
            let damped = h + Matrix3::identity() * (lambda * scale);
            let Some(step) = damped.cholesky().map(|ch| ch.solve(&(-g))) else {
                lambda *= 10.0;
                continue;
            };
            let cand = Pose2::new(
                pose.x_m + step[0],
                pose.y_m + step[1],
                pose.yaw_rad + step[2],
            );
            let (cand_cost, cand_sq, cand_n) = eval(&cand);
            if cand_cost < cost {
                let small = step[0].hypot(step[1]) + 2.0 * step[2].abs() < 1e-4;
                pose = cand;
                (cost, sq, n) = (cand_cost, cand_sq, cand_n);
                lambda = (lambda * 0.3).max(params.damping);
                improved = !small;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    PoseFit {
        pose,
        rmse_m: if n > 0 {
            (sq / n as f64).sqrt()
        } else {
            f64::INFINITY
        },
        inlier_fraction: if pts.is_empty() {
            0.0
        } else {
            n as f64 / pts.len() as f64
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An L of a 4.5 x 1.8 box (rear and right side) at `site_from_box`, 5 cm spacing.
    fn l_instance(site_from_box: Pose2) -> Vec<[f64; 2]> {
        let mut pts = Vec::new();
        for i in 0..=90 {
            pts.push([-2.25 + i as f64 * 0.05, -0.9]);
        }
        for i in 1..=36 {
            pts.push([-2.25, -0.9 + i as f64 * 0.05]);
        }
        pts.iter().map(|p| site_from_box.apply(*p)).collect()
    }

    #[test]
    fn sdf_is_signed_distance_to_the_boundary() {
        assert!((rectangle_sdf(0.0, 0.0, 2.0, 1.0).0 + 1.0).abs() < 1e-12);
        assert!((rectangle_sdf(3.0, 0.0, 2.0, 1.0).0 - 1.0).abs() < 1e-12);
        assert!((rectangle_sdf(5.0, 5.0, 2.0, 1.0).0 - 5.0).abs() < 1e-12);
        assert!((rectangle_sdf(1.9, 0.2, 2.0, 1.0).0 + 0.1).abs() < 1e-12);
    }

    #[test]
    fn least_squares_recovers_known_pose_of_l_shaped_instance() {
        let truth = Pose2::new(12.0, -4.0, 0.6);
        let pts = l_instance(truth);
        // Start off by 30 cm and 5 degrees, as an instance's own box typically is.
        let init = Pose2::new(12.25, -3.85, 0.6 + 5f64.to_radians());
        let fit = fit_fixed_size_pose(&pts, 4.5, 1.8, init, &PoseParams::default());
        let e = fit.pose;
        assert!((e.x_m - truth.x_m).abs() < 0.01, "{e:?}");
        assert!((e.y_m - truth.y_m).abs() < 0.01, "{e:?}");
        assert!((e.yaw_rad - truth.yaw_rad).abs() < 0.003, "{e:?}");
        assert!(fit.rmse_m < 0.005 && fit.inlier_fraction > 0.99, "{fit:?}");
    }

    #[test]
    fn interior_points_do_not_pull_the_box() {
        let truth = Pose2::new(0.0, 0.0, 0.0);
        let mut pts = l_instance(truth);
        // Roof returns well inside the footprint.
        for i in 0..60 {
            pts.push([-0.8 + i as f64 * 0.02, 0.1]);
        }
        let init = Pose2::new(0.15, 0.1, 0.03);
        let fit = fit_fixed_size_pose(&pts, 4.5, 1.8, init, &PoseParams::default());
        assert!(
            fit.pose.x_m.abs() < 0.02 && fit.pose.y_m.abs() < 0.02,
            "{fit:?}"
        );
    }
}
