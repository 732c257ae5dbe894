//! The labeling methods: the paper's pipeline, its ablations and the baselines of its "object
//! discovery" table, each a preset of the discovery parameters and of the cores after discovery.

use rsu_perception::discovery::{Clusterer, DiscoveryParams};

/// A labeling method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Method {
    /// Multi-scale discovery, tracked, refined offline over whole tracklets (the recorder core).
    Refined,
    /// Multi-scale discovery, tracked, refined online (the tracker core with online refinement).
    Online,
    /// Multi-scale discovery and the tracker's filtered boxes (the tracker core alone).
    Tracked,
    /// Multi-scale clustering on the current frame (discovery alone).
    Multiscale,
    /// Multi-scale clustering on a 3-frame window aggregated as it is.
    Multiscale3f,
    /// Multi-scale clustering on a 3-frame window aligned by scene flow.
    Multiscale3fFlow,
    /// Single-scale DBSCAN on 1 frame (baseline).
    Dbscan1f,
    /// Single-scale DBSCAN on 2 aggregated frames (baseline).
    Dbscan2f,
    /// Single-scale DBSCAN on 3 aggregated frames (baseline).
    Dbscan3f,
    /// MODEST with 2 snapshots of the bag as traversals (baseline).
    Modest2t,
    /// MODEST with 3 snapshots as traversals (baseline).
    Modest3t,
}

/// The cores a method runs after discovery.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// The discovered boxes are the labels.
    Discovery,
    /// The tracker core; `online` adds online refinement.
    Tracker {
        /// Online refinement.
        online: bool,
    },
    /// The recorder core (offline refinement of whole tracklets).
    Recorder,
}

impl Method {
    /// Every method, default first (the order of `rsu demo`'s table).
    pub const ALL: [Method; 11] = [
        Method::Refined,
        Method::Online,
        Method::Tracked,
        Method::Multiscale,
        Method::Multiscale3f,
        Method::Multiscale3fFlow,
        Method::Dbscan1f,
        Method::Dbscan2f,
        Method::Dbscan3f,
        Method::Modest2t,
        Method::Modest3t,
    ];

    /// The name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Method::Refined => "refined",
            Method::Online => "online",
            Method::Tracked => "tracked",
            Method::Multiscale => "multiscale",
            Method::Multiscale3f => "multiscale-3f",
            Method::Multiscale3fFlow => "multiscale-3f-flow",
            Method::Dbscan1f => "dbscan-1f",
            Method::Dbscan2f => "dbscan-2f",
            Method::Dbscan3f => "dbscan-3f",
            Method::Modest2t => "modest-2t",
            Method::Modest3t => "modest-3t",
        }
    }

    /// The method of a command-line name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.name() == name)
    }

    /// What the method does, for `--help`.
    pub fn help(self) -> &'static str {
        match self {
            Method::Refined => {
                "multi-scale discovery on the current frame, tracked, then refined offline over \
                 whole tracklets (one size per object, re-solved poses, heading from motion, \
                 velocity): the full pipeline, today's best labels (see `rsu demo`)"
            }
            Method::Online => {
                "multi-scale discovery, tracked, refined online (causal, growing aggregate per track)"
            }
            Method::Tracked => {
                "multi-scale discovery and the tracker's filtered boxes (track ids, Kalman velocity)"
            }
            Method::Multiscale => {
                "multi-scale clustering on the current frame (discovery alone; without scene flow, \
                 aggregating earlier frames smears moving vehicles)"
            }
            Method::Multiscale3f => {
                "multi-scale clustering on a 3-frame window aggregated as it is (the paper's window, unaligned)"
            }
            Method::Multiscale3fFlow => {
                "multi-scale clustering on a 3-frame window, earlier frames aligned by scene flow \
                 (ICP-Flow) and every moving point deskewed to its frame's stamp"
            }
            Method::Dbscan1f => "single-scale DBSCAN on 1 frame (baseline)",
            Method::Dbscan2f => "single-scale DBSCAN on 2 aggregated frames (baseline)",
            Method::Dbscan3f => "single-scale DBSCAN on 3 aggregated frames (baseline)",
            Method::Modest2t => {
                "MODEST adapted to an RSU (baseline): 1-frame DBSCAN clusters kept when ephemeral \
                 by the persistence prior against 2 snapshots of the bag taken as traversals \
                 (offline only: an extra pass over the bag)"
            }
            Method::Modest3t => "MODEST with 3 snapshots as traversals (baseline; offline only)",
        }
    }

    /// Snapshots of the bag the MODEST baselines take as traversals.
    pub fn traversals(self) -> Option<usize> {
        match self {
            Method::Modest2t => Some(2),
            Method::Modest3t => Some(3),
            _ => None,
        }
    }

    /// The cores after discovery.
    pub fn stage(self) -> Stage {
        match self {
            Method::Refined => Stage::Recorder,
            Method::Online => Stage::Tracker { online: true },
            Method::Tracked => Stage::Tracker { online: false },
            _ => Stage::Discovery,
        }
    }

    /// The discovery parameters of the method; `flow` aligns the earlier frames of a multi-frame
    /// window by scene flow (always on for the `-flow` methods, meaningless for 1 frame).
    pub fn params(self, roi_range_m: f32, flow: bool) -> DiscoveryParams {
        self.apply(
            DiscoveryParams {
                roi_range_m,
                ..DiscoveryParams::default()
            },
            flow,
        )
    }

    /// The method's preset on top of `base` (e.g. from a params file): the method sets what
    /// distinguishes it, `clusterer` and `window_frames`, and turns scene flow on for the
    /// `-flow` methods; every other value stays `base`'s. Scene flow is on when `flow`, the
    /// method or `base` (a `flow` mapping in the file) asks for it, with `base`'s flow values if it
    /// has them.
    pub fn apply(self, base: DiscoveryParams, flow: bool) -> DiscoveryParams {
        let flow = flow || self == Method::Multiscale3fFlow || base.flow.is_some();
        let (clusterer, window_frames) = self.preset();
        DiscoveryParams {
            clusterer,
            window_frames,
            flow: flow.then(|| base.flow.unwrap_or_default()),
            ..base
        }
    }

    /// The clusterer and window length of the method.
    pub fn preset(self) -> (Clusterer, usize) {
        match self {
            Method::Refined | Method::Online | Method::Tracked | Method::Multiscale => {
                (Clusterer::MultiScale, 1)
            }
            Method::Multiscale3f | Method::Multiscale3fFlow => (Clusterer::MultiScale, 3),
            Method::Dbscan1f | Method::Modest2t | Method::Modest3t => (Clusterer::SingleScale, 1),
            Method::Dbscan2f => (Clusterer::SingleScale, 2),
            Method::Dbscan3f => (Clusterer::SingleScale, 3),
        }
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_name_parses_back_to_its_method() {
        for m in Method::ALL {
            assert_eq!(Method::from_name(m.name()), Some(m));
        }
        assert_eq!(Method::from_name("refine"), None);
    }

    #[test]
    fn the_default_discovery_params_are_the_refined_methods() {
        assert_eq!(
            Method::Refined.params(60.0, false),
            DiscoveryParams::default()
        );
    }

    #[test]
    fn every_preset_validates() {
        for m in Method::ALL {
            for flow in [false, true] {
                m.params(60.0, flow).validate().unwrap();
            }
        }
    }
}
