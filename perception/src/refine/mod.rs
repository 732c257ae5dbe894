//! Tracking-based refinement (the paper's Algorithm 2): per tracklet, the instances' points are
//! moved into their boxes' frames, aligned to one reference instance by BEV ICP, aggregated; one
//! box fitted to the aggregate gives the object's dimension; each instance's pose is then
//! re-solved by least squares with that dimension fixed (Eq. 4).
//!
//! ```text
//! Tracklet + its DiscoveredObjects ─► instance points in the box frame (centre, yaw)
//!   ─► ICP (BEV: x, y, yaw) of every instance to the largest one ─► aggregate (voxel grid)
//!   ─► L-shape fit of the aggregate: ONE (l, w, h) ─► per instance: pose from the ICP transform,
//!      re-solved with the size fixed ─► velocity from a robust line through the refined
//!      centres (outlying centres pulled onto it) ─► heading from sustained motion, else from the
//!      body's shape when it says (shape_heading) ─► stationary stretches: one pose ─► coasting
//!      frames interpolated ─► score, motion attribute
//! all tracklets ─► the tracklets that never move: direction (unless their shape gave it and they
//!      stand beside the lanes) and stopped / parked from the traffic of the others (TrafficField)
//! ```
//!
//! Two flavours:
//! - [`refine_offline`] (labels): whole tracklets, non-causal; the reference is the largest
//!   instance, velocities are centred over time, gaps are interpolated, short tracklets dropped.
//! - [`OnlineRefiner`] (live node): causal; a growing, capped aggregate per track (the first
//!   confirmed instance's frame is the reference), the dimension refitted as it grows, the
//!   velocity from a line through the last few refined centres (the motion state from the
//!   tracker's Kalman velocity); each frame costs a bounded amount per track.
//!
//! [`run_sequence`] chains discovery, tracking and both refinements over a sequence of frames.
//! Nothing here reads a clock: the pipeline's stage timings come from a caller-supplied clock.

mod aggregate_box;
pub mod geom;
pub mod icp;
mod instances;
mod offline;
mod online;
mod pipeline;
pub mod pose;
pub mod shape_heading;
mod theil_sen;
mod traffic;

pub use geom::Pose2;
pub use icp::{BevTarget, IcpParams, IcpResult, icp_bev};
pub use offline::refine_offline;
pub use online::OnlineRefiner;
pub use pipeline::{
    FrameLabels, LabelStages, Labeler, PipelineParams, SequenceResult, StageTimes, discovery_box,
    labels_file, run_sequence, track_box,
};
pub use pose::{PoseFit, PoseParams, fit_fixed_size_pose};
pub use shape_heading::{ShapeHeadingParams, cabin_offset};
pub use traffic::TrafficField;

use crate::discovery::DiscoveredObject;
use crate::labels::{DetectionBox, DetectionFile, VEHICLE};
use crate::params::ParamError;
use crate::track::TrackError;

/// Where a refined box's velocity comes from (offline).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum VelocitySource {
    /// The tracker's Kalman velocity of the frame.
    Kalman,
    /// A robust (Theil-Sen) line through the refined centres of the matched instances within
    /// `half_window` frames on each side (the frame's own included): its slope.
    Centred {
        /// Frames on each side, >= 1.
        half_window: usize,
    },
}

/// What the instances of a tracklet are aligned to (offline).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum AlignTarget {
    /// The largest instance (the paper's scheme).
    Reference,
    /// The aggregate grown outward in time from the largest instance, each instance starting
    /// from its aligned neighbour's transform.
    GrowingAggregate,
}

/// Parameters of refinement (offline and online).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RefineParams {
    /// Tracklets with fewer matched detections are short (offline), >= 1: their labels get
    /// `short_tracklet_score_factor` times the score (and without a factor they are dropped).
    pub min_tracklet_hits: u32,
    /// Score factor of the labels of short tracklets (offline), 0..1; with a factor above 0 the
    /// tracklets of tracks never confirmed are labeled too, so every discovered object keeps a
    /// label (scored down), also in a recording too short for tracking. 0: short tracklets are
    /// dropped.
    pub short_tracklet_score_factor: f64,
    /// What instances are aligned to (offline).
    pub align: AlignTarget,
    /// ICP of instances to the reference (offline) or to the aggregate (online).
    pub icp: IcpParams,
    /// Instances whose own box is longer than this times the reference's (offline: the largest
    /// instance; online: the aggregate) stay out of the aggregate (two objects merged in one
    /// cluster, e.g. a tractor and its trailer), >= 1.
    pub max_instance_length_ratio: f64,
    /// ICP of an instance to its track's aggregate (online; fewer iterations and points than
    /// offline, to bound the per-frame cost).
    pub online_icp: IcpParams,
    /// Least-squares pose with the dimension fixed.
    pub pose: PoseParams,
    /// Least-squares pose online (fewer points and iterations than offline).
    pub online_pose: PoseParams,
    /// Whether the pose is re-solved by least squares (false: the ICP-propagated pose).
    pub resolve_pose: bool,
    /// Voxel side of the aggregate, metres.
    pub voxel_m: f64,
    /// Points of an aggregate at most (voxel side grows to hold it).
    pub max_aggregate_points: usize,
    /// Points of an online track's aggregate after each refit (between refits it grows to at
    /// most twice this plus one instance; bounds the per-frame cost).
    pub online_max_aggregate_points: usize,
    /// An online track's box is refitted to its aggregate every this many aligned instances
    /// (1: every frame), >= 1.
    pub online_refit_every: u32,
    /// Points of an online aggregate the L-shape heading search of a refit uses at most (every
    /// k-th beyond; 0: all), 0 or >= 3; the extents use every point. Default 300: the search
    /// dominates a refit's cost (50 tracks refitting in one frame, one thread: 29.9 ms with all
    /// up to 800 points, 19.6 ms with 300), and on the crossing of `tests/refine_sim.rs` the
    /// online row is the same to 0.001 but for NDS 0.712 -> 0.713 and AOE 0.576 -> 0.574.
    pub online_heading_points: usize,
    /// Height of the box: the top face, the median of the aggregate's heights above the ground
    /// from `edge_band_m` below their `height_quantile` quantile up, in [0.5, 1]. Default 0.99
    /// (the maximum sits on range noise: on the 10 s crossing, offline ASE 0.086 with 1.0, 0.067
    /// with 0.99, when the quantile itself was the top; the band then took the demo's offline
    /// ASE from 0.040 to 0.037).
    pub height_quantile: f64,
    /// Extents of the aggregate's box: these quantiles of the points' projections on its axes
    /// (`q` and `1 - q`; 0: min and max), in [0, 0.2).
    pub extent_quantile: f64,
    /// Each face of the aggregate's box is the median of the projections within this band inside
    /// its extreme quantile (0: the quantile itself), metres. Default 0.1 (measured on the 10 s
    /// crossing with `rsu label --method refined`: 0 / 0.1 / 0.2 m gave NDS 78.7 / 80.2 / 79.5 and
    /// ASE 0.085 / 0.075 / 0.110).
    pub edge_band_m: f64,
    /// The faces of an aggregate's box come from horizontal slices this thick, each face from the
    /// outermost slices with enough points (a cabin is narrower than the body under it; see
    /// `offline::aggregate_faces`), and the fixed-size poses fit the points at the heights of the
    /// slices whose sides lie on the box's, metres; 0: all heights together (ignored, as the
    /// bands are, with an `extent_quantile` of 0). Default 0.4. Measured with the top-face band,
    /// 0 -> 0.4 m (before the poses used the side heights): `rsu demo`'s crossing offline ASE
    /// 0.037 -> 0.024, NDS 94.94 -> 95.06, online ASE 0.101 -> 0.085; in-process on the crossing
    /// with seeds 1-4 ASE 0.040 / 0.042 / 0.032 / 0.077 -> 0.024 / 0.036 / 0.030 / 0.072.
    pub face_slice_m: f64,
    /// Offline: each end face of the box is also placed at this quantile of the aligned
    /// instances' own extreme projections, and the more outlying estimate is kept
    /// (`offline::fit_to_instances`), in (0, 0.5]; `None`: the aggregate's faces alone (what
    /// online refinement always uses). Default 0.5 (the median instance; on the 10 s crossing
    /// offline ATE 0.122 -> 0.098 m and ASE 0.067 -> 0.051; 0.3 / 0.4 gave ASE 0.055 / 0.053).
    pub instance_face_quantile: Option<f64>,
    /// The box is no wider than this quantile of the instances' own widths, in (0, 1];
    /// `None`: the aggregate's width alone. An instance's width is the extent of its points
    /// across its own box (min to max), so it is free of the alignment's errors: an aggregate of
    /// sparse views grows wider when the ICP turns or slides them (the two cars 50 m out seen
    /// end-on on `rsu demo`'s crossing: 2.03 and 1.99 m against 1.80, while 90 % of their
    /// instances span at most 1.81 and 1.82). A view of one side only is narrower, which a high
    /// quantile lets through; range noise and merged clutter make instances wider, which leaves
    /// the aggregate's width. Default 0.9.
    pub instance_width_quantile: Option<f64>,
    /// The box is no narrower than the median instance's own faces across its box, each face the
    /// mean of the instance's points within this band of its extreme point, metres (> 0); `None`:
    /// no floor. The aggregate's quantile moves inwards over a side that few points sample, most
    /// of all when many instances repeat one view: a parked car's far side, of which each
    /// instance holds a few points on the roof's edge, came out 1.73 m wide on `rsu demo`'s
    /// crossing against 1.80 and the median instance's 1.80. Default 0.05 (`rsu demo`'s bag:
    /// offline ASE 0.021 without, 0.023 / 0.019 / 0.016 / 0.020 / 0.021 with 0.02 / 0.03 / 0.05 /
    /// 0.07 / 0.1 m; in-process over `examples/refine_seeds.rs`' five seeds, mean offline ASE
    /// 0.027 -> 0.022, lower on every seed).
    pub instance_side_band_m: Option<f64>,
    /// Online: the velocity is the slope of a robust (Theil-Sen) line through the track's last
    /// this many refined centres, the frame's own included, >= 2; the tracker's Kalman velocity
    /// until there are 3 (or all of them, when fewer), and with `None`. The stationary test, the
    /// motion state and the traffic field stay on the Kalman velocity, which is smoother at a
    /// crawl (with the line's, the busy crossing's online AOE went 0.188 -> 0.564: standing cars
    /// became moving ones, and the traffic field filled later). Default 5 (`rsu demo`'s bag, online AVE 0.324
    /// with the Kalman velocity, 0.287 / 0.233 / 0.221 / 0.229 / 0.269 / 0.341 with 3 / 4 / 5 / 6
    /// / 8 / 11: a longer line lags more; in-process over `examples/refine_seeds.rs`' five seeds,
    /// mean online AVE 0.285 -> 0.200 and NDS 89.48 -> 90.33, better on every seed).
    pub online_velocity_frames: Option<usize>,
    /// Offline velocity source. Default: the Theil-Sen line over 5 frames each side (10 s of the
    /// default crossing, `stationary_speed_mps` 0.5: a least-squares line over 3 frames gave AVE
    /// 0.159, Theil-Sen over 3 / 5 frames 0.129 / 0.098).
    pub velocity: VelocitySource,
    /// Offline, with `VelocitySource::Centred`: a refined centre farther than this from the
    /// robust line through the centres around it (its own included; at least `half_window + 2`
    /// of them, so not at a tracklet's first and last frames) is moved onto the line, metres;
    /// `None`: never. The ICP can slide a partly seen instance along its object by a metre or
    /// more. The default 0.3 m assumes about 10 Hz (the window spans 1 s).
    pub trajectory_outlier_m: Option<f64>,
    /// Frames faster than this (refined-centre velocity) take their heading from the motion, m/s.
    pub heading_min_speed_mps: f64,
    /// ... when they are part of a run of at least this many such frames (offline), >= 1. The
    /// same run length at `stationary_speed_mps` makes an object one that has moved
    /// ([`MotionState`], offline and online).
    pub heading_min_moving_frames: usize,
    /// Frames slower than this are stationary (a run of them gets one pose) and their labels
    /// `vehicle.stopped` or `vehicle.parked`, m/s. Default 0.3 (the robust velocity allows it: on
    /// the 10 s crossing 0.5 / 0.3 / 0.2 gave NDS 93.5 / 94.3 / 94.5 and AVE 0.098 / 0.081 / 0.075).
    pub stationary_speed_mps: f64,
    /// Shortest stationary run given one pose, frames.
    pub min_stationary_frames: usize,
    /// Tracks whose heading is not resolved from motion take their direction from the traffic of
    /// the resolved ones beside them, and are `vehicle.stopped` when they stand in a running lane
    /// ([`TrafficField`]): offline from the whole recording, online from the frames so far.
    pub traffic_context: bool,
    /// Offline, tracks whose heading is not resolved from motion face the way their body's shape
    /// says when it says so clearly (the cabin nearer the rear: [`shape_heading`]); the traffic
    /// context then only turns them when they stand in a running lane (a queue).
    pub shape_heading: ShapeHeadingParams,
    /// Whether coasting frames (no detection) between two matched ones are interpolated offline.
    pub fill_coasting: bool,
    /// Score factor of interpolated boxes, 0..1.
    pub interpolated_score_factor: f64,
    /// Matched detections at which the length term of the score reaches 63 %.
    pub score_length_scale: f64,
}

impl Default for RefineParams {
    fn default() -> Self {
        Self {
            min_tracklet_hits: 5,
            short_tracklet_score_factor: 0.1,
            align: AlignTarget::GrowingAggregate,
            icp: IcpParams::default(),
            max_instance_length_ratio: 1.3,
            online_icp: IcpParams {
                max_iterations: 8,
                max_source_points: 120,
                ..IcpParams::default()
            },
            pose: PoseParams::default(),
            online_pose: PoseParams {
                max_iterations: 5,
                max_points: 150,
                ..PoseParams::default()
            },
            resolve_pose: true,
            voxel_m: 0.05,
            max_aggregate_points: 3000,
            online_max_aggregate_points: 800,
            online_refit_every: 3,
            online_heading_points: 300,
            height_quantile: 0.99,
            extent_quantile: 0.01,
            edge_band_m: 0.1,
            face_slice_m: 0.4,
            instance_face_quantile: Some(0.5),
            instance_width_quantile: Some(0.9),
            instance_side_band_m: Some(0.05),
            online_velocity_frames: Some(5),
            velocity: VelocitySource::Centred { half_window: 5 },
            trajectory_outlier_m: Some(0.3),
            heading_min_speed_mps: 1.5,
            heading_min_moving_frames: 5,
            stationary_speed_mps: 0.3,
            min_stationary_frames: 3,
            traffic_context: true,
            shape_heading: ShapeHeadingParams::default(),
            fill_coasting: true,
            interpolated_score_factor: 0.8,
            score_length_scale: 10.0,
        }
    }
}

impl RefineParams {
    /// Checks ranges; the error names the offending key.
    pub fn validate(&self) -> Result<(), ParamError> {
        let bad = |key: &str, value: &dyn std::fmt::Debug, reason: &str| {
            Err(ParamError::new(
                key,
                format!("{value:?}"),
                reason.trim_start_matches("must be "),
            ))
        };
        self.icp.validate().map_err(|e| e.under("icp"))?;
        self.online_icp
            .validate()
            .map_err(|e| e.under("online_icp"))?;
        self.pose.validate().map_err(|e| e.under("pose"))?;
        self.shape_heading
            .validate()
            .map_err(|e| e.under("shape_heading"))?;
        self.online_pose
            .validate()
            .map_err(|e| e.under("online_pose"))?;
        if !(0.0..=1.0).contains(&self.short_tracklet_score_factor) {
            return bad(
                "short_tracklet_score_factor",
                &self.short_tracklet_score_factor,
                "must be in 0..=1",
            );
        }
        if self.min_tracklet_hits == 0 {
            return bad(
                "min_tracklet_hits",
                &self.min_tracklet_hits,
                "must be at least 1",
            );
        }
        if self.heading_min_moving_frames < 1 {
            return bad(
                "heading_min_moving_frames",
                &self.heading_min_moving_frames,
                "must be at least 1",
            );
        }
        if !(self.icp.height_weight.is_finite() && self.icp.height_weight >= 0.0) {
            return bad(
                "icp.height_weight",
                &self.icp.height_weight,
                "must be finite and non-negative",
            );
        }
        if self.icp.max_iterations == 0 {
            return bad(
                "icp.max_iterations",
                &self.icp.max_iterations,
                "must be at least 1",
            );
        }
        if !(self.icp.min_correspondence_m > 0.0
            && self.icp.max_correspondence_m >= self.icp.min_correspondence_m)
        {
            return bad(
                "icp.min_correspondence_m",
                &self.icp.min_correspondence_m,
                "must be positive and at most icp.max_correspondence_m",
            );
        }
        if self.max_instance_length_ratio.is_nan() || self.max_instance_length_ratio < 1.0 {
            return bad(
                "max_instance_length_ratio",
                &self.max_instance_length_ratio,
                "must be at least 1",
            );
        }
        if !(self.pose.huber_m > 0.0 && self.pose.truncate_m >= self.pose.huber_m) {
            return bad(
                "pose.huber_m",
                &self.pose.huber_m,
                "must be positive and at most pose.truncate_m",
            );
        }
        if !(self.voxel_m.is_finite() && self.voxel_m >= 0.0) {
            return bad("voxel_m", &self.voxel_m, "must be finite and non-negative");
        }
        if self.max_aggregate_points < 16 {
            return bad(
                "max_aggregate_points",
                &self.max_aggregate_points,
                "must be at least 16",
            );
        }
        if self.online_max_aggregate_points < 16 {
            return bad(
                "online_max_aggregate_points",
                &self.online_max_aggregate_points,
                "must be at least 16",
            );
        }
        if self.online_refit_every == 0 {
            return bad(
                "online_refit_every",
                &self.online_refit_every,
                "must be at least 1",
            );
        }
        if (1..3).contains(&self.online_heading_points) {
            return bad(
                "online_heading_points",
                &self.online_heading_points,
                "must be 0 (all) or at least 3",
            );
        }
        if !(0.5..=1.0).contains(&self.height_quantile) {
            return bad(
                "height_quantile",
                &self.height_quantile,
                "must be in [0.5, 1]",
            );
        }
        if !(0.0..0.2).contains(&self.extent_quantile) {
            return bad(
                "extent_quantile",
                &self.extent_quantile,
                "must be in [0, 0.2)",
            );
        }
        if let Some(q) = self.instance_face_quantile
            && !(q > 0.0 && q <= 0.5)
        {
            return bad(
                "instance_face_quantile",
                &self.instance_face_quantile,
                "must be in (0, 0.5]",
            );
        }
        if let Some(q) = self.instance_width_quantile
            && !(q > 0.0 && q <= 1.0)
        {
            return bad(
                "instance_width_quantile",
                &self.instance_width_quantile,
                "must be in (0, 1]",
            );
        }
        if let Some(b) = self.instance_side_band_m
            && !(b.is_finite() && b > 0.0)
        {
            return bad(
                "instance_side_band_m",
                &self.instance_side_band_m,
                "must be finite and positive",
            );
        }
        if !(self.edge_band_m.is_finite() && self.edge_band_m >= 0.0) {
            return bad(
                "edge_band_m",
                &self.edge_band_m,
                "must be finite and non-negative",
            );
        }
        if !(self.face_slice_m.is_finite() && self.face_slice_m >= 0.0) {
            return bad(
                "face_slice_m",
                &self.face_slice_m,
                "must be finite and non-negative",
            );
        }
        if self.online_velocity_frames.is_some_and(|n| n < 2) {
            return bad(
                "online_velocity_frames",
                &self.online_velocity_frames,
                "must be at least 2",
            );
        }
        if let VelocitySource::Centred { half_window: 0 } = self.velocity {
            return bad("velocity.centred.half_window", &0, "must be at least 1");
        }
        if !(self.heading_min_speed_mps.is_finite() && self.heading_min_speed_mps >= 0.0) {
            return bad(
                "heading_min_speed_mps",
                &self.heading_min_speed_mps,
                "must be finite and non-negative",
            );
        }
        if let Some(m) = self.trajectory_outlier_m
            && !(m.is_finite() && m > 0.0)
        {
            return bad(
                "trajectory_outlier_m",
                &self.trajectory_outlier_m,
                "must be finite and positive",
            );
        }
        if !(self.stationary_speed_mps.is_finite() && self.stationary_speed_mps >= 0.0) {
            return bad(
                "stationary_speed_mps",
                &self.stationary_speed_mps,
                "must be finite and non-negative",
            );
        }
        if !(0.0..=1.0).contains(&self.interpolated_score_factor) {
            return bad(
                "interpolated_score_factor",
                &self.interpolated_score_factor,
                "must be in [0, 1]",
            );
        }
        if !(self.score_length_scale.is_finite() && self.score_length_scale > 0.0) {
            return bad(
                "score_length_scale",
                &self.score_length_scale,
                "must be finite and positive",
            );
        }
        Ok(())
    }
}

/// The discovered objects of one frame (what the tracker's `detection` indices point into).
#[derive(Debug, Clone, PartialEq)]
pub struct FrameObjects {
    /// The frame's stamp, nanoseconds.
    pub stamp_ns: i64,
    /// The frame's objects, in the order given to the tracker.
    pub objects: Vec<DiscoveredObject>,
}

/// A vehicle's motion state in one frame, as the nuScenes attributes name it.
///
/// `Moving` at `RefineParams::stationary_speed_mps` or faster; slower, `Stopped` when the object
/// has moved in a sustained way (`heading_min_moving_frames` consecutive frames at that speed or
/// faster: offline anywhere in the tracklet, online so far), else `Parked`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MotionState {
    /// `vehicle.moving`.
    Moving,
    /// `vehicle.stopped`: stationary now, but it has moved (a queue at a red light).
    Stopped,
    /// `vehicle.parked`: never seen moving.
    Parked,
}

impl MotionState {
    /// The state of a box with speed `speed_mps` on an object that `has_moved` (see the type).
    pub fn classify(speed_mps: f64, has_moved: bool, stationary_speed_mps: f64) -> Self {
        if speed_mps >= stationary_speed_mps {
            MotionState::Moving
        } else if has_moved {
            MotionState::Stopped
        } else {
            MotionState::Parked
        }
    }

    /// The nuScenes attribute: `vehicle.moving`, `vehicle.stopped` or `vehicle.parked`.
    pub fn attribute_name(self) -> &'static str {
        match self {
            MotionState::Moving => "vehicle.moving",
            MotionState::Stopped => "vehicle.stopped",
            MotionState::Parked => "vehicle.parked",
        }
    }
}

/// What a refined box's heading (not modulo pi) rests on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum HeadingSource {
    /// The object's own travel: sustained motion, or at least `OWN_TRAVEL_MIN_M` along its axis.
    Motion,
    /// The body's shape ([`RefineParams::shape_heading`]).
    Shape,
    /// The traffic: the running lane it stands in, or the traffic beside it ([`TrafficField`]).
    Traffic,
    /// Nothing but the box's axis: the heading may be the reverse one.
    Unresolved,
}

impl HeadingSource {
    /// The name written to labels (`motion`, `shape`, `traffic`, `none`).
    pub fn name(self) -> &'static str {
        match self {
            HeadingSource::Motion => "motion",
            HeadingSource::Shape => "shape",
            HeadingSource::Traffic => "traffic",
            HeadingSource::Unresolved => "none",
        }
    }
}

/// One refined box (a label).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefinedBox {
    /// The frame's stamp, nanoseconds.
    pub stamp_ns: i64,
    /// The track's id.
    pub track_id: u32,
    /// Centre `[x, y, z]` in the site frame, metres (z at mid-height).
    pub centre_m: [f64; 3],
    /// Extent along the heading, metres.
    pub length_m: f64,
    /// Extent across the heading, metres.
    pub width_m: f64,
    /// Vertical extent, metres.
    pub height_m: f64,
    /// Heading, radians, in `(-pi, pi]`: along the motion once resolved from it, else only known
    /// modulo pi (kept in one direction over the track, which may be the reverse one).
    pub yaw_rad: f64,
    /// Velocity `[vx, vy]`, m/s.
    pub velocity_mps: [f64; 2],
    /// Confidence in 0..1.
    pub score: f64,
    /// Points of the instance (0 for an interpolated box).
    pub num_points: u32,
    /// True when the frame had no detection and the box was interpolated.
    pub interpolated: bool,
    /// Moving, stopped or parked (the label's nuScenes attribute).
    pub motion: MotionState,
    /// What the heading rests on.
    pub heading_source: HeadingSource,
}

impl RefinedBox {
    /// The nuScenes detection box of this label (`car`, its motion attribute, with track id).
    pub fn detection_box(&self) -> DetectionBox {
        DetectionBox {
            sample_token: DetectionFile::token(self.stamp_ns),
            translation: self.centre_m,
            size: [self.width_m, self.length_m, self.height_m],
            rotation: DetectionBox::rotation_from_yaw(self.yaw_rad),
            velocity: self.velocity_mps,
            detection_name: VEHICLE.to_string(),
            detection_score: self.score,
            attribute_name: self.motion.attribute_name().to_string(),
            track_id: Some(self.track_id.to_string()),
            num_pts: None,
            category: None,
            heading_source: Some(self.heading_source.name().to_string()),
        }
    }
}

/// A refined tracklet (offline).
#[derive(Debug, Clone, PartialEq)]
pub struct RefinedTrack {
    /// The track's id.
    pub track_id: u32,
    /// The object's dimension `[l, w, h]`, metres, fitted once to the aggregate.
    pub size_lwh_m: [f64; 3],
    /// The tracklet's confidence in 0..1 (before per-box factors).
    pub score: f64,
    /// Points in the (capped) aggregate.
    pub aggregate_points: usize,
    /// Instances whose ICP alignment converged, of `instances`.
    pub aligned_instances: usize,
    /// Matched instances.
    pub instances: usize,
    /// Whether the heading is resolved from the object's own sustained motion (else it is only
    /// known modulo pi, or from the traffic beside it: [`TrafficField`]).
    pub heading_resolved: bool,
    /// Whether a heading not resolved from motion was taken from the body's shape
    /// ([`RefineParams::shape_heading`]).
    pub heading_from_shape: bool,
    /// One box per frame, in stamp order.
    pub boxes: Vec<RefinedBox>,
}

/// Errors of refinement.
#[derive(Debug, thiserror::Error)]
pub enum RefineError {
    /// A parameter is out of range.
    #[error(transparent)]
    InvalidParam(#[from] ParamError),
    /// A tracklet refers to a frame that is not in the frame list.
    #[error("tracklet {track_id}: no frame with stamp {stamp_ns} ns")]
    UnknownFrame {
        /// The tracklet.
        track_id: u32,
        /// The stamp looked up.
        stamp_ns: i64,
    },
    /// A tracklet refers to a detection index past its frame's objects.
    #[error("tracklet {track_id}: frame {stamp_ns} ns has no object {index}")]
    UnknownDetection {
        /// The tracklet.
        track_id: u32,
        /// The frame.
        stamp_ns: i64,
        /// The index looked up.
        index: usize,
    },
    /// The tracker rejected a frame or its parameters.
    #[error(transparent)]
    Track(#[from] TrackError),
}

/// The tracklet-level confidence: the mean detection score, times a length term
/// `1 - exp(-hits / scale)`, times the share of instances that aligned (consistency).
pub fn tracklet_score(mean_detection_score: f64, hits: u32, aligned_share: f64, scale: f64) -> f64 {
    let length = 1.0 - (-f64::from(hits) / scale).exp();
    (mean_detection_score * length * (0.5 + 0.5 * aligned_share)).clamp(0.0, 1.0)
}

#[cfg(test)]
mod tests;
