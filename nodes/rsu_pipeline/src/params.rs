//! The typed params of the three nodes (`rsu_discovery`, `rsu_tracker`, `rsu_recorder`), as their
//! ROS 2 params files in `config/` hold them, and the loader both the nodes and `rsu label` use.
//!
//! Every struct is `#[serde(default, deny_unknown_fields)]`: a file may give only some keys, a key
//! no struct knows is an error naming it. Defaults are the best method's (`rsu label --method
//! refined`). Raw params become checked ones once, by [`Validate`]: the error names the full
//! dotted key as written in the file (`discovery.multi_scale.eps_m`), its value and its range.

pub mod file;

use std::path::{Path, PathBuf};

use rsu_perception::discovery::{DiscoveryParams, PriorParams};
use rsu_perception::refine::RefineParams;
use rsu_perception::track::TrackerParams;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use serde_norway::{Mapping, Value};

pub use file::{ParamError, Validate, check_absolute_topic, check_range};

/// The node names the params files address (`/<name>:` sections; `/**` applies to all three).
pub const DISCOVERY_NODE: &str = "rsu_discovery";
/// See [`DISCOVERY_NODE`].
pub const TRACKER_NODE: &str = "rsu_tracker";
/// See [`DISCOVERY_NODE`].
pub const RECORDER_NODE: &str = "rsu_recorder";

/// The largest `max_sync_gap_ms`: one minute (sensors further apart are not one frame).
pub const MAX_SYNC_GAP_MS: f64 = 60_000.0;

/// Params of `rsu_discovery`: frame sync of the sensor topics, then object discovery.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DiscoveryNodeParams {
    /// Sensor topics (sensor_msgs/PointCloud2), absolute names; one synchronized frame holds one
    /// cloud of each. `rsu label` takes the bag's topics (or `--topics`) instead.
    pub sensor_topics: Vec<String>,
    /// Output topic of the discovered objects (rsu_msgs/DiscoveredObjectArray), absolute.
    pub discovered_topic: String,
    /// Output topic of the same boxes as vision_msgs/Detection3DArray, absolute.
    pub detections_topic: String,
    /// The fixed (site) frame the objects are given in; empty: the root of the /tf_static tree.
    pub fixed_frame: String,
    /// Largest stamp difference between the sensors of one synchronized frame, milliseconds, in
    /// [0, 60000].
    pub max_sync_gap_ms: f64,
    /// Where the objects come from: `discovery` (clustering, the default) or `detector` (a
    /// trained BEV detector's boxes, each with the frame's non-ground points inside it, so the
    /// tracker and refinement work on them as on clustered objects).
    pub source: Source,
    /// The detector of `source: detector` (unused otherwise).
    pub detector: DetectorSourceParams,
    /// The discovery stages (`source: detector` uses the ground model and the box fit only).
    pub discovery: DiscoveryParams,
    /// The static transforms topic (tf2_msgs/TFMessage, latched), absolute.
    pub tf_static_topic: String,
    /// A site description (as `rsu simulate` writes site.yaml) whose sensor poses (by topic) and
    /// site frame override /tf_static; empty: /tf_static only.
    pub site_file: String,
    /// Reliability the sensor topics are subscribed with: `best_effort` (matches every LiDAR
    /// driver, as ROS's SensorDataQoS) or `reliable` (a replay that must not lose a cloud; matches
    /// reliable publishers only).
    pub sensor_qos: SensorQos,
    /// Synchronized frames waiting for discovery at most, in [1, 1000]; when the queue is full the
    /// oldest waiting frame is dropped (and counted).
    pub queue_depth_frames: u32,
    /// A waiting frame older than the newest frame received by more than this (message time,
    /// milliseconds) is dropped and counted instead of discovered, in [0, 60000]; 0: never.
    pub max_frame_age_ms: f64,
    /// Synchronized frames the ground model learns from before the first is discovered (they are
    /// then discovered in order, as `rsu label`'s warm-up pass does), in [0, 1000]; skipped when
    /// `ground_model_file` holds a model.
    pub ground_warmup_frames: u32,
    /// A ground model file (`ground_model.json` as `rsu label` writes it): loaded at start when it
    /// exists, and written back (atomically) with what this run learned when the node stops; empty:
    /// none.
    pub ground_model_file: String,
    /// A site memory file (`site_memory.json` as `rsu label` writes it): loaded at start when it
    /// exists (objects on what it holds for permanent structure are dropped, by
    /// `discovery.site_memory`), and written back (atomically) with this run added when the node
    /// stops; empty: none.
    pub site_memory_file: String,
    /// Topic of the input's end (rsu_msgs/StreamEnd, latched; `rsu play` publishes it at the end
    /// of a bag), absolute.
    pub sensors_end_topic: String,
    /// Topic this node announces the end of its own output on (rsu_msgs/StreamEnd, latched), once
    /// its input has ended and every frame is out, absolute.
    pub end_topic: String,
    /// After the input's end, and after each cloud that still comes in (a receive task behind the
    /// player), how long to wait for clouds it counted that have not arrived yet, milliseconds, in
    /// [0, 60000].
    pub end_wait_ms: f64,
}

/// Where the discovery node's (and `rsu label`'s) objects come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    /// Discovery: ground removal, multi-scale clustering, L-shape boxes (no training needed).
    #[default]
    Discovery,
    /// A checkpoint of `rsu train` / `rsu self-train` (`detector.checkpoint`).
    Detector,
}

impl Source {
    /// The name as params files write it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Discovery => "discovery",
            Self::Detector => "detector",
        }
    }
}

/// The detector of `source: detector`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetectorSourceParams {
    /// The checkpoint directory (`rsu train --out`, a self-training round's `checkpoint/`);
    /// needed with `source: detector`.
    pub checkpoint: String,
    /// Boxes scored lower are dropped (the checkpoint's calibrated score where it has one), in
    /// [0, 1).
    pub score_threshold: f64,
    /// A non-ground point belongs to a box within this of it, metres, in [0, 2].
    pub box_margin_m: f64,
    /// Boxes with fewer points are dropped, in [1, 10000].
    pub min_points: u32,
    /// Replace a box by discovery's L-shape fit of its points where that fit passes the
    /// dimension filter.
    pub refit: bool,
    /// Score each object by the geometric mean of the detector's and discovery's score of it.
    pub fuse_score: bool,
}

impl Default for DetectorSourceParams {
    /// Self-training's pseudo-labeling (`rsu self-train --score-threshold 0.3`).
    fn default() -> Self {
        let p = PriorParams::default();
        Self {
            checkpoint: String::new(),
            score_threshold: 0.3,
            box_margin_m: p.margin_m,
            min_points: p.min_points,
            refit: p.refit,
            fuse_score: p.fuse_score,
        }
    }
}

impl DetectorSourceParams {
    /// How the boxes gather their points.
    pub fn prior(&self) -> PriorParams {
        PriorParams {
            margin_m: self.box_margin_m,
            min_points: self.min_points,
            refit: self.refit,
            fuse_score: self.fuse_score,
        }
    }

    fn validate(&self, source: Source) -> Result<(), ParamError> {
        if source == Source::Detector && self.checkpoint.is_empty() {
            return Err(ParamError::invalid(
                "detector.checkpoint",
                "source: detector needs a checkpoint directory (rsu train --out)",
            ));
        }
        if !(self.score_threshold.is_finite() && (0.0..1.0).contains(&self.score_threshold)) {
            return Err(ParamError::invalid(
                "detector.score_threshold",
                format!(
                    "{} is out of range: must be in [0, 1)",
                    self.score_threshold
                ),
            ));
        }
        if !(self.box_margin_m.is_finite() && (0.0..=2.0).contains(&self.box_margin_m)) {
            return Err(ParamError::invalid(
                "detector.box_margin_m",
                format!(
                    "{} is out of range: must be in [0, 2] metres",
                    self.box_margin_m
                ),
            ));
        }
        check_range("detector.min_points", self.min_points, 1, 10_000).map(drop)
    }
}

/// The reliability of the sensor subscriptions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SensorQos {
    /// BestEffort, KeepLast (ROS's SensorDataQoS): matches every publisher.
    #[default]
    BestEffort,
    /// Reliable, KeepLast: no cloud lost between a reliable publisher and this node.
    Reliable,
}

impl Default for DiscoveryNodeParams {
    fn default() -> Self {
        Self {
            sensor_topics: vec!["/ouster/points".into()],
            discovered_topic: "/rsu/discovered".into(),
            detections_topic: "/rsu/detections".into(),
            fixed_frame: String::new(),
            max_sync_gap_ms: 50.0,
            source: Source::Discovery,
            detector: DetectorSourceParams::default(),
            discovery: DiscoveryParams::default(),
            tf_static_topic: "/tf_static".into(),
            site_file: String::new(),
            sensor_qos: SensorQos::BestEffort,
            queue_depth_frames: 8,
            max_frame_age_ms: 1000.0,
            ground_warmup_frames: 30,
            ground_model_file: String::new(),
            site_memory_file: String::new(),
            sensors_end_topic: "/rsu/play/end".into(),
            end_topic: "/rsu/discovered/end".into(),
            end_wait_ms: 3000.0,
        }
    }
}

/// Params of `rsu_tracker`: tracking and online refinement of the discovered objects.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerNodeParams {
    /// Input topic of the discovered objects (rsu_msgs/DiscoveredObjectArray), absolute.
    pub input_topic: String,
    /// Output topic of the tracked, refined objects, absolute.
    pub objects_topic: String,
    /// Output topic of the same boxes as vision_msgs/Detection3DArray, absolute.
    pub tracked_detections_topic: String,
    /// Output topic of the RViz / Foxglove markers (visualization_msgs/MarkerArray), absolute.
    pub markers_topic: String,
    /// Online refinement of every track's box (false: the tracker's filtered boxes). `rsu label`
    /// takes it from `--method` (`online` or `tracked`) instead.
    pub online_refinement: bool,
    /// The tracker (same values as the recorder's, so tracklets agree).
    pub tracker: TrackerParams,
    /// Refinement; the tracker node reads the shared and the `online_*` keys (see
    /// [`RefineParams`]: each field says whether online, offline or both use it).
    pub refine: RefineParams,
}

impl Default for TrackerNodeParams {
    fn default() -> Self {
        Self {
            input_topic: "/rsu/discovered".into(),
            objects_topic: "/rsu/objects".into(),
            tracked_detections_topic: "/rsu/tracked_detections".into(),
            markers_topic: "/rsu/markers".into(),
            online_refinement: true,
            tracker: TrackerParams::default(),
            refine: RefineParams::default(),
        }
    }
}

/// Params of `rsu_recorder`: its own tracker, then offline refinement of whole tracklets.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecorderNodeParams {
    /// Input topic of the discovered objects (rsu_msgs/DiscoveredObjectArray), absolute.
    pub input_topic: String,
    /// The tracker (same values as the tracker node's, so tracklets agree).
    pub tracker: TrackerParams,
    /// Refinement; the recorder reads the shared and the offline keys (see [`RefineParams`]).
    pub refine: RefineParams,
    /// Directory the labels go to (`labels.json`, as `rsu label` writes it); created. A
    /// `labels.json` already there is resumed: its frames are kept and not labeled again.
    pub output_dir: String,
    /// Topic of the input's end (rsu_msgs/StreamEnd, latched; the discovery node publishes it),
    /// absolute.
    pub input_end_topic: String,
    /// Stop the node once the input has ended and the labels are written (a replay), instead of
    /// waiting for the next stream.
    pub exit_on_end: bool,
    /// Rewrite `labels.json` (atomically, the frames no open tracklet can still change) after
    /// this many input frames, in [1, 100000].
    pub flush_every_frames: u32,
    /// After the input's end, and after each frame that still comes in, how long to wait for frames
    /// it counted that have not arrived yet, milliseconds, in [0, 60000].
    pub end_wait_ms: f64,
    /// Output formats written beside `labels.json` at the input's end (and at a stop), through the
    /// writers `rsu label --format` uses: `nuscenes` (labels.json only), `nuscenes-tracking`
    /// (`output_dir/nuscenes-tracking/results.json`), `openlabel`
    /// (`output_dir/openlabel/<output_dir name>.json`). The point-cloud layouts (`openpcdet`,
    /// `kitti`) need the clouds, which `/rsu/discovered` does not carry: record the LiDAR topics
    /// and run `rsu label --format` on that bag.
    pub formats: Vec<String>,
}

/// The formats the recorder writes (see [`RecorderNodeParams::formats`]).
pub const RECORDER_FORMATS: [&str; 3] = ["nuscenes", "nuscenes-tracking", "openlabel"];

impl Default for RecorderNodeParams {
    fn default() -> Self {
        Self {
            input_topic: "/rsu/discovered".into(),
            tracker: TrackerParams::default(),
            refine: RefineParams::default(),
            output_dir: "rsu_labels".into(),
            input_end_topic: "/rsu/discovered/end".into(),
            exit_on_end: false,
            flush_every_frames: 50,
            end_wait_ms: 3000.0,
            formats: vec!["nuscenes".into()],
        }
    }
}

/// Params that passed their node's [`Validate`]: the only form the nodes and `rsu label` run with.
#[derive(Debug, Clone, PartialEq)]
pub struct Valid<P>(P);

impl<P> Valid<P> {
    /// The checked params.
    pub fn get(&self) -> &P {
        &self.0
    }

    /// The checked params, owned.
    pub fn into_inner(self) -> P {
        self.0
    }
}

impl<P> std::ops::Deref for Valid<P> {
    type Target = P;
    fn deref(&self) -> &P {
        &self.0
    }
}

fn check_topics<'a>(
    topics: impl IntoIterator<Item = (&'a str, &'a str)>,
) -> Result<(), ParamError> {
    for (key, topic) in topics {
        check_absolute_topic(key, topic)?;
    }
    Ok(())
}

/// A duration in milliseconds in [0, 60000].
fn check_ms(key: &str, value: f64) -> Result<(), ParamError> {
    if value.is_finite() && (0.0..=60_000.0).contains(&value) {
        Ok(())
    } else {
        Err(ParamError::invalid(
            key,
            format!("{value} is out of range: must be in [0, 60000] milliseconds"),
        ))
    }
}

fn stage(
    result: Result<(), rsu_perception::params::ParamError>,
    key: &str,
) -> Result<(), ParamError> {
    result.map_err(|e| ParamError::from(e.under(key)))
}

impl Validate for DiscoveryNodeParams {
    type Valid = Valid<Self>;
    fn validate(self) -> Result<Valid<Self>, ParamError> {
        if self.sensor_topics.is_empty() {
            return Err(ParamError::invalid(
                "sensor_topics",
                "at least one sensor topic is needed",
            ));
        }
        for t in &self.sensor_topics {
            check_absolute_topic("sensor_topics", t)?;
        }
        check_topics([
            ("discovered_topic", self.discovered_topic.as_str()),
            ("detections_topic", self.detections_topic.as_str()),
            ("tf_static_topic", self.tf_static_topic.as_str()),
            ("sensors_end_topic", self.sensors_end_topic.as_str()),
            ("end_topic", self.end_topic.as_str()),
        ])?;
        check_range("queue_depth_frames", self.queue_depth_frames, 1, 1000)?;
        check_ms("max_frame_age_ms", self.max_frame_age_ms)?;
        check_range("ground_warmup_frames", self.ground_warmup_frames, 0, 1000)?;
        check_ms("end_wait_ms", self.end_wait_ms)?;
        if !(self.max_sync_gap_ms.is_finite()
            && (0.0..=MAX_SYNC_GAP_MS).contains(&self.max_sync_gap_ms))
        {
            return Err(ParamError::invalid(
                "max_sync_gap_ms",
                format!(
                    "{} is out of range: must be in [0, {MAX_SYNC_GAP_MS}]",
                    self.max_sync_gap_ms
                ),
            ));
        }
        self.detector.validate(self.source)?;
        stage(self.discovery.validate(), "discovery")?;
        Ok(Valid(self))
    }
}

impl Validate for TrackerNodeParams {
    type Valid = Valid<Self>;
    fn validate(self) -> Result<Valid<Self>, ParamError> {
        check_topics([
            ("input_topic", self.input_topic.as_str()),
            ("objects_topic", self.objects_topic.as_str()),
            (
                "tracked_detections_topic",
                self.tracked_detections_topic.as_str(),
            ),
            ("markers_topic", self.markers_topic.as_str()),
        ])?;
        stage(self.tracker.validate(), "tracker")?;
        stage(self.refine.validate(), "refine")?;
        Ok(Valid(self))
    }
}

impl Validate for RecorderNodeParams {
    type Valid = Valid<Self>;
    fn validate(self) -> Result<Valid<Self>, ParamError> {
        check_topics([
            ("input_topic", self.input_topic.as_str()),
            ("input_end_topic", self.input_end_topic.as_str()),
        ])?;
        if self.output_dir.is_empty() {
            return Err(ParamError::invalid(
                "output_dir",
                "an output directory is needed",
            ));
        }
        check_range("flush_every_frames", self.flush_every_frames, 1, 100_000)?;
        check_ms("end_wait_ms", self.end_wait_ms)?;
        for f in &self.formats {
            if !RECORDER_FORMATS.contains(&f.as_str()) {
                let why = if matches!(f.as_str(), "openpcdet" | "kitti") {
                    format!(
                        "{f} needs the point clouds, which /rsu/discovered does not carry: record the \
                         LiDAR topics and run `rsu label --format {f}` on that bag"
                    )
                } else {
                    format!(
                        "unknown format {f:?} (the recorder writes {})",
                        RECORDER_FORMATS.join(", ")
                    )
                };
                return Err(ParamError::invalid("formats", why));
            }
        }
        stage(self.tracker.validate(), "tracker")?;
        stage(self.refine.validate(), "refine")?;
        Ok(Valid(self))
    }
}

/// The three nodes' params as `rsu label` reads them from its `--params-file`s.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelParams {
    /// The discovery node's.
    pub discovery: Valid<DiscoveryNodeParams>,
    /// The tracker node's (methods `online` and `tracked`).
    pub tracker: Valid<TrackerNodeParams>,
    /// The recorder node's (method `refined`).
    pub recorder: Valid<RecorderNodeParams>,
}

/// The top-level keys of a params struct (from its serialized default).
fn top_keys<P: Serialize + Default>() -> Vec<Value> {
    match serde_norway::to_value(P::default()) {
        Ok(Value::Mapping(m)) => m.into_iter().map(|(k, _)| k).collect(),
        _ => Vec::new(),
    }
}

impl LabelParams {
    /// Reads params files in order, as rcl merges several `--params-file`s: for each node, every
    /// section that applies to it (`/**`, then `/<node>`), later files overriding earlier ones key
    /// by key. A key goes to every node whose params know it (the `tracker` and `refine` keys of
    /// one file reach both the tracker and the recorder); a key that no node knows is an error
    /// naming it, as is a value out of range. No files: every node's defaults.
    pub fn load(files: &[PathBuf]) -> Result<Self, ParamError> {
        let mut merged = [Mapping::new(), Mapping::new(), Mapping::new()];
        let nodes = [DISCOVERY_NODE, TRACKER_NODE, RECORDER_NODE];
        let known = [
            top_keys::<DiscoveryNodeParams>(),
            top_keys::<TrackerNodeParams>(),
            top_keys::<RecorderNodeParams>(),
        ];
        for path in files {
            let text = std::fs::read_to_string(path).map_err(|source| ParamError::Read {
                path: path.clone(),
                source,
            })?;
            let sections = nodes
                .iter()
                .map(|n| file::node_section(&text, path, n))
                .collect::<Result<Vec<_>, _>>()?;
            for (i, section) in sections.iter().enumerate() {
                for key in section.keys() {
                    if !known.iter().any(|k| k.contains(key)) {
                        return Err(ParamError::Key {
                            key: key.as_str().unwrap_or("?").to_owned(),
                            node: nodes[i].to_owned(),
                            message: format!(
                                "unknown parameter in {} (no rsu_discovery, rsu_tracker or \
                                 rsu_recorder parameter has this name)",
                                path.display()
                            ),
                        });
                    }
                }
            }
            for (i, section) in sections.into_iter().enumerate() {
                let own: Mapping = section
                    .into_iter()
                    .filter(|(k, _)| known[i].contains(k))
                    .collect();
                file::merge_into(&mut merged[i], own);
            }
        }
        let [d, t, r] = merged;
        Ok(Self {
            discovery: load_node::<DiscoveryNodeParams>(d, DISCOVERY_NODE)?,
            tracker: load_node::<TrackerNodeParams>(t, TRACKER_NODE)?,
            recorder: load_node::<RecorderNodeParams>(r, RECORDER_NODE)?,
        })
    }
}

fn load_node<P>(mapping: Mapping, node: &str) -> Result<P::Valid, ParamError>
where
    P: DeserializeOwned + Validate,
{
    file::params_from_mapping::<P>(mapping, node)?.validate()
}

/// Loads and validates one node's params from one file (what a node does at start).
pub fn load_node_file<P>(path: &Path, node: &str) -> Result<P::Valid, ParamError>
where
    P: DeserializeOwned + Validate,
{
    file::load_params::<P>(path, node)?.validate()
}

#[cfg(test)]
mod tests;
