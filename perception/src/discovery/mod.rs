//! Object discovery (the paper's Algorithm 1, without scene flow): spatial aggregation of the
//! synchronized sensors in the site frame, a sliding window of frames, ground removal against the
//! learned site ground model, multi-scale clustering, L-shape box fitting and the vehicle dimension
//! filter, each object with a confidence score.
//!
//! ```text
//! SyncFrame (N sensors, site frame) ─► ROI (BEV range) ─► ground model: update, classify
//!     ─► non-ground points below the object-height cap ─► window of k frames (as they are)
//!     ─► clustering (multi-scale, or single-scale DBSCAN for the baselines)
//!     ─► L-shape fit (height from the learned ground) ─► dimension filter ─► score
//! ```
//!
//! Time is an argument (the frame's stamp); nothing here reads a clock.

mod articulation;
mod completion;
mod footprint;
pub mod modest;
mod prior;
mod score;
pub mod site_memory;
mod solidity;

use std::borrow::Cow;
use std::cell::Cell;
use std::collections::VecDeque;
use std::sync::Arc;

/// The discoverer's input types, defined in [`crate::sync`] (re-exported here for the old path).
pub use crate::sync::{SensorCloud, SyncFrame};
pub use articulation::{ArticulationParams, end_to_end, split_articulated};
pub use completion::{CompletionParams, GroundHits};
pub use footprint::FootprintParams;
pub use prior::{BoxPrior, BoxSource, PriorParams};
pub use score::{ScoreInputs, score};
pub use site_memory::{SiteMemory, SiteMemoryParams, SiteObservation};
pub use solidity::{LowestPointMap, SolidityParams};

use crate::boxfit::{DimensionFilter, FittedBox, LShapeParams, Rejection, fit_l_shape};
use crate::cluster::{DbscanParams, MultiScaleParams, Verdict, dbscan, multi_scale_clusters};
use crate::flow::{FlowParams, carry_forward, icp_flow, target_velocities};
use crate::geom::iou::{RotatedBox, bev_intersection_area_m2};
use crate::ground::{GroundModel, GroundParams, GroundParamsError};
use crate::params::{ParamError, at_least, positive};

/// How objects are found in the aggregated window.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Clusterer {
    /// The paper's multi-scale clustering (scales large to small, accepted points removed).
    MultiScale,
    /// One DBSCAN radius, every cluster fitted and filtered (the paper's DBSCAN baselines).
    SingleScale,
}

/// Parameters of [`Discoverer`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DiscoveryParams {
    /// Region of interest: BEV distance from the site origin, metres.
    pub roi_range_m: f32,
    /// Frames aggregated: the current one plus `window_frames - 1` earlier ones.
    pub window_frames: usize,
    /// The clustering scheme.
    pub clusterer: Clusterer,
    /// Multi-scale clustering parameters.
    pub multi_scale: MultiScaleParams,
    /// Single-scale DBSCAN parameters (baselines).
    pub single_scale: DbscanParams,
    /// Box fitting.
    pub lshape: LShapeParams,
    /// Vehicle size and point-count bounds.
    pub filter: DimensionFilter,
    /// Ground model parameters.
    pub ground: GroundParams,
    /// Points higher than this above the learned ground are ignored (tree crowns, facades), metres.
    pub max_object_height_m: f32,
    /// The solidity check (rays must not pass under an object's own surface).
    pub solidity: SolidityParams,
    /// Partly seen vehicles grown to a car's size where the ground says something stands there
    /// (multi-scale clustering, at its last scale).
    pub completion: CompletionParams,
    /// Boxes under which the rays reach the ground where a body would stop them are not
    /// vehicles' (multi-scale clustering).
    pub open_footprint: FootprintParams,
    /// Scene flow aligning the earlier window frames onto the current one (ICP-Flow); each point
    /// also takes its velocity from the flow and is deskewed to its frame's stamp (`p - v t` in
    /// BEV, `t` its capture time). `None` aggregates the frames as they are. In a params file: the
    /// `flow` mapping present turns scene flow on (with its keys' values); absent, off.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub flow: Option<FlowParams>,
    /// Cutting tractor-trailers into their rigid parts.
    pub articulation: ArticulationParams,
    /// What a site memory of earlier recordings takes for permanent structure (used where a
    /// memory is loaded: `rsu label --site-memory`, the node's `site_memory_file`).
    pub site_memory: SiteMemoryParams,
}

impl Default for DiscoveryParams {
    fn default() -> Self {
        Self {
            roi_range_m: 60.0,
            window_frames: 1,
            clusterer: Clusterer::MultiScale,
            multi_scale: MultiScaleParams::default(),
            single_scale: DbscanParams {
                eps_m: 0.7,
                min_points: 5,
            },
            lshape: LShapeParams::default(),
            filter: DimensionFilter::default(),
            ground: GroundParams::default(),
            max_object_height_m: 4.8,
            solidity: SolidityParams::default(),
            completion: CompletionParams::default(),
            open_footprint: FootprintParams::default(),
            flow: None,
            articulation: ArticulationParams::default(),
            site_memory: SiteMemoryParams::default(),
        }
    }
}

impl DiscoveryParams {
    /// Checks every range, the nested stages' too; the error names the dotted key
    /// (`multi_scale.eps_m`), its value and the allowed range.
    pub fn validate(&self) -> Result<(), ParamError> {
        positive("roi_range_m", f64::from(self.roi_range_m))?;
        // The window holds the current frame at least (the discoverer used to clamp 0 to 1).
        at_least("window_frames", self.window_frames as u64, 1)?;
        if self.window_frames > MAX_WINDOW_FRAMES {
            return Err(ParamError::new(
                "window_frames",
                self.window_frames,
                format!("at most {MAX_WINDOW_FRAMES} (a point's frame age is a byte)"),
            ));
        }
        positive("max_object_height_m", f64::from(self.max_object_height_m))?;
        self.multi_scale
            .validate()
            .map_err(|e| e.under("multi_scale"))?;
        self.single_scale
            .validate()
            .map_err(|e| e.under("single_scale"))?;
        self.lshape.validate().map_err(|e| e.under("lshape"))?;
        self.filter.validate().map_err(|e| e.under("filter"))?;
        self.ground.validate().map_err(|e| e.under("ground"))?;
        self.solidity.validate().map_err(|e| e.under("solidity"))?;
        self.completion
            .validate()
            .map_err(|e| e.under("completion"))?;
        self.open_footprint
            .validate()
            .map_err(|e| e.under("open_footprint"))?;
        if let Some(flow) = &self.flow {
            flow.validate().map_err(|e| e.under("flow"))?;
        }
        self.articulation
            .validate()
            .map_err(|e| e.under("articulation"))?;
        self.site_memory
            .validate()
            .map_err(|e| e.under("site_memory"))
    }
}

/// Most frames a window may hold: a point's frame age travels as a `u8` ([`PointSource`]).
pub const MAX_WINDOW_FRAMES: usize = 255;

/// Where an object's points came from: `(frame age in the window, 0 = current; sensor index; points)`.
pub type PointSource = (u8, u8, u32);

/// One discovered object.
#[derive(Debug, Clone, PartialEq)]
pub struct DiscoveredObject {
    /// The fitted box (site frame).
    pub fitted: FittedBox,
    /// Confidence in 0..1 (see [`score`]).
    pub score: f64,
    /// Points in the cluster (all window frames).
    pub num_points: u32,
    /// Distinct sensors that saw it.
    pub num_sensors: u32,
    /// Distinct window frames that contributed.
    pub num_frames: u32,
    /// Point counts per (frame age, sensor), sorted.
    pub sources: Vec<PointSource>,
    /// The object's points in the site frame.
    pub points: Vec<[f32; 3]>,
    /// Capture time of each point relative to the current frame's stamp, seconds (0 where unknown;
    /// earlier window frames are negative unless scene flow moved them onto the current frame).
    pub point_time_s: Vec<f32>,
}

/// Per-frame counters, for logs and summaries.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameStats {
    /// Points of the frame inside the ROI.
    pub roi_points: u32,
    /// Of them, classified as ground.
    pub ground_points: u32,
    /// Points clustered (whole window).
    pub window_points: u32,
    /// Clusters considered.
    pub clusters: u32,
    /// Objects emitted.
    pub objects: u32,
    /// True when the learned ground model was used (false: per-frame fallback).
    pub learned_ground: bool,
    /// True when scene flow was asked for and could not be computed for this frame (the window
    /// was aggregated without it).
    pub flow_failed: bool,
    /// The kind of error ([`crate::cluster::ClusterError::kind`]) when the clustering call failed
    /// for this frame, which then yields no objects; `None` when it ran.
    pub clustering_error: Option<&'static str>,
    /// Objects dropped as site structure by the loaded site memory (not in `objects`).
    pub site_structure: u32,
    /// Objects whose box was completed from a partial view (in `objects`).
    pub completed: u32,
    /// Clusters whose box passed the filter but showed the ground beneath it (the open-footprint
    /// check; a cluster judged at several scales counts at each).
    pub open_footprints: u32,
    /// Clusters over a ground island (an island cell within their BEV bounds:
    /// `GroundModel::island_within`, a flat top seen where no ground is, such as a hedge's), where
    /// no vehicle stands; counted at each scale.
    pub on_islands: u32,
}

/// BEV distance within which a point of an older window frame takes the motion of its nearest
/// point of the previous frame, metres.
const CARRY_MAX_DIST_M: f32 = 0.5;

/// Two boxes whose BEV intersection is at least this share of the smaller one's area ...
const MERGE_MIN_OVERLAP: f64 = 0.05;
/// ... and whose points share a height band at least this tall, metres.
const MERGE_MIN_Z_OVERLAP_M: f32 = 0.3;

/// Two boxes are re-cut as one articulated vehicle when their headings differ by at most this
/// (modulo pi), radians, ...
const REJOIN_MAX_YAW_DIFF_RAD: f64 = 0.15;
/// ... their centres are at most this far apart across the axis, metres, ...
const REJOIN_MAX_LATERAL_M: f64 = 0.6;
/// ... and their facing ends at most this far apart (or overlapping), metres.
const REJOIN_MAX_GAP_M: f64 = 1.5;

/// Moves every frame of `window` (newest first, each aligned onto the newest frame's time) onto
/// the time of `current` by the scene flow from the newest window frame to `current`: the newest
/// frame by its own flow, the older ones by the motion of their nearest point in it. Frames that
/// are about to leave the window are not moved. Every moved frame and `current` get each point's
/// velocity (its flow over the stamp gap), which deskews the aggregate. Returns false when the
/// flow failed (nothing moved, no velocities).
fn align_window(
    window: &mut VecDeque<WindowFrame>,
    current: &mut WindowFrame,
    params: &FlowParams,
    window_frames: usize,
) -> bool {
    let Some(prev) = window.front() else {
        return true;
    };
    let dt_s = (current.stamp_ns - prev.stamp_ns) as f64 * 1e-9;
    let Ok(res) = icp_flow(&prev.xyz, &current.xyz, dt_s, params) else {
        return false;
    };
    if dt_s > 0.0 {
        current.velocity_mps = target_velocities(&res, &current.xyz, dt_s);
    }
    let inv_dt = if dt_s > 0.0 { (1.0 / dt_s) as f32 } else { 0.0 };
    let per_second = |d: &[f32; 3]| [d[0] * inv_dt, d[1] * inv_dt, d[2] * inv_dt];
    let source = prev.xyz.clone();
    // Frames at index >= window_frames - 1 drop out once `current` is pushed.
    let keep = window_frames.saturating_sub(1).min(window.len());
    for (k, wf) in window.iter_mut().take(keep).enumerate() {
        let moved = if k == 0 {
            for (p, f) in wf.xyz.iter_mut().zip(&res.flow_m) {
                for a in 0..3 {
                    p[a] += f[a];
                }
            }
            res.flow_m.iter().map(per_second).collect()
        } else {
            carry_forward(&res, &source, &mut wf.xyz, CARRY_MAX_DIST_M)
                .iter()
                .map(per_second)
                .collect()
        };
        wf.velocity_mps = moved;
    }
    true
}

/// The BEV footprint of a fitted box.
fn rotated_of(b: &FittedBox) -> RotatedBox {
    RotatedBox {
        center_m: b.centre,
        length_m: b.length_m,
        width_m: b.width_m,
        height_m: b.height_m,
        yaw_rad: b.yaw,
    }
}

#[derive(Debug, Clone)]
struct WindowFrame {
    /// The frame's stamp, nanoseconds.
    stamp_ns: i64,
    /// Non-ground points, site frame; with scene flow, moved onto the newest frame's time.
    xyz: Vec<[f32; 3]>,
    /// Capture time of each point relative to this frame's stamp, seconds.
    time_s: Vec<f32>,
    /// With scene flow: each point's velocity from the latest flow, m/s (empty: unknown).
    velocity_mps: Vec<[f32; 3]>,
    sensor: Vec<u8>,
    /// Per point: seen through (solidity check; empty when the check is off).
    not_solid: Vec<bool>,
}

/// Streaming object discovery over synchronized frames.
#[derive(Debug, Clone)]
pub struct Discoverer {
    params: DiscoveryParams,
    ground: GroundModel,
    window: VecDeque<WindowFrame>,
    num_sensors: u32,
    /// MODEST baseline: past traversals for the persistence prior (single-scale clustering only).
    traversals: Option<Arc<modest::Traversals>>,
    pp: modest::PpParams,
}

impl Discoverer {
    /// A discoverer for a site with `num_sensors` sensors and an empty ground model.
    pub fn new(params: DiscoveryParams, num_sensors: u32) -> Result<Self, GroundParamsError> {
        let ground = GroundModel::new(params.ground.clone())?;
        Ok(Self {
            params,
            ground,
            window: VecDeque::new(),
            num_sensors: num_sensors.max(1),
            traversals: None,
            pp: modest::PpParams::default(),
        })
    }

    /// A discoverer starting from an already learned ground model (e.g. loaded with the site).
    pub fn with_ground(params: DiscoveryParams, ground: GroundModel, num_sensors: u32) -> Self {
        Self {
            params,
            ground,
            window: VecDeque::new(),
            num_sensors: num_sensors.max(1),
            traversals: None,
            pp: modest::PpParams::default(),
        }
    }

    /// Turns the single-scale clusterer into the MODEST baseline adapted to an RSU: clusters are
    /// kept only when their persistence prior against these past traversals (time-window
    /// snapshots of the site) says they are ephemeral (`PpParams::keeps_cluster`). Parked
    /// vehicles are persistent and therefore missed, as MODEST misses them.
    pub fn set_traversals(&mut self, traversals: modest::Traversals, pp: modest::PpParams) {
        self.traversals = Some(Arc::new(traversals));
        self.pp = pp;
    }

    /// The ground model as learned so far.
    pub fn ground(&self) -> &GroundModel {
        &self.ground
    }

    /// The parameters.
    pub fn params(&self) -> &DiscoveryParams {
        &self.params
    }

    /// Integrates a frame into the ground model only (a warm-up pass; no discovery).
    pub fn learn_ground(&mut self, frame: &SyncFrame) {
        let (xyz, _, _) = self.roi_points(frame);
        self.ground.update(&xyz);
    }

    fn roi_points(&self, frame: &SyncFrame) -> (Vec<[f32; 3]>, Vec<u8>, Vec<f32>) {
        let r2 = self.params.roi_range_m * self.params.roi_range_m;
        let mut xyz = Vec::new();
        let mut sensor = Vec::new();
        let mut time_s = Vec::new();
        for c in &frame.clouds {
            for (i, p) in c.xyz_site.iter().enumerate() {
                if p.iter().all(|v| v.is_finite()) && p[0] * p[0] + p[1] * p[1] <= r2 {
                    xyz.push(*p);
                    sensor.push(c.sensor);
                    time_s.push(c.time_s.get(i).copied().unwrap_or(0.0));
                }
            }
        }
        (xyz, sensor, time_s)
    }

    /// Processes one frame: updates the ground model and the window, returns the objects of the
    /// aggregated window (sorted by descending score, ties by position) and the frame's counters.
    ///
    /// The steps: the frame's points inside the ROI (`Self::roi_points`); the ground model
    /// updated with them and the ground this frame is judged against (`frame_ground`); its
    /// non-ground points below the height cap (`non_ground_points`), marked where rays see
    /// through (`mark_see_through`); the window advanced, scene-flow aligned where configured
    /// (`advance_window`); the window aggregated (`aggregate_window`); clusters found and
    /// judged (`find_objects` with a `ClusterJudge`); pieces of one vehicle reassembled
    /// (`reassemble`); objects built and scored (`discovered_objects`).
    pub fn process(&mut self, frame: &SyncFrame) -> (Vec<DiscoveredObject>, FrameStats) {
        let mut stats = FrameStats::default();
        let (xyz, sensor, time_s) = self.roi_points(frame);
        stats.roi_points = xyz.len() as u32;
        self.ground.update(&xyz);
        stats.learned_ground = self.ground.is_learned();
        let ground = frame_ground(&self.ground, &self.params.ground, &xyz);
        let (mut kept, (ground_xy, ground_sensor)) = non_ground_points(
            &ground,
            self.params.max_object_height_m,
            frame.stamp_ns,
            (&xyz, &sensor, &time_s),
        );
        stats.ground_points = ground_xy.len() as u32;
        let ground_hits = if (self.params.completion.enabled || self.params.open_footprint.enabled)
            && self.params.clusterer == Clusterer::MultiScale
        {
            GroundHits::build_with_sensors(&ground_xy, &ground_sensor)
        } else {
            GroundHits::default()
        };
        mark_see_through(&mut kept, frame, &self.params.solidity);
        stats.flow_failed = !advance_window(&mut self.window, kept, &self.params);

        let agg = aggregate_window(&self.window, self.params.flow.is_some(), frame.stamp_ns);
        stats.window_points = agg.xyz.len() as u32;
        let judge = ClusterJudge {
            params: &self.params,
            agg: &agg,
            ground: &ground,
            ground_hits: &ground_hits,
            origins: sensor_origins(frame),
            completed: Cell::new(0),
            open_footprints: Cell::new(0),
            on_islands: Cell::new(0),
        };
        let pp = self.traversals.as_deref().map(|t| (t, &self.pp));
        let mut found = find_objects(&judge, pp, &mut stats);
        stats.completed = judge.completed.get();
        stats.open_footprints = judge.open_footprints.get();
        stats.on_islands = judge.on_islands.get();
        reassemble(&judge, &mut found);
        let objects = discovered_objects(found, &agg, self.window.len() as u32, self.num_sensors);
        stats.objects = objects.len() as u32;
        (objects, stats)
    }
    /// The objects of boxes another detector found in `frame` (self-training's pseudo-labels):
    /// each box takes the frame's non-ground points inside it (within `prior.margin_m`; a point
    /// inside several goes to the highest-scored box), boxes with fewer than `prior.min_points`
    /// are dropped; with `prior.refit` each object's box is discovery's L-shape fit of its
    /// points where that fit passes the dimension filter (the detector says what is a vehicle,
    /// the points where its faces are), else the detector's; with `prior.fuse_score` each
    /// object's score is the geometric mean of the detector's and discovery's score of its
    /// points and box ([`score`]: point count, size, BEV fill, sensors), so a box the points
    /// do not bear out ranks below one they do. Updates the ground model as [`Self::process`] does; the window is not used,
    /// so every object is of this frame alone (`num_frames` 1).
    pub fn objects_in_boxes(
        &mut self,
        frame: &SyncFrame,
        boxes: &[BoxPrior],
        prior: &PriorParams,
    ) -> Vec<DiscoveredObject> {
        let (xyz, sensor, time_s) = self.roi_points(frame);
        self.ground.update(&xyz);
        let ground = frame_ground(&self.ground, &self.params.ground, &xyz);
        let (kept, _) = non_ground_points(
            &ground,
            self.params.max_object_height_m,
            frame.stamp_ns,
            (&xyz, &sensor, &time_s),
        );
        let mut objects =
            prior::objects_of_boxes(boxes, prior, &kept.xyz, &kept.sensor, &kept.time_s);
        for o in &mut objects {
            if prior.refit
                && let Some(b) = self.refit(&ground, &o.points)
            {
                o.fitted = b;
            }
            if prior.fuse_score {
                let evidence = score(&ScoreInputs {
                    fitted: &o.fitted,
                    points: &o.points,
                    num_sensors: o.num_sensors,
                    site_sensors: self.num_sensors,
                    num_frames: 1,
                    window_frames: 1,
                });
                o.score = (o.score * evidence).sqrt();
            }
        }
        objects
    }

    /// Discovery's own box of a detector box's points: the L-shape fit over the local ground,
    /// when it succeeds and passes the dimension filter (else `None`: the detector's box stays).
    fn refit(&self, ground: &GroundModel, points: &[[f32; 3]]) -> Option<FittedBox> {
        let n = points.len();
        let (sx, sy) = points.iter().fold((0.0, 0.0), |(x, y), p| {
            (x + f64::from(p[0]), y + f64::from(p[1]))
        });
        let g = ground
            .height_at((sx / n as f64) as f32, (sy / n as f64) as f32)
            .map(f64::from);
        let idx: Vec<u32> = (0..n as u32).collect();
        let b = fit_l_shape(points, &idx, g, &self.params.lshape).ok()?;
        self.params.filter.check(&b, n).is_ok().then_some(b)
    }
}

/// The ground a frame is judged against: the learned `model` once it is learned, else (before it
/// has seen enough frames) a model of this frame's points `xyz` alone, or the unlearned model
/// when even that cannot be fitted.
fn frame_ground<'a>(
    model: &'a GroundModel,
    params: &GroundParams,
    xyz: &[[f32; 3]],
) -> Cow<'a, GroundModel> {
    if model.is_learned() {
        Cow::Borrowed(model)
    } else {
        Cow::Owned(
            GroundModel::from_single_frame(params.clone(), xyz).unwrap_or_else(|_| model.clone()),
        )
    }
}

/// Each sensor's position in the site frame, indexed by sensor index (`None` where unknown).
fn sensor_origins(frame: &SyncFrame) -> Vec<Option<[f32; 3]>> {
    let n = frame
        .clouds
        .iter()
        .map(|c| usize::from(c.sensor) + 1)
        .max()
        .unwrap_or(0);
    let mut origins = vec![None; n];
    for c in &frame.clouds {
        origins[usize::from(c.sensor)] = c.origin_site;
    }
    origins
}

/// The window frame of the ROI points `(xyz, sensor, time_s)` (site frame, metres; sensor index;
/// capture time after `stamp_ns`, seconds) at least `ground_tolerance_m` above `ground` and at
/// most `max_object_height_m` above it (tree crowns and facades above are ignored), and the
/// BEV positions and sensor indices of the ground points (less than `ground_tolerance_m` above
/// it). Points where the ground is unknown are neither.
fn non_ground_points(
    ground: &GroundModel,
    max_object_height_m: f32,
    stamp_ns: i64,
    (xyz, sensor, time_s): (&[[f32; 3]], &[u8], &[f32]),
) -> (WindowFrame, (Vec<[f32; 2]>, Vec<u8>)) {
    let tol = ground.params().ground_tolerance_m;
    let (mut ground_xy, mut ground_sensor) = (Vec::new(), Vec::new());
    let mut kept = WindowFrame {
        stamp_ns,
        xyz: Vec::new(),
        time_s: Vec::new(),
        velocity_mps: Vec::new(),
        sensor: Vec::new(),
        not_solid: Vec::new(),
    };
    for ((p, s), t) in xyz.iter().zip(sensor).zip(time_s) {
        let Some(g) = ground.height_at(p[0], p[1]) else {
            continue;
        };
        let dz = p[2] - g;
        if dz < tol {
            ground_xy.push([p[0], p[1]]);
            ground_sensor.push(*s);
        } else if dz <= max_object_height_m {
            kept.xyz.push(*p);
            kept.sensor.push(*s);
            kept.time_s.push(*t);
        }
    }
    (kept, (ground_xy, ground_sensor))
}

/// The solidity check's per-point marks on `kept` (`not_solid`): points a ray of their own
/// sensor (from its origin in `frame`) passes under elsewhere, so a see-through structure can
/// be told from a solid body. Nothing when the check is off (`max_see_through_share >= 1`).
fn mark_see_through(kept: &mut WindowFrame, frame: &SyncFrame, sol: &SolidityParams) {
    if sol.max_see_through_share >= 1.0 {
        return;
    }
    let low = LowestPointMap::build(&kept.xyz, sol.cell_m);
    let origins: Vec<Option<[f32; 3]>> = kept
        .sensor
        .iter()
        .map(|&s| {
            frame
                .clouds
                .iter()
                .find(|c| c.sensor == s)
                .and_then(|c| c.origin_site)
        })
        .collect();
    kept.not_solid = low.mark(&kept.xyz, &origins, sol);
}

/// Pushes `kept` as the newest frame of `window` (newest first), keeping the last
/// `window_frames` (at least 1). With scene flow and more than one window frame, the earlier
/// frames are first moved onto `kept`'s time ([`align_window`]). Returns false when that flow
/// failed (the window is then aggregated as it is).
fn advance_window(
    window: &mut VecDeque<WindowFrame>,
    mut kept: WindowFrame,
    params: &DiscoveryParams,
) -> bool {
    let window_frames = params.window_frames.max(1);
    let mut flow_ok = true;
    if let Some(fp) = &params.flow
        && window_frames > 1
    {
        flow_ok = align_window(window, &mut kept, fp, window_frames);
    }
    window.push_front(kept);
    window.truncate(window_frames);
    flow_ok
}

/// The window's points aggregated for clustering, all vectors indexed alike.
#[derive(Debug, Clone, Default)]
struct Aggregate {
    /// Site frame, metres.
    xyz: Vec<[f32; 3]>,
    /// `(frame age in the window, 0 = current; sensor index)`.
    tag: Vec<(u8, u8)>,
    /// Seen through (the solidity check; false where not checked).
    not_solid: Vec<bool>,
    /// Capture time relative to the current frame's stamp, seconds.
    time_s: Vec<f32>,
}

/// The points of every window frame (newest first) in one cloud. As they are, each point's
/// time shifted to be relative to `stamp_ns` (the current frame); or, with `flow_aligned` (every
/// frame already on the current frame's time), each point with a velocity deskewed to its
/// frame's stamp in BEV (`p - v t`: vehicles move on the ground, and the flow's vertical part is
/// mostly the roll/pitch noise of its ICP), its time then 0.
fn aggregate_window(
    window: &VecDeque<WindowFrame>,
    flow_aligned: bool,
    stamp_ns: i64,
) -> Aggregate {
    let mut agg = Aggregate::default();
    for (age, wf) in window.iter().enumerate() {
        if flow_aligned && wf.velocity_mps.len() == wf.xyz.len() {
            for ((p, v), t) in wf.xyz.iter().zip(&wf.velocity_mps).zip(&wf.time_s) {
                agg.xyz.push([p[0] - v[0] * t, p[1] - v[1] * t, p[2]]);
            }
            agg.time_s.extend(std::iter::repeat_n(0.0, wf.xyz.len()));
        } else {
            agg.xyz.extend_from_slice(&wf.xyz);
            // Relative to the current frame; frames moved by scene flow are on its time already.
            let shift_s = if flow_aligned {
                0.0
            } else {
                ((wf.stamp_ns - stamp_ns) as f64 * 1e-9) as f32
            };
            agg.time_s.extend(wf.time_s.iter().map(|t| t + shift_s));
        }
        agg.tag.extend(wf.sensor.iter().map(|&s| (age as u8, s)));
        if wf.not_solid.len() == wf.xyz.len() {
            agg.not_solid.extend_from_slice(&wf.not_solid);
        } else {
            agg.not_solid
                .extend(std::iter::repeat_n(false, wf.xyz.len()));
        }
    }
    agg
}

/// A cluster and its fitted box (site frame): its point indices into the [`Aggregate`].
type Found = (Vec<u32>, FittedBox);

/// Judges clusters of the aggregate: fits their boxes and applies the vehicle filters.
struct ClusterJudge<'a> {
    params: &'a DiscoveryParams,
    agg: &'a Aggregate,
    /// The ground the frame is judged against (the box bottoms).
    ground: &'a GroundModel,
    /// The current frame's ground returns (partial-view completion's evidence).
    ground_hits: &'a GroundHits,
    /// Each sensor's position in the site frame, by sensor index.
    origins: Vec<Option<[f32; 3]>>,
    /// Boxes completed from partial views so far.
    completed: Cell<u32>,
    /// Boxes rejected by the open-footprint check so far.
    open_footprints: Cell<u32>,
    /// Clusters rejected for standing on a ground island so far.
    on_islands: Cell<u32>,
}

impl ClusterJudge<'_> {
    /// The ground height under a BEV position, metres.
    fn ground_at(&self, c: &[f64; 3]) -> Option<f64> {
        self.ground
            .height_at(c[0] as f32, c[1] as f32)
            .map(f64::from)
    }

    /// Fits one cluster's box (points `idx`) before the dimension filter: `Err(Discard)` for a
    /// see-through structure (its fragments must not come back at a finer scale), `Err(Retry)`
    /// for anything else that cannot be a vehicle (too few or too many points, a bounding box
    /// larger than any vehicle's, standing on a ground island, no L-shape fit).
    fn fit_box(&self, idx: &[u32]) -> Result<FittedBox, Verdict> {
        let f = &self.params.filter;
        if idx.len() < f.min_points || idx.len() > f.max_points {
            return Err(Verdict::Retry);
        }
        let agg = &self.agg.xyz;
        let (mut cx, mut cy) = (0.0_f64, 0.0_f64);
        let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
        for &i in idx {
            let p = agg[i as usize];
            cx += f64::from(p[0]);
            cy += f64::from(p[1]);
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        let n = idx.len() as f64;
        let g = self.ground_at(&[cx / n, cy / n, 0.0]);
        // Cheap rejections before the heading search: a rotated l x w rectangle's axis-aligned
        // bounds are at most l + w on each side; the box spans ground to top.
        let side_limit = (f.max_length_m + f.max_width_m) as f32;
        let top_above_ground = f64::from(hi[2]) - g.unwrap_or(f64::from(lo[2]));
        if hi[0] - lo[0] > side_limit
            || hi[1] - lo[1] > side_limit
            || top_above_ground > f.max_height_m
        {
            return Err(Verdict::Retry);
        }
        // After the size check: the cells looked at are those of a vehicle-sized rectangle.
        if self.ground.island_within([lo[0], lo[1]], [hi[0], hi[1]]) {
            self.on_islands.set(self.on_islands.get() + 1);
            return Err(Verdict::Retry);
        }
        let sol = &self.params.solidity;
        if sol.max_see_through_share < 1.0 {
            let through = idx
                .iter()
                .filter(|&&i| self.agg.not_solid[i as usize])
                .count();
            if through as f32 > sol.max_see_through_share * idx.len() as f32 {
                return Err(Verdict::Discard);
            }
        }
        fit_l_shape(agg, idx, g, &self.params.lshape).map_err(|_| Verdict::Retry)
    }

    /// A fitted box of `idx` that passes the dimension filter.
    fn fit(&self, idx: &[u32]) -> Option<FittedBox> {
        let b = self.fit_box(idx).ok()?;
        self.params.filter.check(&b, idx.len()).is_ok().then_some(b)
    }

    /// The box of a cluster `idx` whose fitted box `b` is too short or too narrow for the filter,
    /// completed from its partial view ([`completion`]) when the ground bears that out, the
    /// completed box passes the filter and it overlaps none of the boxes `accepted` so far (a
    /// fragment left beside a vehicle already found is not a second one). The sensor that saw
    /// most of its points decides which sides were seen.
    fn completed(&self, idx: &[u32], b: &FittedBox, accepted: &[Found]) -> Option<FittedBox> {
        let mut per_sensor = vec![0_u32; self.origins.len()];
        for &i in idx {
            if let Some(n) = per_sensor.get_mut(usize::from(self.agg.tag[i as usize].1)) {
                *n += 1;
            }
        }
        let sensor = (0..per_sensor.len()).max_by_key(|&s| (per_sensor[s], usize::MAX - s))?;
        let origin = self.origins[sensor]?;
        let c = completion::complete(
            b,
            idx.len(),
            [f64::from(origin[0]), f64::from(origin[1])],
            self.ground_hits,
            &self.params.completion,
        )?;
        self.params.filter.check(&c, idx.len()).ok()?;
        let rc = rotated_of(&c);
        let clear = accepted.iter().all(|(_, f)| {
            let rf = rotated_of(f);
            bev_intersection_area_m2(&rc, &rf)
                < MERGE_MIN_OVERLAP * rc.bev_area_m2().min(rf.bev_area_m2())
        });
        clear.then_some(c)
    }

    /// Judges one cluster: its box when it passes the filter, or its two rigid parts when it is
    /// an articulated vehicle whose parts both do. The split is tried before the filter, since a
    /// tractor and trailer together may be longer than any rigid vehicle. With `complete` (the
    /// last scale of multi-scale clustering, so finer scales' fragments of a larger vehicle get
    /// their chance to join first), a box rejected only for being too short or too narrow is
    /// completed from its partial view where the ground bears that out and no box `accepted`
    /// so far is in the way ([`Self::completed`]).
    fn judge(&self, idx: &[u32], complete: bool, accepted: &[Found]) -> (Verdict, Vec<Found>) {
        let b = match self.fit_box(idx) {
            Ok(b) => b,
            Err(verdict) => return (verdict, Vec::new()),
        };
        if let Some((a, c)) = split_articulated(&self.agg.xyz, idx, &b, &self.params.articulation)
            && let (Some(ba), Some(bc)) = (self.fit(&a), self.fit(&c))
        {
            return (Verdict::Accept, vec![(a, ba), (c, bc)]);
        }
        match self.params.filter.check(&b, idx.len()) {
            Ok(())
                if footprint::open_beneath(
                    &b,
                    self.ground_hits,
                    &self.origins,
                    &self.params.open_footprint,
                ) =>
            {
                self.open_footprints.set(self.open_footprints.get() + 1);
                (Verdict::Retry, Vec::new())
            }
            Ok(()) => (Verdict::Accept, vec![(idx.to_vec(), b)]),
            Err(Rejection::TooShort | Rejection::TooNarrow)
                if complete
                    && b.length_m <= self.params.filter.max_length_m
                    && b.width_m <= self.params.filter.max_width_m =>
            {
                match self.completed(idx, &b, accepted) {
                    Some(c) => {
                        self.completed.set(self.completed.get() + 1);
                        (Verdict::Accept, vec![(idx.to_vec(), c)])
                    }
                    None => (Verdict::Retry, Vec::new()),
                }
            }
            Err(_) => (Verdict::Retry, Vec::new()),
        }
    }
}

/// The accepted clusters of the aggregate with their boxes, by the configured clusterer:
/// multi-scale clustering with `judge` deciding each cluster, or one DBSCAN radius with every
/// cluster judged (the baselines), MODEST's persistence prior `pp` (past traversals and their
/// test) first dropping clusters that are not ephemeral. Sets `stats.clusters`; a clustering
/// call that fails yields no objects and is recorded in `stats.clustering_error`.
fn find_objects(
    judge: &ClusterJudge<'_>,
    pp: Option<(&modest::Traversals, &modest::PpParams)>,
    stats: &mut FrameStats,
) -> Vec<Found> {
    let params = judge.params;
    let agg = &judge.agg.xyz;
    let mut found: Vec<Found> = Vec::new();
    match params.clusterer {
        Clusterer::MultiScale => {
            let mut clusters = 0_u32;
            let last_scale = params.multi_scale.scales.len().saturating_sub(1);
            let res = multi_scale_clusters(agg, None, &params.multi_scale, |idx, scale| {
                clusters += 1;
                let (verdict, parts) = judge.judge(idx, scale == last_scale, &found);
                found.extend(parts);
                verdict
            });
            stats.clusters = clusters;
            if let Err(e) = res {
                stats.clustering_error = Some(e.kind());
                found.clear();
            }
        }
        Clusterer::SingleScale => match dbscan(agg, None, &params.single_scale, 1.0) {
            Ok(c) => {
                let members = c.members();
                stats.clusters = members.len() as u32;
                let pp = pp.map(|(t, test)| (t.pp_scores(agg), test));
                for m in members {
                    if let Some((pp, test)) = &pp {
                        let cluster_pp: Vec<f32> = m.iter().map(|&i| pp[i as usize]).collect();
                        if !test.keeps_cluster(&cluster_pp) {
                            continue;
                        }
                    }
                    found.extend(judge.judge(&m, false, &[]).1);
                }
            }
            Err(e) => stats.clustering_error = Some(e.kind()),
        },
    }
    found
}

/// Reassembles vehicles clustered in pieces, in place: while some pair of boxes changes
/// ([`reassembled_pair`]), the first such pair (in index order) is replaced by its new parts,
/// at most `4 * found.len()` times (the count at the start), which bounds the cost.
fn reassemble(judge: &ClusterJudge<'_>, found: &mut Vec<Found>) {
    let mut budget = 4 * found.len();
    'reassemble: while budget > 0 {
        budget -= 1;
        for i in 0..found.len() {
            for j in i + 1..found.len() {
                let Some(parts) = reassembled_pair(judge, &found[i], &found[j]) else {
                    continue;
                };
                let mut parts = parts.into_iter();
                if let Some(p) = parts.next() {
                    found[i] = p;
                }
                match parts.next() {
                    Some(q) => found[j] = q,
                    None => {
                        found.remove(j);
                    }
                }
                continue 'reassemble;
            }
        }
        break;
    }
}

/// What replaces two accepted boxes `first` and `second`, or `None` when they stay. Two
/// overlapping boxes whose points share a height band (at a fine scale a dense window can cut a
/// trailer into its side wall and its front) become one when their union fits as a vehicle. Two
/// boxes end to end may be one articulated vehicle cut elsewhere than at its hitch (a cab alone,
/// its chassis with the trailer): their union is re-cut at its valley. A change is made only
/// when every new part fits as a vehicle and the parts differ from the pair.
fn reassembled_pair(judge: &ClusterJudge<'_>, first: &Found, second: &Found) -> Option<Vec<Found>> {
    let agg = &judge.agg.xyz;
    let art = &judge.params.articulation;
    let (a, b) = (&first.1, &second.1);
    let (ra, rb) = (rotated_of(a), rotated_of(b));
    let overlap =
        bev_intersection_area_m2(&ra, &rb) / ra.bev_area_m2().min(rb.bev_area_m2()).max(1e-6);
    // Pieces of one body share a height band; a crown above a car does not.
    let z_range = |idx: &[u32]| {
        idx.iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &k| {
                let z = agg[k as usize][2];
                (lo.min(z), hi.max(z))
            })
    };
    let overlapping = overlap >= MERGE_MIN_OVERLAP && {
        let (za, zb) = (z_range(&first.0), z_range(&second.0));
        za.1.min(zb.1) - za.0.max(zb.0) >= MERGE_MIN_Z_OVERLAP_M
    };
    let chained = a.length_m + b.length_m > art.min_length_m
        && end_to_end(
            a,
            b,
            REJOIN_MAX_YAW_DIFF_RAD,
            REJOIN_MAX_LATERAL_M,
            REJOIN_MAX_GAP_M,
        );
    if !overlapping && !chained {
        return None;
    }
    let mut union = first.0.clone();
    union.extend_from_slice(&second.0);
    union.sort_unstable();
    let ub = judge.fit_box(&union).ok()?;
    let parts = if let Some((p, q)) = split_articulated(agg, &union, &ub, art)
        && let (Some(bp), Some(bq)) = (judge.fit(&p), judge.fit(&q))
    {
        vec![(p, bp), (q, bq)]
    } else if overlapping && judge.params.filter.check(&ub, union.len()).is_ok() {
        vec![(union, ub)]
    } else {
        return None;
    };
    let sorted = |v: &[u32]| {
        let mut v = v.to_vec();
        v.sort_unstable();
        v
    };
    if parts.len() == 2 && parts[0].0 == sorted(&first.0) && parts[1].0 == sorted(&second.0) {
        return None;
    }
    Some(parts)
}

/// The discovered objects of the accepted clusters: each with its points and their times, its
/// point counts per (frame age, sensor), and its score ([`score()`]) against `site_sensors` and a
/// window of `window_frames` frames; sorted by descending score, ties by BEV position.
fn discovered_objects(
    found: Vec<Found>,
    agg: &Aggregate,
    window_frames: u32,
    site_sensors: u32,
) -> Vec<DiscoveredObject> {
    let mut objects: Vec<DiscoveredObject> = found
        .into_iter()
        .map(|(idx, fitted)| {
            let mut sources: Vec<PointSource> = Vec::new();
            let mut pts = Vec::with_capacity(idx.len());
            let mut src_sorted: Vec<(u8, u8)> = idx.iter().map(|&i| agg.tag[i as usize]).collect();
            src_sorted.sort_unstable();
            for s in src_sorted {
                match sources.last_mut() {
                    Some(last) if (last.0, last.1) == s => last.2 += 1,
                    _ => sources.push((s.0, s.1, 1)),
                }
            }
            let mut times = Vec::with_capacity(idx.len());
            for &i in &idx {
                pts.push(agg.xyz[i as usize]);
                times.push(agg.time_s.get(i as usize).copied().unwrap_or(0.0));
            }
            let mut sensors: Vec<u8> = sources.iter().map(|s| s.1).collect();
            sensors.sort_unstable();
            sensors.dedup();
            let mut frames: Vec<u8> = sources.iter().map(|s| s.0).collect();
            frames.sort_unstable();
            frames.dedup();
            let inputs = ScoreInputs {
                fitted: &fitted,
                points: &pts,
                num_sensors: sensors.len() as u32,
                site_sensors,
                num_frames: frames.len() as u32,
                window_frames,
            };
            DiscoveredObject {
                score: score(&inputs),
                fitted,
                num_points: idx.len() as u32,
                num_sensors: sensors.len() as u32,
                num_frames: frames.len() as u32,
                sources,
                points: pts,
                point_time_s: times,
            }
        })
        .collect();
    objects.sort_by(|a, b| {
        b.score
            .total_cmp(&a.score)
            .then(a.fitted.centre[0].total_cmp(&b.fitted.centre[0]))
            .then(a.fitted.centre[1].total_cmp(&b.fitted.centre[1]))
    });
    objects
}

#[cfg(test)]
mod tests;
