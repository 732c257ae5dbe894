//! Multi-object tracking of discovered vehicles (AB3DMOT / ImmortalTracker style).
//!
//! Per frame, [`Tracker::update`]:
//! 1. checks the stamp (strictly increasing) and the detections (finite, positive extents); a bad
//!    frame is rejected whole and leaves the tracker unchanged;
//! 2. predicts every track to the frame's stamp with a constant-velocity Kalman filter over
//!    `[x, y, z, yaw, l, w, h, vx, vy, vz]`, whose step is the stamp gap in seconds (so dropped or
//!    late frames are handled); a new track starts at its detection with zero velocity and a large
//!    velocity covariance;
//! 3. drops tracks whose last matched detection is more than `max_age_s` old;
//! 4. associates tracks and detections by 3D GIoU ([`giou::giou_3d`]) with the optimal assignment
//!    ([`assign::min_cost_assignment`]) maximising the summed `GIoU - giou_threshold` over pairs at or
//!    above the gate;
//! 5. updates each matched track; the detection's yaw is known modulo pi (L-shape fitting), so it is
//!    first flipped by pi when it is more than pi/2 from the predicted yaw ([`kalman::align_yaw`]);
//! 6. deletes unmatched tracks once `max_age_s` has passed since their last match, and starts a track
//!    for every unmatched detection.
//!
//! Heading: a track's yaw is modulo pi until the track is confirmed and its horizontal speed exceeds
//! `heading_min_speed_mps`; from then on its heading is *resolved*: the yaw is flipped by pi whenever
//! it points against the velocity (checked at every update while the speed stays above the
//! threshold), and is reported in `(-pi, pi]`. Unresolved (stationary) tracks report the modulo-pi
//! yaw in `(-pi/2, pi/2]`. A resolved heading stays resolved when the vehicle stops (a car waiting
//! at a red light keeps its direction). When a flip happens, the track's history is re-aligned
//! backwards so the whole tracklet shares the resolved heading.
//!
//! Determinism: detections are processed in a canonical order (sorted by centre, extents, yaw,
//! score, points, then index), tracks are kept in id order, ids come from a counter starting at 1,
//! and no hash map is involved; the same input gives the same output, and a permutation of the
//! detections gives the same tracks (with the `detection` indices permuted accordingly).
//!
//! History: every track records one [`TrackletEntry`] per frame it is alive (matched or coasting).
//! Confirmed tracks become [`Tracklet`]s when they die ([`Tracker::drain_finished`]) or at the end
//! ([`Tracker::finish`]); trailing coasting entries (pure extrapolation) are trimmed. Unconfirmed
//! tracks leave no tracklet.

pub mod kalman;

pub use crate::geom::{assign, giou};

use serde::{Deserialize, Serialize};

use crate::boxfit::FittedBox;
use crate::discovery::DiscoveredObject;
use crate::geom::iou::RotatedBox;
use crate::params::ParamError;

pub use crate::geom::angle::{align_yaw, wrap_half_pi, wrap_pi};
pub use kalman::{MeasurementStd, ProcessNoise};

use kalman::{Kalman, Measurement, YAW};

/// Nanoseconds per second.
const NS_PER_S: f64 = 1e9;

/// One detection given to the tracker.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    /// Box centre `[x, y, z]` in the site frame, metres.
    pub centre_m: [f64; 3],
    /// Extent along the heading, metres.
    pub length_m: f64,
    /// Extent across the heading, metres.
    pub width_m: f64,
    /// Vertical extent, metres.
    pub height_m: f64,
    /// Heading about +z, radians; only its value modulo pi is used.
    pub yaw_rad: f64,
    /// Confidence in 0..1.
    pub score: f64,
    /// LiDAR points in the detection.
    pub num_points: u32,
    /// Opaque index into the caller's list, handed back in outputs and tracklets.
    pub index: usize,
}

impl Detection {
    /// A detection from a fitted box, its score and point count.
    pub fn from_fitted(fitted: &FittedBox, score: f64, num_points: u32, index: usize) -> Self {
        Self {
            centre_m: fitted.centre,
            length_m: fitted.length_m,
            width_m: fitted.width_m,
            height_m: fitted.height_m,
            yaw_rad: fitted.yaw,
            score,
            num_points,
            index,
        }
    }

    /// A detection from a discovered object (`index`: its position in the caller's list).
    pub fn from_discovered(object: &DiscoveredObject, index: usize) -> Self {
        Self::from_fitted(&object.fitted, object.score, object.num_points, index)
    }

    /// The detection's box.
    pub fn rotated_box(&self) -> RotatedBox {
        RotatedBox {
            center_m: self.centre_m,
            length_m: self.length_m,
            width_m: self.width_m,
            height_m: self.height_m,
            yaw_rad: self.yaw_rad,
        }
    }

    fn measurement(&self) -> Measurement {
        let [x, y, z] = self.centre_m;
        Measurement::from([
            x,
            y,
            z,
            self.yaw_rad,
            self.length_m,
            self.width_m,
            self.height_m,
        ])
    }

    fn invalid_reason(&self) -> Option<&'static str> {
        let values = [
            self.centre_m[0],
            self.centre_m[1],
            self.centre_m[2],
            self.length_m,
            self.width_m,
            self.height_m,
            self.yaw_rad,
            self.score,
        ];
        if values.iter().any(|v| !v.is_finite()) {
            Some("a value is not finite")
        } else if self.length_m <= 0.0 || self.width_m <= 0.0 || self.height_m <= 0.0 {
            Some("an extent is not positive")
        } else {
            None
        }
    }

    /// Canonical order: centre, extents, yaw, score, points, index.
    fn canonical_cmp(&self, other: &Self) -> std::cmp::Ordering {
        let key = |d: &Self| {
            [
                d.centre_m[0],
                d.centre_m[1],
                d.centre_m[2],
                d.length_m,
                d.width_m,
                d.height_m,
                d.yaw_rad,
                d.score,
            ]
        };
        let (a, b) = (key(self), key(other));
        a.iter()
            .zip(&b)
            .map(|(x, y)| x.total_cmp(y))
            .find(|o| o.is_ne())
            .unwrap_or(std::cmp::Ordering::Equal)
            .then(self.num_points.cmp(&other.num_points))
            .then(self.index.cmp(&other.index))
    }
}

/// Parameters of the [`Tracker`]; the defaults suit 10 Hz RSU LiDAR and discovered (not detector)
/// boxes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerParams {
    /// Pairs with a 3D GIoU below this are never associated, in `[-1, 1)` (default -0.5, AB3DMOT's
    /// nuScenes-like setting: discovered boxes flicker in size and centre as the visible part of a
    /// vehicle changes, so the gate must accept non-overlapping pairs after a miss; the optimal
    /// assignment settles the crowded cases).
    pub giou_threshold: f64,
    /// Matched detections needed before a track is confirmed and reported, >= 1 (default 3, as
    /// AB3DMOT on KITTI: 0.2 s of latency at 10 Hz against one-frame clutter).
    pub min_hits: u32,
    /// A track may be matched at most this long after its last match, and is deleted once it has
    /// gone this long unmatched, seconds, > 0 (default 0.5: five frames at 10 Hz, enough to bridge
    /// a short occlusion behind another vehicle; constant-velocity extrapolation of a turning car
    /// drifts beyond the gate not much later).
    pub max_age_s: f64,
    /// Horizontal speed above which a confirmed track's heading is resolved from its velocity, m/s,
    /// >= 0 (default 2: about 7 km/h, well above the velocity noise of a parked car's track).
    pub heading_min_speed_mps: f64,
    /// Standard deviation of the initial velocity of a new track, m/s, > 0 (default 10: urban
    /// vehicles move at up to ~15 m/s, and nothing is known about the direction).
    pub init_velocity_std_mps: f64,
    /// Process noise of the constant-velocity model.
    pub process: ProcessNoise,
    /// Measurement noise of a detection.
    pub measurement: MeasurementStd,
}

impl Default for TrackerParams {
    fn default() -> Self {
        Self {
            giou_threshold: -0.5,
            min_hits: 3,
            max_age_s: 0.5,
            heading_min_speed_mps: 2.0,
            init_velocity_std_mps: 10.0,
            process: ProcessNoise::default(),
            measurement: MeasurementStd::default(),
        }
    }
}

impl TrackerParams {
    /// Checks ranges; the error names the offending key.
    pub fn validate(&self) -> Result<(), ParamError> {
        let bad = |key: &str, value: &dyn std::fmt::Debug, reason: &str| {
            Err(ParamError::new(
                key,
                format!("{value:?}"),
                reason.trim_start_matches("must be "),
            ))
        };
        if !(-1.0..1.0).contains(&self.giou_threshold) {
            return bad("giou_threshold", &self.giou_threshold, "must be in [-1, 1)");
        }
        if self.min_hits == 0 {
            return bad("min_hits", &self.min_hits, "must be at least 1");
        }
        if !(self.max_age_s.is_finite() && self.max_age_s > 0.0) {
            return bad("max_age_s", &self.max_age_s, "must be finite and positive");
        }
        if !(self.heading_min_speed_mps.is_finite() && self.heading_min_speed_mps >= 0.0) {
            return bad(
                "heading_min_speed_mps",
                &self.heading_min_speed_mps,
                "must be finite and non-negative",
            );
        }
        if !(self.init_velocity_std_mps.is_finite() && self.init_velocity_std_mps > 0.0) {
            return bad(
                "init_velocity_std_mps",
                &self.init_velocity_std_mps,
                "must be finite and positive",
            );
        }
        let p = &self.process;
        for (key, v) in [
            ("process.accel_xy_mps2", p.accel_xy_mps2),
            ("process.accel_z_mps2", p.accel_z_mps2),
            ("process.yaw_rate_radps", p.yaw_rate_radps),
            ("process.size_rate_mps", p.size_rate_mps),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(key, &v, "must be finite and non-negative");
            }
        }
        let m = &self.measurement;
        for (key, v) in [
            ("measurement.xy_m", m.xy_m),
            ("measurement.z_m", m.z_m),
            ("measurement.yaw_rad", m.yaw_rad),
            ("measurement.length_m", m.length_m),
            ("measurement.width_m", m.width_m),
            ("measurement.height_m", m.height_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(key, &v, "must be finite and positive");
            }
        }
        Ok(())
    }
}

/// Errors of the tracker.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrackError {
    /// A parameter is out of range.
    #[error(transparent)]
    InvalidParam(#[from] ParamError),
    /// The frame's stamp is not after the previous frame's.
    #[error("frame stamp {stamp_ns} ns is not after the previous frame's {last_stamp_ns} ns")]
    StampNotIncreasing {
        /// The rejected stamp.
        stamp_ns: i64,
        /// The previous frame's stamp.
        last_stamp_ns: i64,
    },
    /// A detection cannot be tracked.
    #[error("detection at position {position} (index {index}): {reason}")]
    InvalidDetection {
        /// Its position in the slice given to `update`.
        position: usize,
        /// Its `index` field.
        index: usize,
        /// What is wrong with it.
        reason: &'static str,
    },
}

/// A confirmed track's state in one frame, as [`Tracker::update`] reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackOutput {
    /// Track id, from 1, never reused.
    pub id: u32,
    /// Filtered box; yaw in `(-pi, pi]` once `heading_resolved`, else modulo pi in `(-pi/2, pi/2]`.
    pub bbox: RotatedBox,
    /// Filtered velocity `[vx, vy, vz]`, m/s.
    pub velocity_mps: [f64; 3],
    /// The `index` of the detection matched in this frame; `None` while coasting.
    pub detection: Option<usize>,
    /// Detections matched so far.
    pub hits: u32,
    /// Frames since the track started, counting this one (1 at birth).
    pub age_frames: u32,
    /// Time since the last matched detection, seconds (0 when matched in this frame).
    pub time_since_hit_s: f64,
    /// Confidence in 0..1: the mean score of the matched detections, scaled down linearly to 0 at
    /// `max_age_s` while coasting.
    pub score: f64,
    /// Whether the heading has been resolved from motion (see the module docs).
    pub heading_resolved: bool,
}

/// One frame of a track's history.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackletEntry {
    /// The frame's stamp, nanoseconds.
    pub stamp_ns: i64,
    /// The `index` of the detection matched in this frame; `None` while coasting.
    pub detection: Option<usize>,
    /// Filtered box after this frame's update (yaw convention as in [`TrackOutput::bbox`]; after a
    /// heading flip earlier entries are re-aligned to the resolved heading).
    pub bbox: RotatedBox,
    /// Filtered velocity `[vx, vy, vz]`, m/s.
    pub velocity_mps: [f64; 3],
}

/// The whole history of a confirmed track, for offline refinement.
#[derive(Debug, Clone, PartialEq)]
pub struct Tracklet {
    /// Track id.
    pub id: u32,
    /// One entry per frame from birth to the last matched detection, in stamp order.
    pub entries: Vec<TrackletEntry>,
    /// Detections matched.
    pub hits: u32,
    /// Mean score of the matched detections.
    pub score: f64,
    /// Whether the heading was resolved from motion.
    pub heading_resolved: bool,
}

#[derive(Debug, Clone)]
struct Track {
    id: u32,
    kf: Kalman,
    hits: u32,
    age_frames: u32,
    last_hit_ns: i64,
    score_sum: f64,
    heading_resolved: bool,
    /// The `index` of the detection matched in the current frame.
    matched_now: Option<usize>,
    history: Vec<TrackletEntry>,
}

impl Track {
    fn confirmed(&self, min_hits: u32) -> bool {
        self.hits >= min_hits
    }

    fn mean_score(&self) -> f64 {
        if self.hits == 0 {
            0.0
        } else {
            self.score_sum / f64::from(self.hits)
        }
    }

    fn predicted_box(&self) -> RotatedBox {
        let x = &self.kf.x;
        RotatedBox {
            center_m: [x[0], x[1], x[2]],
            length_m: x[4].max(1e-3),
            width_m: x[5].max(1e-3),
            height_m: x[6].max(1e-3),
            yaw_rad: x[YAW],
        }
    }

    fn reported_box(&self) -> RotatedBox {
        let mut b = self.predicted_box();
        b.yaw_rad = if self.heading_resolved {
            wrap_pi(b.yaw_rad)
        } else {
            wrap_half_pi(b.yaw_rad)
        };
        b
    }

    fn velocity_mps(&self) -> [f64; 3] {
        [self.kf.x[7], self.kf.x[8], self.kf.x[9]]
    }

    /// Resolves the heading from the velocity; returns whether the yaw was flipped.
    fn resolve_heading(&mut self, params: &TrackerParams) -> bool {
        let (vx, vy) = (self.kf.x[7], self.kf.x[8]);
        if !self.confirmed(params.min_hits) || vx.hypot(vy) <= params.heading_min_speed_mps {
            return false;
        }
        self.heading_resolved = true;
        let motion = vy.atan2(vx);
        if wrap_pi(self.kf.x[YAW] - motion).abs() > std::f64::consts::FRAC_PI_2 {
            self.kf.x[YAW] = wrap_pi(self.kf.x[YAW] + std::f64::consts::PI);
            true
        } else {
            false
        }
    }

    /// Re-aligns the history backwards so each entry's yaw is within pi/2 of its successor's.
    fn realign_history(&mut self, current_yaw_rad: f64) {
        let mut next = current_yaw_rad;
        for e in self.history.iter_mut().rev() {
            e.bbox.yaw_rad = align_yaw(e.bbox.yaw_rad, next);
            next = e.bbox.yaw_rad;
        }
    }

    fn into_tracklet(mut self) -> Tracklet {
        while self.history.last().is_some_and(|e| e.detection.is_none()) {
            self.history.pop();
        }
        Tracklet {
            id: self.id,
            hits: self.hits,
            score: self.mean_score(),
            heading_resolved: self.heading_resolved,
            entries: self.history,
        }
    }
}

/// The multi-object tracker; see the module docs.
#[derive(Debug, Clone)]
pub struct Tracker {
    params: TrackerParams,
    max_age_ns: i64,
    tracks: Vec<Track>,
    finished: Vec<Tracklet>,
    next_id: u32,
    last_stamp_ns: Option<i64>,
    /// Hand over the tracklets of tracks that were never confirmed too.
    keep_unconfirmed: bool,
}

impl Tracker {
    /// A tracker with validated parameters.
    pub fn new(params: TrackerParams) -> Result<Self, TrackError> {
        params.validate()?;
        Ok(Self {
            params,
            max_age_ns: (params.max_age_s * NS_PER_S).round() as i64,
            tracks: Vec::new(),
            finished: Vec::new(),
            next_id: 1,
            last_stamp_ns: None,
            keep_unconfirmed: false,
        })
    }

    /// Also hand over (in [`Self::drain_finished`] and [`Self::finish`]) the tracklets of tracks
    /// that ended before `min_hits` confirmed them, e.g. for offline labeling that scores short
    /// tracklets down instead of losing their detections. Off by default; the tracker's outputs
    /// ([`Self::update`]) stay confirmed tracks only either way.
    pub fn keep_unconfirmed_tracklets(&mut self, keep: bool) {
        self.keep_unconfirmed = keep;
    }

    /// The parameters.
    pub fn params(&self) -> &TrackerParams {
        &self.params
    }

    /// Live tracks, confirmed or not.
    pub fn num_tracks(&self) -> usize {
        self.tracks.len()
    }

    /// Processes one frame; returns the confirmed tracks alive after it, by id.
    pub fn update(
        &mut self,
        stamp_ns: i64,
        detections: &[Detection],
    ) -> Result<Vec<TrackOutput>, TrackError> {
        if let Some(last_stamp_ns) = self.last_stamp_ns
            && stamp_ns <= last_stamp_ns
        {
            return Err(TrackError::StampNotIncreasing {
                stamp_ns,
                last_stamp_ns,
            });
        }
        for (position, d) in detections.iter().enumerate() {
            if let Some(reason) = d.invalid_reason() {
                return Err(TrackError::InvalidDetection {
                    position,
                    index: d.index,
                    reason,
                });
            }
        }
        let params = self.params;

        // Predict, then drop tracks that can no longer be matched.
        if let Some(last) = self.last_stamp_ns {
            let dt_s = (stamp_ns - last) as f64 / NS_PER_S;
            for t in &mut self.tracks {
                t.kf.predict(dt_s, &params.process);
            }
        }
        self.last_stamp_ns = Some(stamp_ns);
        let max_age_ns = self.max_age_ns;
        self.retire(|t| stamp_ns - t.last_hit_ns > max_age_ns);

        let mut order: Vec<&Detection> = detections.iter().collect();
        order.sort_by(|a, b| a.canonical_cmp(b));

        let matches = self.associate(&order);

        let mut det_used = vec![false; order.len()];
        for (t, m) in self.tracks.iter_mut().zip(&matches) {
            t.age_frames += 1;
            t.matched_now = None;
            let Some(j) = *m else { continue };
            det_used[j] = true;
            let d = order[j];
            let mut z = d.measurement();
            z[YAW] = align_yaw(z[YAW], t.kf.x[YAW]);
            t.kf.update(&z, &params.measurement, params.init_velocity_std_mps);
            t.hits += 1;
            t.last_hit_ns = stamp_ns;
            t.score_sum += d.score;
            t.matched_now = Some(d.index);
            let was_resolved = t.heading_resolved;
            let flipped = t.resolve_heading(&params);
            if flipped || (t.heading_resolved && !was_resolved) {
                let yaw = t.kf.x[YAW];
                t.realign_history(yaw);
            }
        }

        // Unmatched tracks at the end of their allowed gap die now.
        self.retire(|t| t.matched_now.is_none() && stamp_ns - t.last_hit_ns >= max_age_ns);

        // Births, in canonical order.
        for (j, d) in order.iter().enumerate() {
            if det_used[j] {
                continue;
            }
            let kf = Kalman::new(
                &d.measurement(),
                &params.measurement,
                params.init_velocity_std_mps,
            );
            self.tracks.push(Track {
                id: self.next_id,
                kf,
                hits: 1,
                age_frames: 1,
                last_hit_ns: stamp_ns,
                score_sum: d.score,
                heading_resolved: false,
                matched_now: Some(d.index),
                history: Vec::new(),
            });
            self.next_id = self.next_id.saturating_add(1);
        }

        let mut out = Vec::new();
        for t in &mut self.tracks {
            let bbox = t.reported_box();
            let velocity_mps = t.velocity_mps();
            t.history.push(TrackletEntry {
                stamp_ns,
                detection: t.matched_now,
                bbox,
                velocity_mps,
            });
            if !t.confirmed(params.min_hits) {
                continue;
            }
            let time_since_hit_s = (stamp_ns - t.last_hit_ns) as f64 / NS_PER_S;
            let fade = (1.0 - time_since_hit_s / params.max_age_s).clamp(0.0, 1.0);
            out.push(TrackOutput {
                id: t.id,
                bbox,
                velocity_mps,
                detection: t.matched_now,
                hits: t.hits,
                age_frames: t.age_frames,
                time_since_hit_s,
                score: t.mean_score() * fade,
                heading_resolved: t.heading_resolved,
            });
        }
        Ok(out)
    }

    /// The `index` of every detection some live track (confirmed or not) matched in the latest
    /// frame, ascending. Only these can appear in a tracklet for that frame.
    pub fn matched_detections(&self) -> Vec<usize> {
        let mut v: Vec<usize> = self.tracks.iter().filter_map(|t| t.matched_now).collect();
        v.sort_unstable();
        v
    }

    /// The stamp of the oldest frame a live track's history (confirmed or not) starts at; frames
    /// before it belong only to tracklets already handed over. `None` with no live track.
    pub fn oldest_live_stamp_ns(&self) -> Option<i64> {
        self.tracks
            .iter()
            .filter_map(|t| t.history.first().map(|e| e.stamp_ns))
            .min()
    }

    /// Confirmed tracklets (with [`Self::keep_unconfirmed_tracklets`]: all tracklets) of the tracks deleted so far (by deletion frame, then id); they are
    /// handed over once. Call it regularly in a live pipeline to bound memory.
    pub fn drain_finished(&mut self) -> Vec<Tracklet> {
        std::mem::take(&mut self.finished)
    }

    /// Ends the sequence: every confirmed tracklet (see [`Self::keep_unconfirmed_tracklets`]) not yet drained, live or deleted, sorted by id.
    pub fn finish(mut self) -> Vec<Tracklet> {
        let min_hits = if self.keep_unconfirmed {
            0
        } else {
            self.params.min_hits
        };
        let mut all = std::mem::take(&mut self.finished);
        all.extend(
            self.tracks
                .into_iter()
                .filter(|t| t.confirmed(min_hits))
                .map(Track::into_tracklet),
        );
        all.sort_by_key(|t| t.id);
        all
    }

    /// Removes the tracks for which `dead` holds, keeping the confirmed ones' tracklets.
    fn retire(&mut self, dead: impl Fn(&Track) -> bool) {
        let min_hits = if self.keep_unconfirmed {
            0
        } else {
            self.params.min_hits
        };
        let (gone, kept): (Vec<Track>, Vec<Track>) = std::mem::take(&mut self.tracks)
            .into_iter()
            .partition(|t| dead(t));
        self.tracks = kept;
        self.finished.extend(
            gone.into_iter()
                .filter(|t| t.confirmed(min_hits))
                .map(Track::into_tracklet),
        );
    }

    /// Optimal GIoU association of tracks (rows, id order) with detections (canonical order).
    fn associate(&self, order: &[&Detection]) -> Vec<Option<usize>> {
        let (rows, cols) = (self.tracks.len(), order.len());
        if rows == 0 || cols == 0 {
            return vec![None; rows];
        }
        let threshold = self.params.giou_threshold;
        let boxes: Vec<RotatedBox> = order.iter().map(|d| d.rotated_box()).collect();
        let mut giou = Vec::with_capacity(rows * cols);
        for t in &self.tracks {
            let predicted = t.predicted_box();
            // Pairs provably below the gate skip the exact computation (-1 is below any gate
            // that the bound can undercut, since the bound itself exceeds -1).
            giou.extend(boxes.iter().map(|b| {
                if giou::giou_3d_upper_bound(&predicted, b) < threshold {
                    -1.0
                } else {
                    giou::giou_3d(&predicted, b)
                }
            }));
        }
        // Gain over the gate as a negative cost; pairs below the gate cost 0, like no match.
        let cost: Vec<f64> = giou.iter().map(|&g| (threshold - g).min(0.0)).collect();
        let Ok(assignment) = assign::min_cost_assignment(&cost, rows, cols) else {
            // Unreachable: the shape is right and GIoU is finite for validated boxes.
            return vec![None; rows];
        };
        assignment
            .into_iter()
            .enumerate()
            .map(|(i, m)| m.filter(|&j| giou[i * cols + j] >= threshold))
            .collect()
    }
}

#[cfg(test)]
mod tests;
