//! Scene flow between two frames of a fixed roadside site: ICP-Flow (Lin & Caesar 2024), as its
//! reference code does it, for sensors that never move (no ego motion: the static scene is already
//! aligned in the site frame).
//!
//! ```text
//! source (earlier) + target (current) non-ground points, site frame
//!   -> joint DBSCAN of both frames together; each joint cluster = source part + target part
//!   -> stage 1, static pairs: (source part c, target part c) of every joint cluster
//!   -> stage 2, dynamic pairs: unmatched source parts x target parts of *other* joint clusters not
//!      taken in stage 1, gated by centroid distance <= max_speed * dt + margin, vehicle-sized and
//!      similar extents
//!   -> per pair: translation vote histogram over point displacements -> top-k peaks + zero ->
//!      best initial translation -> point-to-point ICP (kiddo k-NN, Kabsch, distance gate)
//!   -> reject by translation bound, IoU of inliers, roll/pitch; per source part keep the
//!      argmin-error pair under the error threshold
//!   -> flow of a source point = T p - p for its part's transform, zero for unmatched parts and noise
//! ```
//!
//! As in the reference, the smaller part of a pair is always registered onto the larger one (the
//! transform is inverted afterwards), the ICP result is rolled back to its initial translation when
//! it does not lower the mean nearest-neighbour distance, and a pair's error is the smaller of the
//! two directions' mean nearest-neighbour distances.
//!
//! Determinism: clusters have canonical labels, pairs are processed in (source, target) order
//! (rayon collects in order), sampling is by fixed stride and ties break to the lower index; the
//! output does not depend on the number of threads.

pub mod eval;
mod icp;

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Point3, Vector3};
use rayon::prelude::*;

use crate::cluster::{ClusterError, DbscanParams, dbscan};
use crate::params::{ParamError, at_least, in_range, non_negative, positive};
pub use icp::kabsch;
use icp::{HistSettings, IcpSettings, PartTree, apply, histogram_peaks, mean_nn_distance_m};

/// Parameters of [`icp_flow`]. Each field's doc gives its default and where it comes from:
/// "reference" = the ICP-Flow code's value, "measured" = chosen on the simulated default crossing
/// (2 OS1-64, 24 consecutive frame pairs, ground removed by label; `tests/flow_sim.rs`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FlowParams {
    /// DBSCAN radius of the joint clustering, metres. Default 1.0 (measured: mean dynamic EPE
    /// 0.112 / 0.099 / 0.088 / 0.096 m at 0.5 / 0.7 / 1.0 / 1.5 m; smaller radii leave movers'
    /// points as noise or split them, larger ones merge neighbours). The reference clusters with
    /// HDBSCAN; its first step alone (20-NN core distances of the ~98k joint points, kiddo) takes
    /// about 470 ms here against 19-25 ms for the whole grid DBSCAN, so DBSCAN it is.
    pub cluster_eps_m: f32,
    /// DBSCAN `min_points` (the point itself included) of the joint clustering. Default 5.
    pub cluster_min_points: usize,
    /// A cluster part (source or target) with fewer points is never matched (zero flow).
    /// Default 10 (measured at eps 0.7: dynamic EPE 0.096 / 0.099 / 0.110 m at 5 / 10 / 20; 5 also
    /// lets tiny fragments make spurious dynamic pairs). The reference uses 20-30 on denser data.
    pub min_part_points: usize,
    /// Fastest plausible road user, m/s; bounds the translation between the frames. Default 20
    /// (72 km/h; the simulated lanes run at up to 13.9 m/s).
    pub max_speed_mps: f32,
    /// Added to `max_speed_mps * dt_s` for the translation bound (noise, centroid shift of a
    /// partly seen object), metres. Default 0.5.
    pub translation_margin_m: f32,
    /// Largest horizontal diagonal of a matchable part's axis-aligned box, metres (longer parts,
    /// such as building facades and walls, stay static). Default 22 (a semi-trailer rig is ~17 m).
    pub max_part_diagonal_m: f32,
    /// Largest vertical extent of a matchable part, metres (taller parts, such as poles and trees,
    /// stay static). Default 4.5.
    pub max_part_height_m: f32,
    /// Dynamic pairs need `min(e_s, e_t) >= ratio * max(e_s, e_t)` for each of the three sorted
    /// box extents (each floored at `hist_bin_m`). Default 0.5 (the reference uses 0.1; two sweeps
    /// 100 ms apart see an object from almost the same side).
    pub min_extent_ratio: f32,
    /// Bin side of the translation histogram, metres. Default 0.1 (reference).
    pub hist_bin_m: f32,
    /// Points of each part entering the histogram vote (stride-sampled; the vote is quadratic in
    /// it). Default 64 (measured: 128 changes the dynamic EPE by < 3 mm and costs 4x the votes).
    pub hist_max_points: usize,
    /// Histogram peaks tried as initial translations (zero motion is always tried too). Default 5
    /// (reference).
    pub hist_top_k: usize,
    /// Non-maximum suppression radius around a histogram peak, bins. Default 5 (reference: an
    /// 11-bin max-pool window).
    pub hist_nms_radius_bins: usize,
    /// ICP correspondence gate of the first iteration, metres, halved every iteration down to
    /// `icp_max_correspondence_m`. Default 1.0: it covers the suppression window, so an init that
    /// slid along a long flat side is pulled back by the other faces (measured: 0.5 raises the
    /// dynamic EPE by 6 mm).
    pub icp_initial_correspondence_m: f32,
    /// ICP correspondence gate once shrunk, metres. Default 0.3 (measured: 0.2 / 0.3 / 0.5 give
    /// 0.095 / 0.099 / 0.099 m at eps 0.7 but 0.2 lowers the accurate share; the reference's 0.1
    /// suits denser LiDARs: an OS1-64's beams are ~0.35 m apart at 30 m).
    pub icp_max_correspondence_m: f32,
    /// ICP iteration cap. Default 30 (the reference caps at 100; measured: 100 changes nothing).
    pub icp_max_iterations: usize,
    /// ICP stops once an iteration at the final gate moves no point by more than this, metres.
    /// Default 1e-4. (The reference stops on a relative RMSE change of 1e-6; under a gate the RMSE
    /// is not monotone, so the step is the safer signal.)
    pub icp_convergence_m: f64,
    /// Points of a part used by ICP and by the match evaluation (stride-sampled). Default 128
    /// (measured: 256 / 512 lower the dynamic EPE by 4 / 6 mm at 1.1x / 1.2x the time).
    pub icp_max_points: usize,
    /// A point is an inlier after alignment when its nearest neighbour is closer than this, metres.
    /// Default 0.3 (the ICP gate, as the reference ties them).
    pub inlier_dist_m: f32,
    /// Smallest IoU of inliers (the smaller of the two directions) of an accepted match.
    /// Default 0.2 (reference).
    pub min_iou: f32,
    /// Largest |roll| and |pitch| of an accepted transform, radians (vehicles move on the ground).
    /// Default 5 degrees.
    pub max_roll_pitch_rad: f32,
    /// Largest error (mean nearest-neighbour distance after alignment, the smaller direction) of
    /// an accepted match, metres. Default 0.2 (reference 0.2-0.3; measured: 0.1 / 0.2 / 0.3 give
    /// 0.119 / 0.099 / 0.097 m at eps 0.7).
    pub max_error_m: f32,
}

impl Default for FlowParams {
    fn default() -> Self {
        Self {
            cluster_eps_m: 1.0,
            cluster_min_points: 5,
            min_part_points: 10,
            max_speed_mps: 20.0,
            translation_margin_m: 0.5,
            max_part_diagonal_m: 22.0,
            max_part_height_m: 4.5,
            min_extent_ratio: 0.5,
            hist_bin_m: 0.1,
            hist_max_points: 64,
            hist_top_k: 5,
            hist_nms_radius_bins: 5,
            icp_initial_correspondence_m: 1.0,
            icp_max_correspondence_m: 0.3,
            icp_max_iterations: 30,
            icp_convergence_m: 1e-4,
            icp_max_points: 128,
            inlier_dist_m: 0.3,
            min_iou: 0.2,
            max_roll_pitch_rad: 5f32.to_radians(),
            max_error_m: 0.2,
        }
    }
}

/// Errors of [`icp_flow`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FlowError {
    /// A parameter is out of range.
    #[error(transparent)]
    InvalidParam(#[from] ParamError),
    /// The time gap between the frames is not a finite positive number.
    #[error("time gap between the frames must be finite and > 0 s, got {0}")]
    InvalidTimeGap(f64),
    /// The joint clustering failed (non-finite point, extent too large, ...).
    #[error("joint clustering: {0}")]
    Cluster(#[from] ClusterError),
}

impl FlowParams {
    /// Checks every range; the error names the offending key, its value and the allowed range.
    pub fn validate(&self) -> Result<(), ParamError> {
        positive("cluster_eps_m", f64::from(self.cluster_eps_m))?;
        positive("max_speed_mps", f64::from(self.max_speed_mps))?;
        positive("max_part_diagonal_m", f64::from(self.max_part_diagonal_m))?;
        positive("max_part_height_m", f64::from(self.max_part_height_m))?;
        positive("hist_bin_m", f64::from(self.hist_bin_m))?;
        positive(
            "icp_initial_correspondence_m",
            f64::from(self.icp_initial_correspondence_m),
        )?;
        positive(
            "icp_max_correspondence_m",
            f64::from(self.icp_max_correspondence_m),
        )?;
        positive("inlier_dist_m", f64::from(self.inlier_dist_m))?;
        positive("max_roll_pitch_rad", f64::from(self.max_roll_pitch_rad))?;
        positive("max_error_m", f64::from(self.max_error_m))?;
        non_negative("translation_margin_m", f64::from(self.translation_margin_m))?;
        non_negative("icp_convergence_m", self.icp_convergence_m)?;
        in_range(
            "min_extent_ratio",
            f64::from(self.min_extent_ratio),
            0.0,
            1.0,
        )?;
        in_range("min_iou", f64::from(self.min_iou), 0.0, 1.0)?;
        let counts: [(&str, usize, u64); 6] = [
            ("cluster_min_points", self.cluster_min_points, 1),
            ("min_part_points", self.min_part_points, 3),
            ("hist_max_points", self.hist_max_points, 1),
            ("hist_top_k", self.hist_top_k, 1),
            ("icp_max_iterations", self.icp_max_iterations, 1),
            ("icp_max_points", self.icp_max_points, 3),
        ];
        for (key, value, min) in counts {
            at_least(key, value as u64, min)?;
        }
        // The histogram is (2 half + 1)^2 x 3 bins: keep it to a sane size.
        let half_bins = (f64::from(self.max_speed_mps) + f64::from(self.translation_margin_m))
            / f64::from(self.hist_bin_m);
        if half_bins > 2000.0 {
            return Err(ParamError::new(
                "hist_bin_m",
                self.hist_bin_m,
                "large enough for (max_speed_mps + translation_margin_m) / hist_bin_m <= 2000",
            ));
        }
        Ok(())
    }
}

/// Which stage matched a pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum PairKind {
    /// Source and target parts of the same joint cluster (static or slowly moving objects, whose
    /// two scans overlap).
    Static,
    /// Source and target parts of different joint clusters (the object moved farther than the
    /// clustering radius).
    Dynamic,
}

/// The accepted motion of one source cluster.
#[derive(Debug, Clone, PartialEq)]
pub struct ClusterMotion {
    /// Joint cluster label of the source part.
    pub source_cluster: u32,
    /// Joint cluster label of the matched target part.
    pub target_cluster: u32,
    /// The stage that matched it.
    pub kind: PairKind,
    /// Rigid motion from the source frame's pose to the target frame's pose (site frame):
    /// `p_target = target_from_source * p_source`.
    pub target_from_source: Isometry3<f64>,
    /// Mean nearest-neighbour distance after alignment (the smaller direction), metres.
    pub error_m: f64,
    /// IoU of inliers after alignment (the smaller direction).
    pub iou: f64,
    /// Displacement of the source part's centroid, metres.
    pub translation_m: f64,
}

/// Output of [`icp_flow`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FlowResult {
    /// Flow of every source point (where it is in the target frame minus where it was), metres.
    pub flow_m: Vec<[f32; 3]>,
    /// Joint cluster label of every source point, or [`crate::cluster::NOISE`].
    pub source_cluster: Vec<i32>,
    /// Joint cluster label of every target point, or [`crate::cluster::NOISE`].
    pub target_cluster: Vec<i32>,
    /// Number of joint clusters (labels run `0..num_clusters`).
    pub num_clusters: usize,
    /// Accepted motions, sorted by source cluster; source clusters not listed are static.
    pub motions: Vec<ClusterMotion>,
}

impl FlowResult {
    /// The accepted motion of `source_cluster`, if it was matched.
    pub fn motion_of(&self, source_cluster: u32) -> Option<&ClusterMotion> {
        self.motions
            .binary_search_by_key(&source_cluster, |m| m.source_cluster)
            .ok()
            .map(|i| &self.motions[i])
    }
}

/// Moves `points`, given where they were at the *source* frame's time (e.g. an older frame already
/// aligned onto the source frame), by the motion of their nearest source point within
/// `max_dist_m`: the rigid transform of that point's matched cluster. Points with no source point
/// that close, or whose nearest source point is noise or unmatched, stay (static). `source` must be
/// the cloud `result` was computed from. Returns each point's displacement (zero when it stayed).
pub fn carry_forward(
    result: &FlowResult,
    source: &[[f32; 3]],
    points: &mut [[f32; 3]],
    max_dist_m: f32,
) -> Vec<[f32; 3]> {
    let mut moved = vec![[0.0_f32; 3]; points.len()];
    if result.motions.is_empty() || points.is_empty() {
        return moved;
    }
    let Some(tree) = PartTree::new(source.to_vec()) else {
        return moved;
    };
    let max_sq = max_dist_m * max_dist_m;
    for (p, d) in points.iter_mut().zip(&mut moved) {
        let (d_sq, j) = tree.nearest_sq(*p);
        if d_sq > max_sq {
            continue;
        }
        let Ok(c) = u32::try_from(result.source_cluster[j]) else {
            continue;
        };
        if let Some(m) = result.motion_of(c) {
            let q = apply(&m.target_from_source, *p);
            *d = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
            *p = q;
        }
    }
    moved
}

/// Velocity of every *target* point, from the motion of the source cluster matched to its joint
/// cluster (the one with the smallest alignment error when several are): where the point is
/// minus where the motion says it was `dt_s` earlier, over `dt_s`. Points of unmatched clusters
/// and noise get zero.
pub fn target_velocities(result: &FlowResult, target: &[[f32; 3]], dt_s: f64) -> Vec<[f32; 3]> {
    let mut v = vec![[0.0_f32; 3]; target.len()];
    if dt_s <= 0.0 || result.motions.is_empty() {
        return v;
    }
    // Best motion per target cluster (motions are sorted by source cluster; ties keep the first).
    let mut best: BTreeMap<u32, &ClusterMotion> = BTreeMap::new();
    for m in &result.motions {
        best.entry(m.target_cluster)
            .and_modify(|b| {
                if m.error_m < b.error_m {
                    *b = m;
                }
            })
            .or_insert(m);
    }
    let inverse: BTreeMap<u32, Isometry3<f64>> = best
        .iter()
        .map(|(&c, m)| (c, m.target_from_source.inverse()))
        .collect();
    let inv_dt = (1.0 / dt_s) as f32;
    for ((p, c), out) in target.iter().zip(&result.target_cluster).zip(&mut v) {
        let Some(source_from_target) = u32::try_from(*c).ok().and_then(|c| inverse.get(&c)) else {
            continue;
        };
        let q = apply(source_from_target, *p);
        *out = [
            (p[0] - q[0]) * inv_dt,
            (p[1] - q[1]) * inv_dt,
            (p[2] - q[2]) * inv_dt,
        ];
    }
    v
}

/// One part (source or target side) of a joint cluster.
#[derive(Debug)]
struct Part {
    centroid: [f64; 3],
    /// Sorted axis-aligned extents, metres.
    sorted_extent_m: [f32; 3],
    tree: Option<PartTree>,
}

impl Part {
    fn new(points: Vec<[f32; 3]>, p: &FlowParams) -> Self {
        let n = points.len().max(1) as f64;
        let mut c = [0.0f64; 3];
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for q in &points {
            for k in 0..3 {
                c[k] += f64::from(q[k]);
                lo[k] = lo[k].min(q[k]);
                hi[k] = hi[k].max(q[k]);
            }
        }
        let ext: [f32; 3] = std::array::from_fn(|k| (hi[k] - lo[k]).max(0.0));
        let matchable = points.len() >= p.min_part_points
            && ext[0].hypot(ext[1]) <= p.max_part_diagonal_m
            && ext[2] <= p.max_part_height_m;
        let mut sorted = ext;
        sorted.sort_by(f32::total_cmp);
        Self {
            centroid: c.map(|v| v / n),
            sorted_extent_m: sorted,
            tree: if matchable {
                PartTree::new(points)
            } else {
                None
            },
        }
    }

    fn similar_extent(&self, other: &Part, p: &FlowParams) -> bool {
        (0..3).all(|k| {
            let a = self.sorted_extent_m[k].max(p.hist_bin_m);
            let b = other.sorted_extent_m[k].max(p.hist_bin_m);
            a.min(b) >= p.min_extent_ratio * a.max(b)
        })
    }
}

/// A registered pair before acceptance.
#[derive(Debug, Clone)]
struct Registration {
    target_from_source: Isometry3<f64>,
    error_m: f64,
    iou: f64,
    translation_m: f64,
    roll_rad: f64,
    pitch_rad: f64,
}

/// Registers `src` onto `dst` (histogram init + ICP, the smaller part onto the larger) and measures
/// the fit.
fn register(
    src: &PartTree,
    dst: &PartTree,
    src_centroid: [f64; 3],
    p: &FlowParams,
    max_translation_m: f32,
) -> Registration {
    let swap = src.points.len() > dst.points.len();
    let (a, b) = if swap { (dst, src) } else { (src, dst) };
    let hist = HistSettings {
        bin_m: p.hist_bin_m,
        max_translation_m,
        max_points: p.hist_max_points,
        top_k: p.hist_top_k,
        nms_radius_bins: p.hist_nms_radius_bins,
    };
    let ha = icp::stride_sample(&a.points, hist.max_points);
    let hb = icp::stride_sample(&b.points, hist.max_points);
    let mut candidates = histogram_peaks(&ha, &hb, &hist);
    candidates.push(Vector3::zeros());
    let qa = icp::stride_sample(&a.points, p.icp_max_points);
    let mut init = Isometry3::identity();
    let mut init_err = f64::INFINITY;
    for t in candidates {
        let iso = Isometry3::translation(t.x, t.y, t.z);
        let e = mean_nn_distance_m(&ha, &iso, b);
        if e < init_err {
            init_err = e;
            init = iso;
        }
    }
    let settings = IcpSettings {
        initial_correspondence_m: p.icp_initial_correspondence_m,
        max_correspondence_m: p.icp_max_correspondence_m,
        max_iterations: p.icp_max_iterations,
        convergence_m: p.icp_convergence_m,
    };
    let (fit, _) = icp::icp(&qa, b, init, &settings);
    let b_from_a = if mean_nn_distance_m(&qa, &fit, b) < mean_nn_distance_m(&qa, &init, b) {
        fit
    } else {
        init
    };
    let target_from_source = if swap { b_from_a.inverse() } else { b_from_a };
    // Evaluation in both directions on the samples.
    let qs = icp::stride_sample(&src.points, p.icp_max_points);
    let qt = icp::stride_sample(&dst.points, p.icp_max_points);
    let inv = target_from_source.inverse();
    let gate_sq = p.inlier_dist_m * p.inlier_dist_m;
    let side = |query: &[[f32; 3]], t: &Isometry3<f64>, tree: &PartTree| {
        let mut sum = 0.0f64;
        let mut inliers = 0usize;
        for &q in query {
            let (d_sq, _) = tree.nearest_sq(apply(t, q));
            sum += f64::from(d_sq).sqrt();
            inliers += usize::from(d_sq < gate_sq);
        }
        (sum / query.len().max(1) as f64, inliers as f64)
    };
    let (err_s, inl_s) = side(&qs, &target_from_source, dst);
    let (err_t, inl_t) = side(&qt, &inv, src);
    let (ns, nt) = (qs.len() as f64, qt.len() as f64);
    let iou_s = inl_s / (ns + nt - inl_t).max(1.0);
    let iou_t = inl_t / (ns + nt - inl_s).max(1.0);
    let c = Point3::from(src_centroid);
    let translation_m = (target_from_source * c - c).norm();
    let (roll_rad, pitch_rad, _) = target_from_source.rotation.euler_angles();
    Registration {
        target_from_source,
        error_m: err_s.min(err_t),
        iou: iou_s.min(iou_t),
        translation_m,
        roll_rad,
        pitch_rad,
    }
}

/// True when a registration passes the translation, IoU, roll/pitch and error checks.
fn accepted(r: &Registration, p: &FlowParams, max_translation_m: f32) -> bool {
    r.translation_m <= f64::from(max_translation_m)
        && r.iou >= f64::from(p.min_iou)
        && r.roll_rad.abs() <= f64::from(p.max_roll_pitch_rad)
        && r.pitch_rad.abs() <= f64::from(p.max_roll_pitch_rad)
        && r.error_m < f64::from(p.max_error_m)
}

/// ICP-Flow scene flow from `source` (the earlier frame) to `target` (the current frame), both
/// non-ground points in the site frame, `dt_s` seconds apart. See the module docs for the stages.
pub fn icp_flow(
    source: &[[f32; 3]],
    target: &[[f32; 3]],
    dt_s: f64,
    params: &FlowParams,
) -> Result<FlowResult, FlowError> {
    params.validate()?;
    if !(dt_s.is_finite() && dt_s > 0.0) {
        return Err(FlowError::InvalidTimeGap(dt_s));
    }
    let ns = source.len();
    let mut joint = Vec::with_capacity(ns + target.len());
    joint.extend_from_slice(source);
    joint.extend_from_slice(target);
    let clustering = dbscan(
        &joint,
        None,
        &DbscanParams {
            eps_m: params.cluster_eps_m,
            min_points: params.cluster_min_points,
        },
        1.0,
    )?;
    let num_clusters = clustering.num_clusters;
    let mut src_pts = vec![Vec::new(); num_clusters];
    let mut tgt_pts = vec![Vec::new(); num_clusters];
    for (i, &l) in clustering.labels.iter().enumerate() {
        if let Ok(c) = usize::try_from(l) {
            if i < ns {
                src_pts[c].push(joint[i]);
            } else {
                tgt_pts[c].push(joint[i]);
            }
        }
    }
    let parts: Vec<(Part, Part)> = src_pts
        .into_par_iter()
        .zip(tgt_pts.into_par_iter())
        .map(|(s, t)| (Part::new(s, params), Part::new(t, params)))
        .collect();
    let max_translation_m =
        (params.max_speed_mps as f64 * dt_s) as f32 + params.translation_margin_m;

    // Stage 1: source and target parts of the same joint cluster.
    let stage1: Vec<Option<ClusterMotion>> = parts
        .par_iter()
        .enumerate()
        .map(|(c, (s, t))| {
            let (Some(st), Some(tt)) = (&s.tree, &t.tree) else {
                return None;
            };
            let r = register(st, tt, s.centroid, params, max_translation_m);
            if !accepted(&r, params, max_translation_m) {
                return None;
            }
            Some(ClusterMotion {
                source_cluster: c as u32,
                target_cluster: c as u32,
                kind: PairKind::Static,
                target_from_source: r.target_from_source,
                error_m: r.error_m,
                iou: r.iou,
                translation_m: r.translation_m,
            })
        })
        .collect();

    // Stage 2: the remaining source parts against the target parts not taken in stage 1.
    let free_targets: Vec<usize> = (0..num_clusters)
        .filter(|&k| stage1[k].is_none() && parts[k].1.tree.is_some())
        .collect();
    let gate_sq = f64::from(max_translation_m).powi(2);
    let stage2: Vec<Option<ClusterMotion>> = (0..num_clusters)
        .into_par_iter()
        .map(|c| {
            let (s, _) = &parts[c];
            let st = s.tree.as_ref()?;
            if stage1[c].is_some() {
                return None;
            }
            let mut best: Option<ClusterMotion> = None;
            for &k in &free_targets {
                let t = &parts[k].1;
                let Some(tt) = &t.tree else { continue };
                let dx = t.centroid[0] - s.centroid[0];
                let dy = t.centroid[1] - s.centroid[1];
                if k == c || dx * dx + dy * dy > gate_sq || !s.similar_extent(t, params) {
                    continue;
                }
                let r = register(st, tt, s.centroid, params, max_translation_m);
                if !accepted(&r, params, max_translation_m) {
                    continue;
                }
                if best.as_ref().is_none_or(|b| r.error_m < b.error_m) {
                    best = Some(ClusterMotion {
                        source_cluster: c as u32,
                        target_cluster: k as u32,
                        kind: PairKind::Dynamic,
                        target_from_source: r.target_from_source,
                        error_m: r.error_m,
                        iou: r.iou,
                        translation_m: r.translation_m,
                    });
                }
            }
            best
        })
        .collect();

    let motions: Vec<ClusterMotion> = stage1
        .into_iter()
        .zip(stage2)
        .filter_map(|(a, b)| a.or(b))
        .collect();
    let mut transform_of: Vec<Option<&Isometry3<f64>>> = vec![None; num_clusters];
    for m in &motions {
        transform_of[m.source_cluster as usize] = Some(&m.target_from_source);
    }
    let source_cluster = clustering.labels[..ns].to_vec();
    let flow_m = source
        .par_iter()
        .zip(&source_cluster)
        .map(|(&p, &l)| {
            let t = usize::try_from(l).ok().and_then(|c| transform_of[c]);
            match t {
                Some(t) => {
                    let v = Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
                    let d = t * v - v;
                    [d.x as f32, d.y as f32, d.z as f32]
                }
                None => [0.0; 3],
            }
        })
        .collect();
    Ok(FlowResult {
        flow_m,
        target_cluster: clustering.labels[ns..].to_vec(),
        source_cluster,
        num_clusters,
        motions,
    })
}

#[cfg(test)]
mod tests;
