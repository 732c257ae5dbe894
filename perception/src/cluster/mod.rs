//! Clustering: exact grid DBSCAN ([`dbscan()`]) and the paper's multi-scale clustering ([`multiscale`]).
//!
//! Everything works on point indices into an `&[[f32; 3]]` (a [`crate::cloud::Cloud`]'s `xyz`) so that
//! multi-scale runs cluster the remaining points without copying the cloud.

pub mod dbscan;
pub mod multiscale;
pub mod synthetic;

pub use dbscan::{ClusterError, Clustering, DbscanParams, NOISE, dbscan};
pub use multiscale::{MultiScaleParams, ScaleCluster, Verdict, multi_scale_clusters};
