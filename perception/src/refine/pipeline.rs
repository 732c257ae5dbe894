//! The labelling stages after discovery as one streaming pipeline ([`Labeler`]: the tracker,
//! online refinement, offline refinement of each tracklet once its track has ended), and the
//! whole pipeline over a sequence ([`run_sequence`]), each result as a nuScenes detection file.

use std::collections::{BTreeMap, VecDeque};

use crate::discovery::{DiscoveredObject, Discoverer, DiscoveryParams, SyncFrame};
use crate::labels::{DetectionBox, DetectionFile, VEHICLE};
use crate::track::{Detection, TrackOutput, Tracker, TrackerParams, Tracklet};

use super::offline::refine_tracklets;
use super::traffic::TrafficField;
use super::{
    FrameObjects, HeadingSource, MotionState, OnlineRefiner, RefineError, RefineParams, RefinedBox,
    RefinedTrack,
};

/// Which stages a [`Labeler`] runs after the tracker.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LabelStages {
    /// Online (causal) refinement of every frame's confirmed tracks.
    pub online: bool,
    /// Offline refinement of every tracklet once its track has ended.
    pub offline: bool,
}

/// What one [`Labeler::push`] produces.
#[derive(Debug, Clone, Default)]
pub struct FrameLabels {
    /// The tracker's confirmed tracks after this frame.
    pub tracked: Vec<TrackOutput>,
    /// Online refinement of this frame (empty unless [`LabelStages::online`]).
    pub online: Vec<RefinedBox>,
    /// The tracklets whose tracks ended at this frame (their boxes are for earlier frames).
    pub finished: Vec<Tracklet>,
    /// Offline refinement of `finished` (empty unless [`LabelStages::offline`]; tracklets
    /// shorter than the length filter have none).
    pub offline: Vec<RefinedTrack>,
    /// Seconds spent in the tracker, online refinement and offline refinement, by the clock
    /// given to [`Labeler::push_timed`] (zero from [`Labeler::push`]).
    pub stage_s: [f64; 3],
}

/// The stages after discovery, frame by frame: the tracker, online refinement, and offline
/// refinement of each tracklet as soon as its track ends, so a long bag streams. Offline, the
/// labeler keeps the frames a live track's history reaches back to, and of each kept frame only
/// the objects some track matched (the others' points are dropped, their slots stay so detection
/// indices hold): memory follows the longest live track, not the bag. The refined tracks equal
/// [`refine_offline`](super::refine_offline) over [`Tracker::finish`]'s tracklets; they come out in the order the
/// tracks end, except that with `traffic_context` the tracks whose heading is not resolved wait
/// (as boxes, without their points) for [`Labeler::finish`], where the traffic of the whole
/// recording orients them.
#[derive(Debug, Clone)]
pub struct Labeler {
    tracker: Tracker,
    online: Option<OnlineRefiner>,
    offline: Option<(RefineParams, VecDeque<FrameObjects>)>,
    /// The resolved tracks' traffic so far, and the unresolved tracks waiting for all of it.
    traffic: TrafficField,
    unresolved: Vec<RefinedTrack>,
}

impl Labeler {
    /// A labeler with validated parameters running `stages`.
    pub fn new(
        tracker: TrackerParams,
        refine: RefineParams,
        stages: LabelStages,
    ) -> Result<Self, RefineError> {
        refine.validate()?;
        let mut tracker = Tracker::new(tracker)?;
        // Offline, short tracklets are labeled (scored down): hand over the unconfirmed too.
        tracker
            .keep_unconfirmed_tracklets(stages.offline && refine.short_tracklet_score_factor > 0.0);
        Ok(Self {
            tracker,
            online: if stages.online {
                Some(OnlineRefiner::new(refine)?)
            } else {
                None
            },
            offline: stages.offline.then(|| (refine, VecDeque::new())),
            traffic: TrafficField::new(),
            unresolved: Vec::new(),
        })
    }

    /// Frames held for offline refinement.
    pub fn buffered_frames(&self) -> usize {
        self.offline.as_ref().map_or(0, |(_, f)| f.len())
    }

    /// With offline refinement: frames stamped before this will get no more labels (every
    /// tracklet that reaches back to them has been released); `i64::MAX` when nothing is held.
    /// Without offline refinement: `None`. A recorder can write those frames as final.
    pub fn settled_before_ns(&self) -> Option<i64> {
        let (_, frames) = self.offline.as_ref()?;
        let held = frames.front().map_or(i64::MAX, |f| f.stamp_ns);
        let waiting = self
            .unresolved
            .iter()
            .flat_map(|t| t.boxes.iter().map(|b| b.stamp_ns))
            .min()
            .unwrap_or(i64::MAX);
        Some(held.min(waiting))
    }

    /// Object points held for offline refinement.
    pub fn buffered_points(&self) -> usize {
        self.offline.as_ref().map_or(0, |(_, frames)| {
            frames
                .iter()
                .flat_map(|f| f.objects.iter())
                .map(|o| o.points.len())
                .sum()
        })
    }

    /// Tracks, updates and refines one frame (stamps strictly increasing).
    pub fn push(
        &mut self,
        stamp_ns: i64,
        objects: Vec<DiscoveredObject>,
    ) -> Result<FrameLabels, RefineError> {
        self.push_timed(stamp_ns, objects, &mut || 0.0)
    }

    /// [`Self::push`], timing each stage with `clock_s` (seconds; the library reads no clock).
    pub fn push_timed(
        &mut self,
        stamp_ns: i64,
        mut objects: Vec<DiscoveredObject>,
        clock_s: &mut dyn FnMut() -> f64,
    ) -> Result<FrameLabels, RefineError> {
        let t0 = clock_s();
        let detections: Vec<Detection> = objects
            .iter()
            .enumerate()
            .map(|(i, o)| Detection::from_discovered(o, i))
            .collect();
        let tracked = self.tracker.update(stamp_ns, &detections)?;
        let t1 = clock_s();
        let online = match &mut self.online {
            Some(r) => r.update(stamp_ns, &tracked, &objects),
            None => Vec::new(),
        };
        let t2 = clock_s();
        let finished = self.tracker.drain_finished();
        let mut offline = Vec::new();
        if let Some((params, frames)) = &mut self.offline {
            let matched = self.tracker.matched_detections();
            for (i, o) in objects.iter_mut().enumerate() {
                if matched.binary_search(&i).is_err() {
                    o.points = Vec::new();
                    o.point_time_s = Vec::new();
                }
            }
            frames.push_back(FrameObjects { stamp_ns, objects });
            let refined = refine_tracklets(&finished, frames.make_contiguous(), params)?;
            let oldest = self.tracker.oldest_live_stamp_ns().unwrap_or(i64::MAX);
            while frames.front().is_some_and(|f| f.stamp_ns < oldest) {
                frames.pop_front();
            }
            offline = release(params, refined, &mut self.traffic, &mut self.unresolved);
        }
        let t3 = clock_s();
        Ok(FrameLabels {
            tracked,
            online,
            finished,
            offline,
            stage_s: [t1 - t0, t2 - t1, t3 - t2],
        })
    }

    /// Ends the sequence: the tracklets still open (live tracks and any not yet handed over),
    /// sorted by id, and their offline refinement, followed by the tracks that waited for the
    /// traffic context (by id).
    pub fn finish(mut self) -> Result<(Vec<Tracklet>, Vec<RefinedTrack>), RefineError> {
        let tracklets = self.tracker.finish();
        let Some((params, frames)) = self.offline.take() else {
            return Ok((tracklets, Vec::new()));
        };
        let frames: Vec<FrameObjects> = frames.into_iter().collect();
        let refined = refine_tracklets(&tracklets, &frames, &params)?;
        let mut out = release(&params, refined, &mut self.traffic, &mut self.unresolved);
        let mut waiting = self.unresolved;
        waiting.sort_by_key(|t| t.track_id);
        self.traffic.orient_all(&mut waiting);
        out.extend(waiting);
        Ok((tracklets, out))
    }
}

/// Of `refined`, returns the tracks that need no traffic context (all of them without
/// `traffic_context`), adding their traffic to `traffic`, and moves the others to `waiting`.
fn release(
    params: &RefineParams,
    refined: Vec<RefinedTrack>,
    traffic: &mut TrafficField,
    waiting: &mut Vec<RefinedTrack>,
) -> Vec<RefinedTrack> {
    let mut out = Vec::with_capacity(refined.len());
    for t in refined {
        if params.traffic_context && !t.heading_resolved {
            waiting.push(t);
        } else {
            traffic.add_track(&t, params.heading_min_speed_mps);
            out.push(t);
        }
    }
    out
}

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
    /// Offline refinement of the whole sequence (of each tracklet as its track ended, and of the
    /// rest at the end).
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
        category: None,
        heading_source: Some(HeadingSource::Unresolved.name().to_string()),
    }
}

/// The label of a tracker output: the Kalman state, and the motion attribute from its speed
/// (slower than `stationary_speed_mps` is stopped once the tracker has resolved the heading from
/// motion, else parked).
pub fn track_box(stamp_ns: i64, o: &TrackOutput, stationary_speed_mps: f64) -> DetectionBox {
    let b = &o.bbox;
    DetectionBox {
        sample_token: DetectionFile::token(stamp_ns),
        translation: b.center_m,
        size: [b.width_m, b.length_m, b.height_m],
        rotation: DetectionBox::rotation_from_yaw(b.yaw_rad),
        velocity: [o.velocity_mps[0], o.velocity_mps[1]],
        detection_name: VEHICLE.to_string(),
        detection_score: o.score,
        attribute_name: MotionState::classify(
            o.velocity_mps[0].hypot(o.velocity_mps[1]),
            o.heading_resolved,
            stationary_speed_mps,
        )
        .attribute_name()
        .to_string(),
        track_id: Some(o.id.to_string()),
        num_pts: None,
        category: None,
        // The tracker's messages carry no heading source: the labels of the tracked and online
        // methods come from them, so they carry none either.
        heading_source: None,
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
    let mut labeler = Labeler::new(
        params.tracker,
        params.refine,
        LabelStages {
            online: true,
            offline: true,
        },
    )?;
    let mut times = StageTimes::default();
    let mut stamps_ns = Vec::new();
    let mut kept: Vec<FrameObjects> = Vec::new();
    let (mut disc_boxes, mut track_boxes, mut online_boxes) = (Vec::new(), Vec::new(), Vec::new());
    let (mut tracklets, mut offline_tracks) = (Vec::new(), Vec::new());
    for frame in frames {
        let t0 = clock_s();
        let (objects, _) = discoverer.process(&frame);
        let t1 = clock_s();
        kept.push(FrameObjects {
            stamp_ns: frame.stamp_ns,
            objects: objects.clone(),
        });
        let out = labeler.push_timed(frame.stamp_ns, objects, clock_s)?;
        let [track_s, online_s, offline_s] = out.stage_s;
        times.frames += 1;
        times.discovery_s += t1 - t0;
        times.tracking_s += track_s;
        times.online_s += online_s;
        times.offline_s += offline_s;
        times.max_track_online_frame_s = times.max_track_online_frame_s.max(track_s + online_s);
        let objects = &kept[kept.len() - 1].objects;
        disc_boxes.extend(objects.iter().map(|o| discovery_box(frame.stamp_ns, o)));
        track_boxes.extend(
            out.tracked
                .iter()
                .map(|o| track_box(frame.stamp_ns, o, params.refine.stationary_speed_mps)),
        );
        online_boxes.extend(out.online.iter().map(|b| DetectionBox {
            heading_source: None, // as `track_box`
            ..b.detection_box()
        }));
        tracklets.extend(out.finished);
        offline_tracks.extend(out.offline);
        stamps_ns.push(frame.stamp_ns);
    }
    let t0 = clock_s();
    let (rest, refined) = labeler.finish()?;
    times.offline_s += clock_s() - t0;
    tracklets.extend(rest);
    tracklets.sort_by_key(|t| t.id);
    offline_tracks.extend(refined);
    offline_tracks.sort_by_key(|t| t.track_id);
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
