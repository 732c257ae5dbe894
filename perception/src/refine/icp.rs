//! Point-to-point ICP in bird's-eye view (x, y, yaw): vehicles move on the ground, so the
//! alignment of two instances of one object is a planar rigid transform.
//!
//! Each iteration transforms the source by the current estimate, finds each point's nearest target
//! point (kiddo k-d tree, squared Euclidean distances), keeps the pairs closer than the current
//! correspondence gate (shrinking linearly from `max_correspondence_m` to `min_correspondence_m`
//! over the first quarter of the iterations, at most 5), and solves the closed-form point-to-point
//! step ([`procrustes_2d`]), or optionally a point-to-line step (distances along the target's
//! local normals, from the PCA of each target point's neighbours). Known limit: point-to-point
//! matching stalls a few centimetres short when sliding along a densely sampled edge. It stops when the increment is below `convergence_m` (translation, and the
//! rotation times a 2 m lever arm) at the final gate.

use kiddo::{ImmutableKdTree, SquaredEuclidean};

use super::geom::{Pose2, stride_subsample};

/// Parameters of [`icp_bev`].
#[derive(Debug, Clone, Copy, PartialEq)]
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
        }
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

/// The target of [`icp_bev`]: BEV points and their k-d tree, built once and queried by every
/// instance aligned to it.
#[derive(Debug)]
pub struct BevTarget {
    points: Vec<[f64; 2]>,
    /// Unit normal of the local line through each point (PCA of its neighbours).
    normals: Vec<[f64; 2]>,
    tree: Option<ImmutableKdTree<f64, 2>>,
}

impl Clone for BevTarget {
    /// The tree is rebuilt from the points (the k-d tree itself is not `Clone`).
    fn clone(&self) -> Self {
        Self::new(self.points.clone())
    }
}

impl BevTarget {
    /// A target from BEV points (an empty set gives a target nothing aligns to).
    pub fn new(points: Vec<[f64; 2]>) -> Self {
        let tree = if points.is_empty() {
            None
        } else {
            ImmutableKdTree::new_from_slice(&points).ok()
        };
        let normals = match tree.as_ref() {
            Some(t) => points
                .iter()
                .map(|p| local_normal(t, &points, *p))
                .collect(),
            None => Vec::new(),
        };
        Self {
            points,
            normals,
            tree,
        }
    }

    /// The target's points.
    pub fn points(&self) -> &[[f64; 2]] {
        &self.points
    }

    /// Nearest target point, its normal and its squared distance.
    fn nearest(
        &self,
        tree: &ImmutableKdTree<f64, 2>,
        q: [f64; 2],
    ) -> Option<([f64; 2], [f64; 2], f64)> {
        let hit = tree
            .query(&q)
            .nearest_one::<SquaredEuclidean<f64>>()
            .execute();
        let i = hit.item as usize;
        Some((*self.points.get(i)?, *self.normals.get(i)?, hit.distance))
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
fn point_to_line_step(pairs: &[([f64; 2], [f64; 2], [f64; 2])]) -> Option<Pose2> {
    let mut h = nalgebra::Matrix3::<f64>::zeros();
    let mut g = nalgebra::Vector3::<f64>::zeros();
    for (q, d, n) in pairs {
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
    let failed = IcpResult {
        target_from_source: init,
        rmse_m: f64::INFINITY,
        inlier_fraction: 0.0,
        iterations: 0,
        converged: false,
    };
    let Some(tree) = target.tree.as_ref() else {
        return failed;
    };
    let src = stride_subsample(source, params.max_source_points);
    if src.len() < 3 {
        return failed;
    }
    let iters = params.max_iterations.max(1);
    let ramp = (iters / 4).clamp(1, 5);
    let mut pose = init;
    let mut pairs: Vec<([f64; 2], [f64; 2], [f64; 2])> = Vec::with_capacity(src.len());
    let mut result = failed;
    for it in 0..iters {
        let t = (it as f64 / ramp as f64).min(1.0);
        let gate_m = params.max_correspondence_m
            + (params.min_correspondence_m - params.max_correspondence_m) * t;
        let gate_sq = gate_m * gate_m;
        pairs.clear();
        let mut sq_sum = 0.0;
        for s in &src {
            let q = pose.apply(*s);
            if let Some((d, n, dist_sq)) = target.nearest(tree, q)
                && dist_sq <= gate_sq
            {
                pairs.push((q, d, n));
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
            point_to_line_step(&pairs)
        } else {
            let pp: Vec<([f64; 2], [f64; 2])> = pairs.iter().map(|(q, d, _)| (*q, *d)).collect();
            procrustes_2d(&pp)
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
