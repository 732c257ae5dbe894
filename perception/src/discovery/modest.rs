//! The MODEST baseline's persistence prior (PP score), adapted to a fixed road-side unit.
//!
//! MODEST (You, Luo et al., "Learning to Detect Mobile Objects from LiDAR Scans Without Labels",
//! CVPR 2022) scores each point of a scan by how *persistently* its neighbourhood is occupied over
//! `T` past traversals of the same place. With `N_t(p)` the number of traversal-`t` points within
//! `r` of `p` and `P_t = N_t / sum_t N_t`, the score is the normalised entropy
//!
//! ```text
//! PP(p) = -sum_t P_t ln P_t / ln T          in [0, 1]
//! ```
//!
//! Persistent background (ground, walls, parked cars) is seen by every traversal alike, so `P` is
//! close to uniform and `PP` close to 1; a mobile object occupies its place in one traversal at
//! most, so `P` is one-hot (`PP = 0`) or all-zero. A point with no neighbour in any traversal
//! counts as ephemeral (`PP = 0`, as the reference's `1e-8`-guarded formula gives).
//!
//! **RSU adaptation.** A fixed sensor never re-traverses a place: it sees the same place all the
//! time. A *traversal* is therefore a time window: `T` snapshots (each one synchronized frame's
//! points in the site frame, optionally several frames aggregated) taken at well-separated times of
//! the recording, far enough apart that traffic has moved on. The frame being scored should not be
//! one of the snapshots. Because the sensor does not move, static surfaces are hit by the same beams
//! in every snapshot, and no registration between traversals is needed.
//!
//! ```text
//! T snapshots (site frame) ─► drop non-finite points ─► one k-d tree per snapshot
//! query points ─► N_t = |{q in snapshot t : |q - p| <= r}| per tree ─► normalised entropy ─► PP
//! PP <= ephemeral_max_pp ─► ephemeral mask (DBSCAN, boxes and filters follow in the Discoverer)
//! ```
//!
//! Deviations from the reference, on purpose: the reference never thresholds single points; it
//! clusters on a graph whose edge weights are PP differences and then keeps a cluster when its
//! 20th-percentile PP is at most 0.7. Here a point is ephemeral when its own PP is at most
//! [`PpParams::ephemeral_max_pp`] (0.7 by default, the reference's cluster threshold), and the
//! reference's cluster test is available as [`PpParams::keeps_cluster`].
//!
//! Nothing here reads a clock; the output depends only on the input (counts are integers, the
//! entropy is computed per point in `f64`), whatever the thread count.

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;
use thiserror::Error;

use crate::stats::quantile_linear_ignoring_nan;

/// Parameters of the persistence prior.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PpParams {
    /// Neighbourhood radius `r` for the per-traversal counts, metres. Default 0.3 m, the MODEST
    /// reference's `max_neighbor_dist` (its `pp_score.yaml`).
    pub radius_m: f32,
    /// A point is ephemeral when its PP is at most this (0..=1). Default 0.7, the MODEST
    /// reference's `min_percentile_pp_score`, which it applies to a cluster's PP percentile.
    pub ephemeral_max_pp: f32,
    /// Percentile (0..=100) of a cluster's PP scores that [`PpParams::keeps_cluster`] checks.
    /// Default 20, the reference's `filtering.percentile`.
    pub cluster_pp_percentile: f32,
    /// [`PpParams::keeps_cluster`] keeps a cluster whose PP percentile is at most this (0..=1).
    /// Default 0.7, the reference's `min_percentile_pp_score`.
    pub cluster_max_percentile_pp: f32,
}

impl Default for PpParams {
    fn default() -> Self {
        Self {
            radius_m: 0.3,
            ephemeral_max_pp: 0.7,
            cluster_pp_percentile: 20.0,
            cluster_max_percentile_pp: 0.7,
        }
    }
}

impl PpParams {
    /// Checks every field's range; the error names the offending key.
    pub fn validate(&self) -> Result<(), ModestError> {
        let check = |key: &'static str, value: f32, lo: f32, hi: f32, lo_open: bool| {
            let ok =
                value.is_finite() && value <= hi && if lo_open { value > lo } else { value >= lo };
            if ok {
                Ok(())
            } else {
                Err(ModestError::InvalidParam { key, value })
            }
        };
        check("radius_m", self.radius_m, 0.0, f32::MAX, true)?;
        check("ephemeral_max_pp", self.ephemeral_max_pp, 0.0, 1.0, false)?;
        check(
            "cluster_pp_percentile",
            self.cluster_pp_percentile,
            0.0,
            100.0,
            false,
        )?;
        check(
            "cluster_max_percentile_pp",
            self.cluster_max_percentile_pp,
            0.0,
            1.0,
            false,
        )?;
        Ok(())
    }

    /// The reference's cluster test: true when the [`Self::cluster_pp_percentile`]-th percentile
    /// (linear interpolation, as numpy's default) of the cluster's PP scores is at most
    /// [`Self::cluster_max_percentile_pp`], i.e. a large enough share of the cluster is ephemeral.
    /// NaN scores are ignored; a cluster without a finite score is not kept.
    pub fn keeps_cluster(&self, cluster_pp: &[f32]) -> bool {
        let q = f64::from(self.cluster_pp_percentile.clamp(0.0, 100.0)) / 100.0;
        quantile_linear_ignoring_nan(cluster_pp, q)
            .is_some_and(|v| v <= f64::from(self.cluster_max_percentile_pp))
    }
}

/// Errors of the persistence prior.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ModestError {
    /// The entropy over fewer than two traversals is meaningless (`ln T = 0`).
    #[error("the persistence prior needs at least 2 traversals, got {got}")]
    TooFewTraversals {
        /// Snapshots given.
        got: usize,
    },
    /// A snapshot has no finite point (a missing frame): it would make everything look ephemeral.
    #[error("snapshot {index} has no finite point")]
    EmptySnapshot {
        /// Index of the snapshot in the input.
        index: usize,
    },
    /// A parameter is out of its range.
    #[error("invalid persistence-prior parameter {key} = {value}")]
    InvalidParam {
        /// Field name in [`PpParams`].
        key: &'static str,
        /// The rejected value.
        value: f32,
    },
    /// kiddo refused to index a snapshot.
    #[error("cannot index snapshot {index}: {reason}")]
    Index {
        /// Index of the snapshot in the input.
        index: usize,
        /// kiddo's message.
        reason: String,
    },
}

/// The `T` past traversals (time-window snapshots), indexed once for radius counts.
pub struct Traversals {
    trees: Vec<ImmutableKdTree<f32, 3>>,
    /// Points indexed per snapshot (after dropping non-finite ones).
    sizes: Vec<usize>,
    /// Non-finite points dropped from the snapshots, over all of them.
    dropped_non_finite: usize,
    radius_sq_m2: f32,
    ephemeral_max_pp: f32,
}

impl std::fmt::Debug for Traversals {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Traversals")
            .field("sizes", &self.sizes)
            .field("dropped_non_finite", &self.dropped_non_finite)
            .field("radius_sq_m2", &self.radius_sq_m2)
            .field("ephemeral_max_pp", &self.ephemeral_max_pp)
            .finish()
    }
}

impl Traversals {
    /// Indexes `T >= 2` snapshot clouds (site frame, metres). Non-finite points are dropped (and
    /// counted, see [`Self::dropped_non_finite`]); a snapshot left empty is an error.
    pub fn new(snapshots: Vec<Vec<[f32; 3]>>, params: &PpParams) -> Result<Self, ModestError> {
        params.validate()?;
        if snapshots.len() < 2 {
            return Err(ModestError::TooFewTraversals {
                got: snapshots.len(),
            });
        }
        let mut trees = Vec::with_capacity(snapshots.len());
        let mut sizes = Vec::with_capacity(snapshots.len());
        let mut dropped_non_finite = 0;
        for (index, mut points) in snapshots.into_iter().enumerate() {
            let before = points.len();
            points.retain(|p| p.iter().all(|c| c.is_finite()));
            dropped_non_finite += before - points.len();
            if points.is_empty() {
                return Err(ModestError::EmptySnapshot { index });
            }
            let tree =
                ImmutableKdTree::new_from_slice(&points).map_err(|e| ModestError::Index {
                    index,
                    reason: e.to_string(),
                })?;
            sizes.push(points.len());
            trees.push(tree);
        }
        Ok(Self {
            trees,
            sizes,
            dropped_non_finite,
            radius_sq_m2: params.radius_m * params.radius_m,
            ephemeral_max_pp: params.ephemeral_max_pp,
        })
    }

    /// Number of traversals `T`.
    pub fn traversal_count(&self) -> usize {
        self.trees.len()
    }

    /// Points indexed per snapshot, after dropping non-finite ones.
    pub fn snapshot_sizes(&self) -> &[usize] {
        &self.sizes
    }

    /// Non-finite points dropped from the snapshots, over all of them.
    pub fn dropped_non_finite(&self) -> usize {
        self.dropped_non_finite
    }

    /// `N_t(point)` for every traversal `t`: indexed points within the radius (inclusive).
    /// All zero for a non-finite point.
    pub fn neighbour_counts(&self, point: &[f32; 3]) -> Vec<u32> {
        if !point.iter().all(|c| c.is_finite()) {
            return vec![0; self.trees.len()];
        }
        self.trees.iter().map(|t| self.count_in(t, point)).collect()
    }

    /// The PP score of each point, in input order: the normalised entropy of its neighbour counts
    /// over the traversals, in `[0, 1]`; 0 for a point without neighbours; NaN for a non-finite
    /// point (it has no neighbourhood, and is never ephemeral).
    pub fn pp_scores(&self, points: &[[f32; 3]]) -> Vec<f32> {
        points.par_iter().map(|p| self.pp_one(p)).collect()
    }

    /// True for each point whose PP is at most the ephemeral threshold (non-finite points: false).
    pub fn ephemeral_mask(&self, points: &[[f32; 3]]) -> Vec<bool> {
        points
            .par_iter()
            .map(|p| self.pp_one(p) <= self.ephemeral_max_pp)
            .collect()
    }

    fn pp_one(&self, point: &[f32; 3]) -> f32 {
        if !point.iter().all(|c| c.is_finite()) {
            return f32::NAN;
        }
        // H = ln S - (sum_t N_t ln N_t) / S, streamed without a per-point buffer.
        let (mut sum, mut n_ln_n) = (0.0_f64, 0.0_f64);
        for t in &self.trees {
            let n = f64::from(self.count_in(t, point));
            if n > 0.0 {
                sum += n;
                n_ln_n += n * n.ln();
            }
        }
        normalised_entropy(sum, n_ln_n, self.trees.len())
    }

    fn count_in(&self, tree: &ImmutableKdTree<f32, 3>, point: &[f32; 3]) -> u32 {
        let mut n = 0_u32;
        tree.query(point)
            .within::<SquaredEuclidean<f32>>(self.radius_sq_m2)
            .unsorted()
            .without_items()
            .without_distances()
            .visit(|_| n += 1);
        n
    }
}

/// The PP score of one point from its per-traversal neighbour counts: `H(P) / ln T` with
/// `P_t = N_t / sum N_t`, in `[0, 1]`; 0 when every count is 0 or fewer than 2 counts are given.
pub fn pp_from_counts(counts: &[u32]) -> f32 {
    let (mut sum, mut n_ln_n) = (0.0_f64, 0.0_f64);
    for &c in counts {
        if c > 0 {
            let n = f64::from(c);
            sum += n;
            n_ln_n += n * n.ln();
        }
    }
    normalised_entropy(sum, n_ln_n, counts.len())
}

fn normalised_entropy(sum: f64, n_ln_n: f64, traversals: usize) -> f32 {
    if sum <= 0.0 || traversals < 2 {
        return 0.0;
    }
    let h = sum.ln() - n_ln_n / sum;
    (h / (traversals as f64).ln()).clamp(0.0, 1.0) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Seed of the random cloud of the differential test.
    const DIFF_SEED: u64 = 0x0DE5_7000;
    /// Seed of the sensor noise in the synthetic scenes.
    const SCENE_SEED: u64 = 0x5CE9_E001;

    /// A wall in the plane x = 10, 4 m wide and 3 m high, sampled every 0.1 m with a little noise.
    fn wall(rng: &mut ChaCha8Rng) -> Vec<[f32; 3]> {
        let mut pts = Vec::new();
        for iy in 0..40 {
            for iz in 0..30 {
                pts.push([
                    10.0 + rng.gen_range(-0.02..0.02),
                    iy as f32 * 0.1 - 2.0 + rng.gen_range(-0.02..0.02),
                    iz as f32 * 0.1 + rng.gen_range(-0.02..0.02),
                ]);
            }
        }
        pts
    }

    /// A car-sized box surface (top and one side) around (x, y), sampled every 0.1 m.
    fn car(x: f32, y: f32) -> Vec<[f32; 3]> {
        let mut pts = Vec::new();
        for il in 0..45 {
            for iw in 0..18 {
                pts.push([x + il as f32 * 0.1, y + iw as f32 * 0.1, 1.5]);
            }
            for ih in 0..15 {
                pts.push([x + il as f32 * 0.1, y, ih as f32 * 0.1]);
            }
        }
        pts
    }

    fn three_snapshots_with_car_in_first() -> (Vec<Vec<[f32; 3]>>, Vec<[f32; 3]>) {
        let mut rng = ChaCha8Rng::seed_from_u64(SCENE_SEED);
        let mut s0 = wall(&mut rng);
        let car_pts = car(-5.0, 3.0);
        s0.extend(&car_pts);
        let s1 = wall(&mut rng);
        let s2 = wall(&mut rng);
        (vec![s0, s1, s2], car_pts)
    }

    #[test]
    fn wall_in_every_snapshot_is_persistent() {
        let (snapshots, _) = three_snapshots_with_car_in_first();
        let tr = Traversals::new(snapshots, &PpParams::default()).expect("valid");
        let mut rng = ChaCha8Rng::seed_from_u64(SCENE_SEED + 1);
        // Interior points of a fresh wall scan (away from the edges, where counts thin out).
        let query: Vec<[f32; 3]> = wall(&mut rng)
            .into_iter()
            .filter(|p| p[1].abs() < 1.5 && p[2] > 0.5 && p[2] < 2.5)
            .collect();
        let pp = tr.pp_scores(&query);
        let min = pp.iter().copied().fold(f32::INFINITY, f32::min);
        assert!(min > 0.9, "min wall PP {min}");
        assert!(tr.ephemeral_mask(&query).iter().all(|&e| !e));
    }

    #[test]
    fn car_in_one_snapshot_only_is_ephemeral() {
        let (snapshots, car_pts) = three_snapshots_with_car_in_first();
        let tr = Traversals::new(snapshots, &PpParams::default()).expect("valid");
        let pp = tr.pp_scores(&car_pts);
        let max = pp.iter().copied().fold(0.0_f32, f32::max);
        assert!(max < 1e-6, "max car PP {max}");
        assert!(tr.ephemeral_mask(&car_pts).iter().all(|&e| e));
    }

    #[test]
    fn point_without_neighbours_is_ephemeral() {
        let (snapshots, _) = three_snapshots_with_car_in_first();
        let tr = Traversals::new(snapshots, &PpParams::default()).expect("valid");
        let lonely = [[100.0, -100.0, 5.0]];
        assert_eq!(tr.neighbour_counts(&lonely[0]), vec![0, 0, 0]);
        assert_eq!(tr.pp_scores(&lonely), vec![0.0]);
        assert_eq!(tr.ephemeral_mask(&lonely), vec![true]);
    }

    #[test]
    fn pp_matches_brute_force_counts_on_random_cloud() {
        let mut rng = ChaCha8Rng::seed_from_u64(DIFF_SEED);
        let params = PpParams {
            radius_m: 0.8,
            ..PpParams::default()
        };
        let cloud = |n: usize, rng: &mut ChaCha8Rng| -> Vec<[f32; 3]> {
            (0..n)
                .map(|_| {
                    [
                        rng.gen_range(-5.0..5.0),
                        rng.gen_range(-5.0..5.0),
                        rng.gen_range(-1.0..1.0),
                    ]
                })
                .collect()
        };
        let snapshots: Vec<_> = [900, 1500, 600, 1200]
            .iter()
            .map(|&n| cloud(n, &mut rng))
            .collect();
        let query = cloud(2000, &mut rng);
        let tr = Traversals::new(snapshots.clone(), &params).expect("valid");
        let pp = tr.pp_scores(&query);
        let r_sq = params.radius_m * params.radius_m;
        let mut nontrivial = 0;
        for (p, &got) in query.iter().zip(&pp) {
            let counts: Vec<u32> = snapshots
                .iter()
                .map(|s| {
                    s.iter()
                        .filter(|q| {
                            let d: f32 = (0..3).map(|k| (p[k] - q[k]) * (p[k] - q[k])).sum();
                            d <= r_sq
                        })
                        .count() as u32
                })
                .collect();
            assert_eq!(tr.neighbour_counts(p), counts);
            // Oracle: the textbook entropy, term by term, in f64.
            let s: f64 = counts.iter().map(|&c| f64::from(c)).sum();
            let want = if s == 0.0 {
                0.0
            } else {
                let h: f64 = counts
                    .iter()
                    .filter(|&&c| c > 0)
                    .map(|&c| {
                        let q = f64::from(c) / s;
                        -q * q.ln()
                    })
                    .sum();
                h / (counts.len() as f64).ln()
            };
            assert!((f64::from(got) - want).abs() < 1e-5, "{got} vs {want}");
            if want > 0.05 && want < 0.95 {
                nontrivial += 1;
            }
        }
        // The cloud must exercise intermediate scores, not only 0 and 1.
        assert!(nontrivial > 200, "only {nontrivial} intermediate scores");
    }

    #[test]
    fn pp_scores_do_not_depend_on_thread_count() {
        let (snapshots, car_pts) = three_snapshots_with_car_in_first();
        let tr = Traversals::new(snapshots.clone(), &PpParams::default()).expect("valid");
        let mut query = car_pts;
        query.extend(snapshots[1].iter().copied());
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .expect("pool")
            .install(|| tr.pp_scores(&query));
        let many = tr.pp_scores(&query);
        assert_eq!(
            one.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            many.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        );
    }

    #[test]
    fn fewer_than_two_traversals_is_an_error() {
        let p = PpParams::default();
        assert_eq!(
            Traversals::new(vec![], &p).err(),
            Some(ModestError::TooFewTraversals { got: 0 })
        );
        assert_eq!(
            Traversals::new(vec![vec![[0.0; 3]]], &p).err(),
            Some(ModestError::TooFewTraversals { got: 1 })
        );
    }

    #[test]
    fn all_nan_snapshot_is_an_error() {
        let p = PpParams::default();
        let s = vec![vec![[0.0; 3]], vec![[f32::NAN, 0.0, 0.0]]];
        assert_eq!(
            Traversals::new(s, &p).err(),
            Some(ModestError::EmptySnapshot { index: 1 })
        );
    }

    #[test]
    fn nan_points_are_dropped_from_snapshots_and_scored_nan() {
        let p = PpParams::default();
        let s = vec![
            vec![[0.0; 3], [f32::NAN, 1.0, 1.0], [0.0, f32::INFINITY, 0.0]],
            vec![[0.05, 0.0, 0.0], [1.0, f32::NAN, 0.0]],
        ];
        let tr = Traversals::new(s, &p).expect("finite points remain");
        assert_eq!(tr.dropped_non_finite(), 3);
        assert_eq!(tr.snapshot_sizes(), &[1, 1]);
        let q = [
            [0.0; 3],
            [f32::NAN, 0.0, 0.0],
            [0.0, 0.0, f32::NEG_INFINITY],
        ];
        let pp = tr.pp_scores(&q);
        assert!((pp[0] - 1.0).abs() < 1e-6, "{}", pp[0]);
        assert!(pp[1].is_nan() && pp[2].is_nan());
        assert_eq!(tr.ephemeral_mask(&q), vec![false, false, false]);
        assert_eq!(tr.neighbour_counts(&q[1]), vec![0, 0]);
    }

    #[test]
    fn out_of_range_params_name_the_key() {
        let bad = [
            (
                PpParams {
                    radius_m: 0.0,
                    ..PpParams::default()
                },
                "radius_m",
            ),
            (
                PpParams {
                    radius_m: f32::NAN,
                    ..PpParams::default()
                },
                "radius_m",
            ),
            (
                PpParams {
                    ephemeral_max_pp: 1.5,
                    ..PpParams::default()
                },
                "ephemeral_max_pp",
            ),
            (
                PpParams {
                    cluster_pp_percentile: -1.0,
                    ..PpParams::default()
                },
                "cluster_pp_percentile",
            ),
            (
                PpParams {
                    cluster_max_percentile_pp: f32::INFINITY,
                    ..PpParams::default()
                },
                "cluster_max_percentile_pp",
            ),
        ];
        for (p, key) in bad {
            match p.validate() {
                Err(ModestError::InvalidParam { key: k, .. }) => assert_eq!(k, key),
                other => panic!("{key}: {other:?}"),
            }
        }
        assert_eq!(PpParams::default().validate(), Ok(()));
    }

    #[test]
    fn counts_give_textbook_entropy_values() {
        assert_eq!(pp_from_counts(&[0, 0, 0]), 0.0);
        assert_eq!(pp_from_counts(&[7, 0, 0]), 0.0);
        assert!((pp_from_counts(&[4, 4, 4]) - 1.0).abs() < 1e-6);
        // One traversal of three missing: ln 2 / ln 3.
        let want = (2.0_f64.ln() / 3.0_f64.ln()) as f32;
        assert!((pp_from_counts(&[5, 5, 0]) - want).abs() < 1e-6);
        assert_eq!(pp_from_counts(&[9]), 0.0);
    }

    #[test]
    fn cluster_kept_when_its_low_percentile_is_ephemeral() {
        let p = PpParams::default();
        // 30% of the points ephemeral: the 20th percentile is 0.0, kept.
        let mostly_static: Vec<f32> = (0..10).map(|i| if i < 3 { 0.0 } else { 1.0 }).collect();
        assert!(p.keeps_cluster(&mostly_static));
        // 10% ephemeral: the 20th percentile interpolates to 0.8 (> 0.7), dropped.
        let background: Vec<f32> = (0..11).map(|i| if i < 1 { 0.0 } else { 0.8 }).collect();
        assert!(!p.keeps_cluster(&background));
        assert!(!p.keeps_cluster(&[]));
        assert!(!p.keeps_cluster(&[f32::NAN]));
    }
}
