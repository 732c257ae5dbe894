//! The whole labelling pipeline over a sequence: discovery, tracking, online and offline
//! refinement, each result as a nuScenes detection file.

use std::collections::BTreeMap;

use crate::discovery::{DiscoveredObject, Discoverer, DiscoveryParams, SyncFrame};
use crate::labels::{DetectionBox, DetectionFile, VEHICLE};
use crate::track::{Detection, TrackOutput, Tracker, TrackerParams, Tracklet};

use super::{FrameObjects, OnlineRefiner, RefineError, RefineParams, RefinedTrack, refine_offline};

/// Parameters of [`run_sequence`].
#[derive(Debug, Clone, PartialEq)]
pub struct PipelineParams {
    /// Object discovery.
    pub discovery: DiscoveryParams,
    /// Sensors of the site (for the discovery score).
    pub num_sensors: u32,
    /// The tracker.
    pub tracker: TrackerParams,
    /// Refinement, online and offline.
    pub refine: RefineParams,
}

/// Time spent per stage over the sequence, seconds, as measured by the caller's clock.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StageTimes {
    /// Frames processed.
    pub frames: usize,
    /// Discovery, all frames.
    pub discovery_s: f64,
    /// Tracker updates, all frames.
    pub tracking_s: f64,
    /// Online refinement, all frames.
    pub online_s: f64,
    /// The slowest frame of tracking plus online refinement.
    pub max_track_online_frame_s: f64,
    /// Offline refinement of the whole sequence.
    pub offline_s: f64,
}

/// Everything [`run_sequence`] produces.
#[derive(Debug, Clone)]
pub struct SequenceResult {
    /// Frame stamps, in order.
    pub stamps_ns: Vec<i64>,
    /// The discovered objects of every frame (what tracklets point into).
    pub frames: Vec<FrameObjects>,
    /// The tracker's confirmed tracklets.
    pub tracklets: Vec<Tracklet>,
    /// Discovery alone (heading modulo pi, no velocity).
    pub discovery: DetectionFile,
    /// The tracker's confirmed outputs per frame (with track ids and Kalman velocity).
    pub tracked: DetectionFile,
    /// Online refinement.
    pub online: DetectionFile,
    /// Offline refinement.
    pub offline: DetectionFile,
    /// The refined tracks behind `offline`.
    pub offline_tracks: Vec<RefinedTrack>,
    /// Stage timings.
    pub times: StageTimes,
}

/// A detection file with a key for every stamp (possibly empty) and the given boxes.
pub fn labels_file(
    stamps_ns: &[i64],
    boxes: impl IntoIterator<Item = DetectionBox>,
) -> DetectionFile {
    let mut results: BTreeMap<String, Vec<DetectionBox>> = stamps_ns
        .iter()
        .map(|&s| (DetectionFile::token(s), Vec::new()))
        .collect();
    for b in boxes {
        results.entry(b.sample_token.clone()).or_default().push(b);
    }
    DetectionFile {
        meta: BTreeMap::new(),
        results,
    }
}

/// The label of a discovered object as discovery alone gives it.
pub fn discovery_box(stamp_ns: i64, o: &DiscoveredObject) -> DetectionBox {
    DetectionBox {
        sample_token: DetectionFile::token(stamp_ns),
        translation: o.fitted.centre,
        size: [o.fitted.width_m, o.fitted.length_m, o.fitted.height_m],
        rotation: DetectionBox::rotation_from_yaw(o.fitted.yaw),
        velocity: [0.0, 0.0],
        detection_name: VEHICLE.to_string(),
        detection_score: o.score,
        attribute_name: String::new(),
        track_id: None,
        num_pts: None,
    }
}

/// The label of a tracker output.
pub fn track_box(stamp_ns: i64, o: &TrackOutput) -> DetectionBox {
    let b = &o.bbox;
    DetectionBox {
        sample_token: DetectionFile::token(stamp_ns),
        translation: b.center_m,
        size: [b.width_m, b.length_m, b.height_m],
        rotation: DetectionBox::rotation_from_yaw(b.yaw_rad),
        velocity: [o.velocity_mps[0], o.velocity_mps[1]],
        detection_name: VEHICLE.to_string(),
        detection_score: o.score,
        attribute_name: String::new(),
        track_id: Some(o.id.to_string()),
        num_pts: None,
    }
}

/// Runs discovery, the tracker and online refinement frame by frame, then offline refinement of
/// the finished tracklets. `clock_s` returns a time in seconds (the caller's clock: the library
/// reads none); it only feeds [`StageTimes`], so `|| 0.0` gives the same labels.
pub fn run_sequence<I>(
    frames: I,
    params: &PipelineParams,
    clock_s: &mut dyn FnMut() -> f64,
) -> Result<SequenceResult, RefineError>
where
    I: IntoIterator<Item = SyncFrame>,
{
    let mut discoverer = Discoverer::new(params.discovery.clone(), params.num_sensors)?;
    let mut tracker = Tracker::new(params.tracker)?;
    let mut online = OnlineRefiner::new(params.refine)?;
    let mut times = StageTimes::default();
    let mut stamps_ns = Vec::new();
    let mut kept: Vec<FrameObjects> = Vec::new();
    let (mut disc_boxes, mut track_boxes, mut online_boxes) = (Vec::new(), Vec::new(), Vec::new());
    for frame in frames {
        let t0 = clock_s();
        let (objects, _) = discoverer.process(&frame);
        let t1 = clock_s();
        let detections: Vec<Detection> = objects
            .iter()
            .enumerate()
            .map(|(i, o)| Detection::from_discovered(o, i))
            .collect();
        let outputs = tracker.update(frame.stamp_ns, &detections)?;
        let t2 = clock_s();
        let refined = online.update(frame.stamp_ns, &outputs, &objects);
        let t3 = clock_s();
        times.frames += 1;
        times.discovery_s += t1 - t0;
        times.tracking_s += t2 - t1;
        times.online_s += t3 - t2;
        times.max_track_online_frame_s = times.max_track_online_frame_s.max(t3 - t1);
        disc_boxes.extend(objects.iter().map(|o| discovery_box(frame.stamp_ns, o)));
        track_boxes.extend(outputs.iter().map(|o| track_box(frame.stamp_ns, o)));
        online_boxes.extend(refined.iter().map(|b| b.detection_box()));
        stamps_ns.push(frame.stamp_ns);
        kept.push(FrameObjects {
            stamp_ns: frame.stamp_ns,
            objects,
        });
    }
    let tracklets = tracker.finish();
    let t0 = clock_s();
    let offline_tracks = refine_offline(&tracklets, &kept, &params.refine)?;
    times.offline_s = clock_s() - t0;
    let offline = labels_file(
        &stamps_ns,
        offline_tracks
            .iter()
            .flat_map(|t| t.boxes.iter().map(|b| b.detection_box())),
    );
    Ok(SequenceResult {
        discovery: labels_file(&stamps_ns, disc_boxes),
        tracked: labels_file(&stamps_ns, track_boxes),
        online: labels_file(&stamps_ns, online_boxes),
        offline,
        offline_tracks,
        stamps_ns,
        frames: kept,
        tracklets,
        times,
    })
}
