//! Multi-scale clustering ("scales from large to small", the paper's object discovery).
//!
//! A scale `s` means clustering the cloud scaled by `s` with a fixed `eps_m`, which equals DBSCAN with
//! `eps_m / s` on the original coordinates (the cloud is never copied or scaled). A *large* scale
//! therefore spreads points apart (a small effective radius): it separates vehicles parked close to
//! each other and keeps dense, well-sampled objects tight. Going from large to small scales grows the
//! radius, so sparse or far objects that fell apart into fragments at the large scale are gathered at
//! a smaller one.
//!
//! At each scale the remaining points are clustered and the caller's `judge` gives each cluster a
//! [`Verdict`] (typically: fit a box, apply the vehicle dimension filter). Accepted clusters are
//! emitted and their points (core and border) are removed before the next scale. Clusters to retry
//! stay in the pool, so their points get another chance with the larger radius of the next scale;
//! discarded clusters (recognised as something that is not an object, e.g. a see-through structure)
//! leave the pool without being emitted, so their fragments cannot come back at a finer scale.
//! After the last scale, whatever was not accepted is dropped.

use super::dbscan::{ClusterError, DbscanParams, dbscan};
use crate::params::{ParamError, at_least, positive};

/// Parameters of [`multi_scale_clusters`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MultiScaleParams {
    /// DBSCAN radius on the scaled cloud, metres (effective radius at scale `s`: `eps_m / s`).
    pub eps_m: f32,
    /// Minimum neighbourhood size for a core point (the point itself included), at every scale.
    pub min_points: usize,
    /// Scales in the order they are run, large to small (each finite and > 0).
    pub scales: Vec<f32>,
}

impl Default for MultiScaleParams {
    /// `eps_m = 1.0`, `min_points = 5`, scales `[2.0, 1.0, 0.5]`: effective radii 0.5, 1.0, 2.0 m.
    fn default() -> Self {
        Self {
            eps_m: 1.0,
            min_points: 5,
            scales: vec![2.0, 1.0, 0.5],
        }
    }
}

impl MultiScaleParams {
    /// Checks ranges; the error names the key, its value and the allowed range.
    pub fn validate(&self) -> Result<(), ParamError> {
        positive("eps_m", f64::from(self.eps_m))?;
        at_least("min_points", self.min_points as u64, 1)?;
        if self.scales.is_empty() {
            return Err(ParamError::new("scales", "[]", "at least one scale"));
        }
        for s in &self.scales {
            if !(s.is_finite() && *s > 0.0) {
                return Err(ParamError::new(
                    "scales",
                    format!("{:?}", self.scales),
                    "a list of finite scales > 0",
                ));
            }
        }
        Ok(())
    }
}

/// What the caller decides about one cluster at one scale.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Emit it and remove its points.
    Accept,
    /// Leave its points for the next scale.
    Retry,
    /// Remove its points without emitting it.
    Discard,
}

impl From<bool> for Verdict {
    /// `true` accepts, `false` retries.
    fn from(accepted: bool) -> Self {
        if accepted {
            Verdict::Accept
        } else {
            Verdict::Retry
        }
    }
}

/// One accepted cluster.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ScaleCluster {
    /// Index into [`MultiScaleParams::scales`] of the scale that produced it.
    pub scale_index: usize,
    /// Its points as indices into the cloud, ascending.
    pub point_indices: Vec<u32>,
}

/// Runs DBSCAN at each scale of `params` on the points of `subset` (all of `xyz` when `None`) that no
/// earlier scale accepted or discarded. `judge(point_indices, scale_index)` decides for each cluster
/// (its points ascending); it may return a [`Verdict`] or a `bool` (accept / retry). Output order: by
/// scale, then by canonical DBSCAN label (lowest point index), so it is deterministic.
pub fn multi_scale_clusters<F, V>(
    xyz: &[[f32; 3]],
    subset: Option<&[u32]>,
    params: &MultiScaleParams,
    mut judge: F,
) -> Result<Vec<ScaleCluster>, ClusterError>
where
    F: FnMut(&[u32], usize) -> V,
    V: Into<Verdict>,
{
    let mut remaining: Vec<u32> = match subset {
        Some(s) => s.to_vec(),
        None => (0..xyz.len() as u32).collect(),
    };
    let dbscan_params = DbscanParams {
        eps_m: params.eps_m,
        min_points: params.min_points,
    };
    let mut out = Vec::new();
    for (scale_index, &scale) in params.scales.iter().enumerate() {
        if remaining.is_empty() {
            break;
        }
        let clustering = dbscan(xyz, Some(&remaining), &dbscan_params, scale)?;
        let mut taken = vec![false; remaining.len()];
        for members in clustering.members() {
            let mut points: Vec<u32> = members.iter().map(|&pos| remaining[pos as usize]).collect();
            points.sort_unstable();
            let verdict = judge(&points, scale_index).into();
            if verdict != Verdict::Retry {
                for &pos in &members {
                    taken[pos as usize] = true;
                }
            }
            if verdict == Verdict::Accept {
                out.push(ScaleCluster {
                    scale_index,
                    point_indices: points,
                });
            }
        }
        let mut k = 0;
        remaining.retain(|_| {
            k += 1;
            !taken[k - 1]
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two dense blobs 0.9 m apart (edge to edge) plus a sparse blob with 0.9 m spacing.
    fn scene() -> Vec<[f32; 3]> {
        let mut xyz = Vec::new();
        for &cx in &[0.0f32, 1.6] {
            for i in 0..8 {
                for j in 0..8 {
                    xyz.push([cx + i as f32 * 0.1, j as f32 * 0.1, 0.0]);
                }
            }
        }
        for i in 0..4 {
            for j in 0..4 {
                xyz.push([10.0 + i as f32 * 0.9, j as f32 * 0.9, 0.0]);
            }
        }
        xyz
    }

    #[test]
    fn large_scale_splits_close_blobs_and_small_scale_gathers_sparse_blob() {
        let xyz = scene();
        let params = MultiScaleParams {
            eps_m: 1.0,
            min_points: 4,
            scales: vec![2.0, 1.0],
        };
        // Accept only clusters of 16 or 64 points (a blob each).
        let mut calls = Vec::new();
        let got = multi_scale_clusters(&xyz, None, &params, |pts, s| {
            calls.push((s, pts.len()));
            pts.len() == 64 || pts.len() == 16
        })
        .unwrap();
        assert_eq!(got.len(), 3);
        assert_eq!((got[0].scale_index, got[0].point_indices.len()), (0, 64));
        assert_eq!(got[0].point_indices[0], 0);
        assert_eq!((got[1].scale_index, got[1].point_indices[0]), (0, 64));
        // The sparse blob needs eps 1.0 (scale 1): 0.9 m spacing, 0.5 m radius at scale 2 leaves noise.
        assert_eq!((got[2].scale_index, got[2].point_indices.len()), (1, 16));
        // At scale 1 only the sparse blob was left to cluster: the dense blobs were removed.
        assert_eq!(calls.iter().filter(|c| c.0 == 1).count(), 1);
    }

    #[test]
    fn rejected_clusters_stay_for_the_next_scale() {
        let xyz = scene();
        let params = MultiScaleParams {
            eps_m: 1.0,
            min_points: 4,
            scales: vec![2.0, 1.0],
        };
        // Reject everything at scale 2; at scale 1 (eps 1.0) the two dense blobs merge into one.
        let got = multi_scale_clusters(&xyz, None, &params, |_, s| s == 1).unwrap();
        let sizes: Vec<usize> = got.iter().map(|c| c.point_indices.len()).collect();
        assert_eq!(sizes, vec![128, 16]);
        assert!(got.iter().all(|c| c.scale_index == 1));
    }

    #[test]
    fn discarded_clusters_do_not_come_back_at_the_next_scale() {
        let xyz = scene();
        let params = MultiScaleParams {
            eps_m: 1.0,
            min_points: 4,
            scales: vec![2.0, 1.0],
        };
        // Discard the first dense blob at scale 2, retry the rest: at scale 1 the second blob can no
        // longer merge with the first, and the first never reappears.
        let got = multi_scale_clusters(&xyz, None, &params, |pts, s| match (s, pts[0]) {
            (0, 0) => Verdict::Discard,
            (0, _) => Verdict::Retry,
            _ => Verdict::Accept,
        })
        .unwrap();
        let firsts: Vec<(usize, u32, usize)> = got
            .iter()
            .map(|c| (c.scale_index, c.point_indices[0], c.point_indices.len()))
            .collect();
        assert_eq!(firsts, vec![(1, 64, 64), (1, 128, 16)]);
    }

    #[test]
    fn subset_limits_the_points_clustered() {
        let xyz = scene();
        let subset: Vec<u32> = (64..xyz.len() as u32).collect();
        let got = multi_scale_clusters(
            &xyz,
            Some(&subset),
            &MultiScaleParams {
                scales: vec![2.0],
                ..Default::default()
            },
            |_, _| true,
        )
        .unwrap();
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].point_indices.first(), Some(&64));
        assert_eq!(got[0].point_indices.len(), 64);
    }
}
