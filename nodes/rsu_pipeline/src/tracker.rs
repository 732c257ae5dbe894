//! The tracker core: discovered-object frames in, tracked and online-refined objects out.
//!
//! ```text
//! DiscoveredObjectArray ─► 3D Kalman tracker (GIoU association) ─► [online refinement]
//!   ─► TrackedObjectArray (track id, box, velocity, score, attribute)
//! ```
//!
//! Causal: every output is for the frame just given. Without online refinement the output is the
//! tracker's filtered state (the `tracked` method); with it, the refined boxes (`online`).

use rsu_msgs::rsu::{DiscoveredObjectArray, TrackedObjectArray};
use rsu_perception::refine::{LabelStages, Labeler, RefineError, RefineParams};
use rsu_perception::track::TrackerParams;

use crate::convert::{MessageError, from_discovered_msg, tracked_from_refined, tracked_from_track};

/// Errors of the tracker and recorder cores.
#[derive(Debug, thiserror::Error)]
pub enum TrackCoreError {
    /// The input message does not hold what the core reads.
    #[error("frame {stamp_ns}: {source}")]
    Message {
        /// The frame's stamp, nanoseconds.
        stamp_ns: i64,
        /// What is wrong.
        source: MessageError,
    },
    /// The tracker or refinement refused the frame or its parameters.
    #[error("frame {stamp_ns}: {source}")]
    Refine {
        /// The frame's stamp, nanoseconds (`i64::MIN` for parameters).
        stamp_ns: i64,
        /// What is wrong.
        source: RefineError,
    },
}

impl TrackCoreError {
    pub(crate) fn params(source: RefineError) -> Self {
        Self::Refine {
            stamp_ns: i64::MIN,
            source,
        }
    }
}

/// The tracker core: the tracker and, when enabled, online refinement.
#[derive(Debug, Clone)]
pub struct TrackerCore {
    labeler: Labeler,
    online: bool,
    /// The refinement's stationary speed, which the tracked objects' attributes use too.
    stationary_speed_mps: f64,
}

impl TrackerCore {
    /// A tracker core; `online` adds online refinement (else the output is the Kalman state).
    pub fn new(
        tracker: TrackerParams,
        refine: RefineParams,
        online: bool,
    ) -> Result<Self, TrackCoreError> {
        let stationary_speed_mps = refine.stationary_speed_mps;
        let stages = LabelStages {
            online,
            offline: false,
        };
        let labeler = Labeler::new(tracker, refine, stages).map_err(TrackCoreError::params)?;
        Ok(Self {
            labeler,
            online,
            stationary_speed_mps,
        })
    }

    /// Tracks one frame (stamps strictly increasing); returns its tracked objects, by track id.
    pub fn push(
        &mut self,
        msg: &DiscoveredObjectArray,
    ) -> Result<TrackedObjectArray, TrackCoreError> {
        let stamp_ns = msg.header.stamp.to_nanos();
        let frame = from_discovered_msg(msg)
            .map_err(|source| TrackCoreError::Message { stamp_ns, source })?;
        let out = self
            .labeler
            .push(frame.stamp_ns, frame.objects)
            .map_err(|source| TrackCoreError::Refine { stamp_ns, source })?;
        let mut objects: Vec<_> = if self.online {
            out.online.iter().map(tracked_from_refined).collect()
        } else {
            out.tracked
                .iter()
                .map(|o| tracked_from_track(o, self.stationary_speed_mps))
                .collect()
        };
        objects.sort_by_key(|o| o.track_id);
        Ok(TrackedObjectArray {
            header: msg.header.clone(),
            objects,
        })
    }
}
