//! Rigid registration of one cluster onto another: Kabsch/Umeyama fit, point-to-point ICP on a kiddo
//! k-d tree, and ICP-Flow's histogram initialisation of the translation.
//!
//! Everything is computed in `f64` from `f32` points; nearest-neighbour distances from kiddo are
//! *squared* (`SquaredEuclidean`), and every name holding one says `_sq`.

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// A k-d tree over one cluster part, with the points it indexes.
pub(crate) struct PartTree {
    /// The part's points (site frame).
    pub points: Vec<[f32; 3]>,
    tree: ImmutableKdTree<f32, 3>,
}

impl std::fmt::Debug for PartTree {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PartTree")
            .field("points", &self.points.len())
            .finish()
    }
}

impl PartTree {
    /// Builds the tree; `None` for an empty part or if kiddo refuses the input.
    pub fn new(points: Vec<[f32; 3]>) -> Option<Self> {
        if points.is_empty() {
            return None;
        }
        let tree = ImmutableKdTree::new_from_slice(&points).ok()?;
        Some(Self { points, tree })
    }

    /// Squared distance to, and index of, the nearest indexed point.
    pub fn nearest_sq(&self, p: [f32; 3]) -> (f32, usize) {
        let nn = self
            .tree
            .query(&p)
            .nearest_one::<SquaredEuclidean<f32>>()
            .execute();
        (nn.distance, nn.item as usize)
    }
}

/// Up to `max` points of `points`, picked at a fixed stride (deterministic, spread over the part).
pub(crate) fn stride_sample(points: &[[f32; 3]], max: usize) -> Vec<[f32; 3]> {
    let n = points.len();
    if n <= max || max == 0 {
        return points.to_vec();
    }
    (0..max).map(|i| points[i * n / max]).collect()
}

/// Applies `t` to an `f32` point.
pub(crate) fn apply(t: &Isometry3<f64>, p: [f32; 3]) -> [f32; 3] {
    let q = t * Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
    [q.x as f32, q.y as f32, q.z as f32]
}

/// Least-squares rigid transform `dst_from_src` minimising `sum |R src_i + t - dst_i|^2`
/// (Kabsch; Umeyama without scale). The reflection case (`det(V U^T) < 0`, e.g. planar or noisy
/// input) is fixed by flipping the sign of the smallest singular direction, so the result is always a
/// proper rotation. `None` when fewer than 3 pairs are given or the lengths differ.
pub fn kabsch(src: &[[f32; 3]], dst: &[[f32; 3]]) -> Option<Isometry3<f64>> {
    if src.len() != dst.len() || src.len() < 3 {
        return None;
    }
    let n = src.len() as f64;
    let to_v = |p: &[f32; 3]| Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
    let cs = src.iter().map(to_v).sum::<Vector3<f64>>() / n;
    let cd = dst.iter().map(to_v).sum::<Vector3<f64>>() / n;
    let mut h = Matrix3::<f64>::zeros();
    for (s, d) in src.iter().zip(dst) {
        h += (to_v(s) - cs) * (to_v(d) - cd).transpose();
    }
    let svd = h.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let v = v_t.transpose();
    let d = (v * u.transpose()).determinant();
    let fix = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, if d < 0.0 { -1.0 } else { 1.0 }));
    let r = v * fix * u.transpose();
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let t = cd - rot * cs;
    Some(Isometry3::from_parts(Translation3::from(t), rot))
}

/// ICP settings (a view of [`super::FlowParams`]).
#[derive(Debug, Clone, Copy)]
pub(crate) struct IcpSettings {
    /// Correspondence gate of the first iteration, metres; halved every iteration down to
    /// `max_correspondence_m` (coarse to fine, so an initial translation a few bins off along a
    /// long flat side still gets pulled in by the other faces).
    pub initial_correspondence_m: f32,
    /// Correspondences farther than this are dropped once the gate has shrunk, metres.
    pub max_correspondence_m: f32,
    /// Iteration cap.
    pub max_iterations: usize,
    /// Stop once an iteration moves no query point by more than this, metres.
    pub convergence_m: f64,
}

/// Mean distance from `query` (moved by `t`) to the nearest point of `tree`; every point counts.
pub(crate) fn mean_nn_distance_m(query: &[[f32; 3]], t: &Isometry3<f64>, tree: &PartTree) -> f64 {
    if query.is_empty() {
        return f64::INFINITY;
    }
    let sum: f64 = query
        .iter()
        .map(|&p| f64::from(tree.nearest_sq(apply(t, p)).0).sqrt())
        .sum();
    sum / query.len() as f64
}

/// Point-to-point ICP of `query` onto `tree`, from `init`. Each iteration pairs every moved query
/// point with its nearest tree point, drops pairs beyond the gate and refits with [`kabsch`] on the
/// original query points (so the result is the full transform, not an increment). The gate starts
/// at `initial_correspondence_m` and halves every iteration down to `max_correspondence_m`. Stops at
/// the iteration cap, once an iteration at the final gate moves no query point by more than
/// `convergence_m` (the RMSE is no stopping signal here: it is not monotone under a gate), or
/// when fewer than 3 pairs survive the gate (then the last good transform is kept). Returns the
/// transform and the number of iterations run.
pub(crate) fn icp(
    query: &[[f32; 3]],
    tree: &PartTree,
    init: Isometry3<f64>,
    s: &IcpSettings,
) -> (Isometry3<f64>, usize) {
    let final_gate = s.max_correspondence_m;
    let mut gate = s.initial_correspondence_m.max(final_gate);
    let mut t = init;
    // Lever arm for the rotation part of an iteration's step: the farthest query point from the
    // query centroid.
    let to_p = |p: &[f32; 3]| Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
    let centroid = Point3::from(
        query.iter().map(|p| to_p(p).coords).sum::<Vector3<f64>>() / query.len().max(1) as f64,
    );
    let radius_m = query
        .iter()
        .map(|p| (to_p(p) - centroid).norm())
        .fold(0.0, f64::max);
    let mut src = Vec::with_capacity(query.len());
    let mut dst = Vec::with_capacity(query.len());
    let mut iterations = 0;
    for _ in 0..s.max_iterations {
        iterations += 1;
        let gate_sq = gate * gate;
        let at_final_gate = gate <= final_gate;
        gate = (gate * 0.5).max(final_gate);
        src.clear();
        dst.clear();
        for &p in query {
            let (d_sq, j) = tree.nearest_sq(apply(&t, p));
            if d_sq <= gate_sq {
                src.push(p);
                dst.push(tree.points[j]);
            }
        }
        let Some(next) = kabsch(&src, &dst) else {
            break;
        };
        #[cfg(test)]
        eprintln!(
            "icp it {iterations} gate {} pairs {} t {:?}",
            gate_sq.sqrt(),
            src.len(),
            next.translation.vector.as_slice()
        );
        let step_m = (next * centroid - t * centroid).norm()
            + next.rotation.angle_to(&t.rotation) * radius_m;
        t = next;
        if at_final_gate && step_m <= s.convergence_m {
            break;
        }
    }
    (t, iterations)
}

/// Histogram settings (a view of [`super::FlowParams`]).
#[derive(Debug, Clone, Copy)]
pub(crate) struct HistSettings {
    /// Bin side, metres (x, y and z).
    pub bin_m: f32,
    /// Half-width of the x/y window, metres (the largest plausible translation).
    pub max_translation_m: f32,
    /// Points of each side entering the vote (stride-sampled).
    pub max_points: usize,
    /// Peaks kept after non-maximum suppression.
    pub top_k: usize,
    /// Suppression radius around a kept peak, bins (Chebyshev, in x/y).
    pub nms_radius_bins: usize,
}

/// ICP-Flow's translation vote: every displacement `dst_j - src_i` between the two sampled clusters
/// votes into a 3D histogram (x/y over `+-max_translation_m`, z over three bins centred on
/// `-bin, 0, +bin`; bin centres on multiples of `bin_m`, so zero motion is a bin centre). The
/// `top_k` peaks after greedy non-maximum suppression are the candidate translations, ordered by
/// votes (ties by bin index).
pub(crate) fn histogram_peaks(
    src: &[[f32; 3]],
    dst: &[[f32; 3]],
    s: &HistSettings,
) -> Vec<Vector3<f64>> {
    let half = (s.max_translation_m / s.bin_m).ceil().max(0.0) as i64;
    let side = (2 * half + 1) as usize;
    let nz = 3usize;
    let mut counts = vec![0u32; side * side * nz];
    let inv = 1.0 / s.bin_m;
    for a in src {
        for b in dst {
            let ix = ((b[0] - a[0]) * inv).round() as i64 + half;
            let iy = ((b[1] - a[1]) * inv).round() as i64 + half;
            let iz = ((b[2] - a[2]) * inv).round() as i64 + 1;
            if (0..side as i64).contains(&ix)
                && (0..side as i64).contains(&iy)
                && (0..nz as i64).contains(&iz)
            {
                counts[(ix as usize * side + iy as usize) * nz + iz as usize] += 1;
            }
        }
    }
    let mut bins: Vec<(u32, usize)> = counts
        .iter()
        .enumerate()
        .filter(|&(_, &c)| c > 0)
        .map(|(i, &c)| (c, i))
        .collect();
    // Most votes first; ties by the lower bin index (deterministic).
    bins.sort_unstable_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)));
    let coords = |i: usize| {
        let iz = i % nz;
        let iy = (i / nz) % side;
        let ix = i / nz / side;
        (ix as i64, iy as i64, iz as i64)
    };
    let r = s.nms_radius_bins as i64;
    let mut kept: Vec<(i64, i64, i64)> = Vec::with_capacity(s.top_k);
    for &(_, i) in &bins {
        if kept.len() >= s.top_k {
            break;
        }
        let (ix, iy, iz) = coords(i);
        if kept
            .iter()
            .all(|&(kx, ky, _)| (kx - ix).abs() > r || (ky - iy).abs() > r)
        {
            kept.push((ix, iy, iz));
        }
    }
    let bin = f64::from(s.bin_m);
    kept.into_iter()
        .map(|(ix, iy, iz)| {
            Vector3::new(
                (ix - half) as f64 * bin,
                (iy - half) as f64 * bin,
                (iz - 1) as f64 * bin,
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Seed of the random point sets of these tests.
    const ICP_TEST_SEED: u64 = 11;

    fn random_points(n: usize, seed: u64) -> Vec<[f32; 3]> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                [
                    rng.gen_range(-2.0..2.0),
                    rng.gen_range(-1.0..1.0),
                    rng.gen_range(0.0..1.5),
                ]
            })
            .collect()
    }

    fn moved(t: &Isometry3<f64>, pts: &[[f32; 3]]) -> Vec<[f32; 3]> {
        pts.iter().map(|&p| apply(t, p)).collect()
    }

    #[test]
    fn kabsch_recovers_a_known_rigid_transform() {
        let src = random_points(200, ICP_TEST_SEED);
        let truth = Isometry3::new(
            Vector3::new(1.2, -0.4, 0.05),
            Vector3::new(0.02, -0.03, 0.6),
        );
        let dst = moved(&truth, &src);
        let fit = kabsch(&src, &dst).unwrap();
        assert!((fit.translation.vector - truth.translation.vector).norm() < 1e-5);
        assert!(fit.rotation.angle_to(&truth.rotation) < 1e-5);
    }

    #[test]
    fn kabsch_returns_a_proper_rotation_for_mirrored_points() {
        // dst is src mirrored in the x = 0 plane: the unconstrained optimum is a reflection
        // (det -1); the fit must still be a rotation, the best proper one.
        let src = random_points(100, ICP_TEST_SEED + 1);
        let dst: Vec<[f32; 3]> = src.iter().map(|p| [-p[0], p[1], p[2]]).collect();
        let fit = kabsch(&src, &dst).unwrap();
        let r = fit.rotation.to_rotation_matrix();
        assert!((r.matrix().determinant() - 1.0).abs() < 1e-9);
        // The naive V U^T would have determinant -1 here.
        let to_v = |p: &[f32; 3]| Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        let n = src.len() as f64;
        let cs = src.iter().map(to_v).sum::<Vector3<f64>>() / n;
        let cd = dst.iter().map(to_v).sum::<Vector3<f64>>() / n;
        let mut h = Matrix3::<f64>::zeros();
        for (s, d) in src.iter().zip(&dst) {
            h += (to_v(s) - cs) * (to_v(d) - cd).transpose();
        }
        let svd = h.svd(true, true);
        let naive = svd.v_t.unwrap().transpose() * svd.u.unwrap().transpose();
        assert!(naive.determinant() < 0.0);
    }

    #[test]
    fn kabsch_needs_three_pairs_of_equal_length() {
        let p = random_points(3, ICP_TEST_SEED + 2);
        assert!(kabsch(&p[..2], &p[..2]).is_none());
        assert!(kabsch(&p, &p[..2]).is_none());
        assert!(kabsch(&p, &p).is_some());
    }

    #[test]
    fn histogram_peak_is_the_true_translation_of_a_shifted_cluster() {
        let src = random_points(60, ICP_TEST_SEED + 3);
        let shift = Isometry3::translation(1.3, -0.6, 0.0);
        let dst = moved(&shift, &src);
        let s = HistSettings {
            bin_m: 0.1,
            max_translation_m: 2.5,
            max_points: 64,
            top_k: 5,
            nms_radius_bins: 5,
        };
        let peaks = histogram_peaks(&src, &dst, &s);
        assert!(!peaks.is_empty() && peaks.len() <= 5);
        assert!((peaks[0] - Vector3::new(1.3, -0.6, 0.0)).norm() < 1e-6);
    }

    #[test]
    fn kd_tree_nearest_matches_brute_force() {
        let pts = random_points(945, ICP_TEST_SEED + 4);
        let queries = random_points(500, ICP_TEST_SEED + 5);
        let tree = PartTree::new(pts.clone()).unwrap();
        let dist_sq =
            |a: &[f32; 3], b: &[f32; 3]| (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f32>();
        for q in &queries {
            let (d_sq, j) = tree.nearest_sq(*q);
            let best = pts
                .iter()
                .map(|p| dist_sq(p, q))
                .fold(f32::INFINITY, f32::min);
            assert!(
                (d_sq - best).abs() < 1e-6,
                "kiddo {d_sq} vs brute force {best}"
            );
            assert!((dist_sq(&pts[j], q) - best).abs() < 1e-6);
        }
    }
}
