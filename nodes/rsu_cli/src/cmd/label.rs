//! `rsu label --bag PATH --out DIR [--method M] [--fixed-frame F] [--topics T1,T2] [--format LIST]`:
//! runs object discovery straight from a rosbag2 bag (no DDS) and writes `DIR/labels.json`
//! (nuScenes detection-results format, one key per synchronized frame).
//!
//! ```text
//! bag ─► /tf_static (pre-pass) ─► site_from_sensor per topic (or --site overrides)
//!     ─► PointCloud2 per sensor topic: CDR ─► decode (malformed: counted, skipped) ─► site frame
//!     ─► ApproxSync by header stamp (gap --max-sync-gap-ms) ─► ground warm-up pass (first N frames)
//!     ─► main pass: Discoverer per frame ─► [tracker ─► online refinement] ─► labels.json,
//!        optional bird's-eye PNGs
//!     ─► `refined`: offline refinement of every tracklet at the end ─► labels.json
//! ```
//!
//! Streams: for the discovery, tracked and online methods memory does not grow with the bag (the
//! sync queue is bounded in message time; only the labels are kept). `refined` keeps every frame's
//! discovered objects (boxes and points) until the offline refinement at the end. A damaged bag labels every frame before the damage, then reports the error.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context as _, bail};
use rsu_bag::{BagMessage, BagReader, ReadFilter};
use rsu_msgs::RosMsg;
use rsu_msgs::pointcloud2::{DecodeOptions, Decoder};
use rsu_msgs::sensor_msgs::PointCloud2;
use rsu_msgs::tf2_msgs::TFMessage;
use rsu_perception::cluster::DbscanParams;
use rsu_perception::discovery::modest::{PpParams, Traversals};
use rsu_perception::discovery::{
    Clusterer, DiscoveredObject, Discoverer, DiscoveryParams, SensorCloud, SyncFrame,
};
use rsu_perception::flow::FlowParams;
use rsu_perception::labels::{DetectionBox, DetectionFile, VEHICLE};
use rsu_perception::refine::geom::quantile;
use rsu_perception::refine::{
    LabelStages, Labeler, RefineParams, RefinedTrack, discovery_box, track_box,
};
use rsu_perception::render::{BevBox, BevScene, BevView, PointColouring, render_bev};
use rsu_perception::sim::SiteDescription;
use rsu_perception::sync::{ApproxSync, Group};
use rsu_perception::track::TrackerParams;
use rsu_perception::transform::{TfTree, isometry_from_ros, transform_points};
use serde_json::json;

use crate::cdr::from_cdr;

/// The static TF topic.
const TF_STATIC_TOPIC: &str = "/tf_static";

/// Discovery methods: the paper's method and the baselines of its "object discovery" table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Method {
    /// Multi-scale discovery on the current frame, tracked, then refined offline over whole
    /// tracklets (one size per object, re-solved poses, heading from motion, velocity): the full
    /// pipeline, today's best labels (see `rsu demo`).
    Refined,
    /// Multi-scale discovery, tracked, refined online (causal, growing aggregate per track).
    Online,
    /// Multi-scale discovery and the tracker's filtered boxes (track ids, Kalman velocity).
    Tracked,
    /// Multi-scale clustering on the current frame (discovery alone; without scene flow,
    /// aggregating earlier frames smears moving vehicles).
    Multiscale,
    /// Multi-scale clustering on a 3-frame window aggregated as it is (the paper's window, unaligned).
    #[value(name = "multiscale-3f")]
    Multiscale3f,
    /// Multi-scale clustering on a 3-frame window, earlier frames aligned by scene flow (ICP-Flow)
    /// and every moving point deskewed to its frame's stamp with the flow's velocity.
    #[value(name = "multiscale-3f-flow")]
    Multiscale3fFlow,
    /// Single-scale DBSCAN on 1 frame (baseline).
    #[value(name = "dbscan-1f")]
    Dbscan1f,
    /// Single-scale DBSCAN on 2 aggregated frames (baseline).
    #[value(name = "dbscan-2f")]
    Dbscan2f,
    /// Single-scale DBSCAN on 3 aggregated frames (baseline).
    #[value(name = "dbscan-3f")]
    Dbscan3f,
    /// MODEST adapted to an RSU (baseline): 1-frame DBSCAN clusters kept when ephemeral by the
    /// persistence prior against 2 snapshots of the bag taken as traversals.
    #[value(name = "modest-2t")]
    Modest2t,
    /// MODEST with 3 snapshots as traversals (baseline).
    #[value(name = "modest-3t")]
    Modest3t,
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

    /// Snapshots of the bag the MODEST baselines take as traversals.
    pub fn traversals(self) -> Option<usize> {
        match self {
            Method::Modest2t => Some(2),
            Method::Modest3t => Some(3),
            _ => None,
        }
    }

    /// The discovery parameters of the method; `flow` aligns the earlier frames of a multi-frame
    /// window by scene flow (always on for the `-flow` methods, meaningless for 1 frame).
    pub fn params(self, roi_range_m: f32, flow: bool) -> DiscoveryParams {
        let flow = flow || self == Method::Multiscale3fFlow;
        let (clusterer, window_frames) = match self {
            Method::Refined | Method::Online | Method::Tracked | Method::Multiscale => {
                (Clusterer::MultiScale, 1)
            }
            Method::Multiscale3f | Method::Multiscale3fFlow => (Clusterer::MultiScale, 3),
            Method::Dbscan1f | Method::Modest2t | Method::Modest3t => (Clusterer::SingleScale, 1),
            Method::Dbscan2f => (Clusterer::SingleScale, 2),
            Method::Dbscan3f => (Clusterer::SingleScale, 3),
        };
        DiscoveryParams {
            clusterer,
            window_frames,
            roi_range_m,
            single_scale: DbscanParams {
                eps_m: 0.7,
                min_points: 5,
            },
            flow: flow.then(FlowParams::default),
            ..DiscoveryParams::default()
        }
    }
}

/// Arguments of `rsu label`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// A rosbag2 bag: a directory with metadata.yaml, or a single .mcap or .db3 file.
    #[arg(long)]
    pub bag: PathBuf,
    /// Output directory (created); labels go to DIR/labels.json.
    #[arg(long)]
    pub out: PathBuf,
    /// Discovery method (the default is the best full pipeline the project has).
    #[arg(long, value_enum, default_value_t = Method::Refined)]
    pub method: Method,
    /// Align the earlier frames of a multi-frame window onto the current one by scene flow
    /// (ICP-Flow) before aggregating them, and deskew every point with the flow's velocity and its
    /// capture time.
    #[arg(long)]
    pub flow: bool,
    /// The fixed (site) frame; default: the site config's, else the root of the /tf_static tree.
    #[arg(long)]
    pub fixed_frame: Option<String>,
    /// Sensor topics, comma separated; default: every sensor_msgs/msg/PointCloud2 topic in the bag.
    #[arg(long, value_delimiter = ',')]
    pub topics: Vec<String>,
    /// Output formats, comma separated (today: nuscenes).
    #[arg(long, value_delimiter = ',', default_value = "nuscenes")]
    pub format: Vec<String>,
    /// A site description (as `rsu simulate` writes site.yaml) whose sensor poses override /tf_static.
    #[arg(long)]
    pub site: Option<PathBuf>,
    /// Largest stamp difference between sensors of one synchronized frame, milliseconds.
    #[arg(long, default_value_t = 50.0)]
    pub max_sync_gap_ms: f64,
    /// Region of interest: BEV distance from the site origin, metres.
    #[arg(long, default_value_t = 60.0)]
    pub roi_range_m: f32,
    /// Frames read first to learn the site's ground model (0: learn while labeling).
    #[arg(long, default_value_t = 30)]
    pub ground_warmup_frames: usize,
    /// Write bird's-eye PNGs of labeled frames into this directory. With `--method refined` a
    /// frame's labels are known only once every track through it has ended, so its rendered
    /// frames are held (points and all) and drawn after the last frame.
    #[arg(long)]
    pub render: Option<PathBuf>,
    /// With --render: every N-th frame.
    #[arg(long, default_value_t = 10)]
    pub render_every: usize,
    /// With --render: ground truth to draw beside the labels.
    #[arg(long)]
    pub gt: Option<PathBuf>,
    /// No progress bar (progress is still logged).
    #[arg(long)]
    pub quiet: bool,
}

/// What a run did.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// The labels file.
    pub labels_path: PathBuf,
    /// Frames labeled.
    pub frames: u64,
    /// Boxes written.
    pub boxes: u64,
    /// Per-frame discovery time, milliseconds: median, p95, max.
    pub discovery_ms: [f64; 3],
    /// Wall time of the run, seconds.
    pub wall_s: f64,
    /// Messages skipped as malformed (CDR or PointCloud2), per topic.
    pub malformed: BTreeMap<String, u64>,
    /// Frames labeled without a sensor, per topic.
    pub missing: BTreeMap<String, u64>,
    /// The bag error that ended reading early, if any.
    pub bag_error: Option<String>,
}

/// A sensor of the run: its topic and, once known, its pose.
#[derive(Debug, Clone)]
struct Sensor {
    topic: String,
    site_from_sensor: Option<nalgebra::Isometry3<f64>>,
}

/// Everything needed to turn bag messages into synchronized site-frame frames.
struct FrameSource {
    sensors: Vec<Sensor>,
    tf: TfTree,
    fixed_frame: String,
    decoders: Vec<Decoder>,
    malformed: Vec<u64>,
}

impl FrameSource {
    /// Decodes one sensor message into site-frame points; `Ok(None)` for a malformed message
    /// (counted), `Err` for what must stop the run (a sensor that cannot be placed).
    fn decode(&mut self, idx: usize, msg: &BagMessage) -> anyhow::Result<Option<(i64, SiteCloud)>> {
        let cloud_msg: PointCloud2 = match from_cdr(&msg.data) {
            Ok(m) => m,
            Err(e) => {
                self.malformed[idx] += 1;
                tracing::warn!(topic = %msg.topic, log_time_ns = msg.log_time_ns, "skipping message that is not a PointCloud2: {e:#}");
                return Ok(None);
            }
        };
        let stamp_ns = cloud_msg.header.stamp.to_nanos();
        let (cloud, _stats) = match self.decoders[idx].decode(&cloud_msg) {
            Ok(c) => c,
            Err(e) => {
                self.malformed[idx] += 1;
                tracing::warn!(topic = %msg.topic, stamp_ns, "skipping malformed cloud: {e}");
                return Ok(None);
            }
        };
        let sensor = &mut self.sensors[idx];
        let site_from_sensor = match sensor.site_from_sensor {
            Some(t) => t,
            None => {
                let frame = &cloud_msg.header.frame_id;
                let t = self.tf.lookup(&self.fixed_frame, frame).with_context(|| {
                    format!(
                        "sensor topic {} (frame `{frame}`) cannot be placed in the site frame `{}`: \
                         no /tf_static chain and no --site entry for it",
                        sensor.topic, self.fixed_frame
                    )
                })?;
                sensor.site_from_sensor = Some(t);
                t
            }
        };
        let mut xyz = cloud.xyz;
        transform_points(&site_from_sensor, &mut xyz);
        Ok(Some((
            stamp_ns,
            SiteCloud {
                xyz,
                time_offset_ns: cloud.time_offset_ns,
            },
        )))
    }
}

/// One sensor's decoded cloud in the site frame, with the per-point offsets within its sweep
/// (empty when the cloud has no time field).
struct SiteCloud {
    xyz: Vec<[f32; 3]>,
    time_offset_ns: Vec<u32>,
}

fn to_frame(g: Group<SiteCloud>, sensors: &[Sensor]) -> SyncFrame {
    SyncFrame {
        stamp_ns: g.stamp_ns,
        clouds: g
            .members
            .into_iter()
            .map(|(i, stamp_ns, c)| {
                let lag_ns = stamp_ns - g.stamp_ns;
                SensorCloud {
                    sensor: i as u8,
                    time_s: c
                        .time_offset_ns
                        .iter()
                        .map(|&t| ((lag_ns + i64::from(t)) as f64 * 1e-9) as f32)
                        .collect(),
                    xyz_site: c.xyz,
                    origin_site: sensors[i].site_from_sensor.map(|t| {
                        let o = t.translation.vector;
                        [o.x as f32, o.y as f32, o.z as f32]
                    }),
                }
            })
            .collect(),
    }
}

/// Streams the bag's synchronized frames into `each` (at most `max_frames`); returns the bag error
/// that ended reading early, if any (the frames before it were delivered).
fn for_each_frame(
    reader: &BagReader,
    src: &mut FrameSource,
    max_gap_ns: i64,
    max_frames: Option<usize>,
    sync_stats: &mut Vec<u64>,
    mut each: impl FnMut(SyncFrame) -> anyhow::Result<()>,
) -> anyhow::Result<Option<String>> {
    let topics: Vec<String> = src.sensors.iter().map(|s| s.topic.clone()).collect();
    let mut sync: ApproxSync<SiteCloud> =
        ApproxSync::new(topics.clone(), max_gap_ns, 2 * max_gap_ns.max(50_000_000));
    let filter = ReadFilter {
        topics: Some(topics.iter().cloned().collect()),
        ..ReadFilter::all()
    };
    let mut done = 0_usize;
    let mut bag_error = None;
    'outer: for m in reader.messages(&filter) {
        let msg = match m {
            Ok(m) => m,
            Err(e) => {
                bag_error = Some(format!("{e}"));
                break;
            }
        };
        let Some(idx) = sync.index_of(&msg.topic) else {
            continue;
        };
        let Some((stamp, xyz)) = src.decode(idx, &msg)? else {
            continue;
        };
        for g in sync.push(idx, stamp, xyz) {
            each(to_frame(g, &src.sensors))?;
            done += 1;
            if max_frames.is_some_and(|n| done >= n) {
                break 'outer;
            }
        }
    }
    if max_frames.is_none_or(|n| done < n) {
        for g in sync.finish() {
            if max_frames.is_some_and(|n| done >= n) {
                break;
            }
            each(to_frame(g, &src.sensors))?;
            done += 1;
        }
    }
    *sync_stats = sync.stats().missing.clone();
    Ok(bag_error)
}

/// Reads /tf_static into a tree (later transforms of the same edge replace earlier ones).
fn read_tf_static(reader: &BagReader) -> anyhow::Result<TfTree> {
    let mut tree = TfTree::new();
    if reader.topic(TF_STATIC_TOPIC).is_none() {
        return Ok(tree);
    }
    let filter = ReadFilter {
        topics: Some([TF_STATIC_TOPIC.to_string()].into()),
        ..ReadFilter::all()
    };
    for m in reader.messages(&filter) {
        let m = match m {
            Ok(m) => m,
            Err(e) => {
                tracing::warn!("bag damaged while reading /tf_static: {e}");
                break;
            }
        };
        let tf: TFMessage = match from_cdr(&m.data) {
            Ok(t) => t,
            Err(e) => {
                tracing::warn!("skipping malformed /tf_static message: {e:#}");
                continue;
            }
        };
        for t in tf.transforms {
            let tr = &t.transform.translation;
            let q = &t.transform.rotation;
            let Some(iso) = isometry_from_ros([tr.x, tr.y, tr.z], [q.x, q.y, q.z, q.w]) else {
                tracing::warn!(parent = %t.header.frame_id, child = %t.child_frame_id, "skipping non-finite /tf_static transform");
                continue;
            };
            tree.insert(&t.header.frame_id, &t.child_frame_id, iso)
                .with_context(|| format!("/tf_static in {}", reader.path().display()))?;
        }
    }
    Ok(tree)
}

/// The labels of one frame's objects.
pub fn boxes_of(stamp_ns: i64, objects: &[DiscoveredObject]) -> Vec<DetectionBox> {
    objects
        .iter()
        .map(|o| DetectionBox {
            num_pts: Some(o.num_points),
            ..discovery_box(stamp_ns, o)
        })
        .collect()
}

/// The stages after discovery for the tracking methods, and what each labels per frame.
struct Stages {
    labeler: Labeler,
    method: Method,
    /// The refinement's stationary speed, which the tracked labels' attributes use too.
    stationary_speed_mps: f64,
}

impl Stages {
    fn new(method: Method) -> anyhow::Result<Option<Self>> {
        let stages = match method {
            Method::Refined => LabelStages {
                online: false,
                offline: true,
            },
            Method::Online => LabelStages {
                online: true,
                offline: false,
            },
            Method::Tracked => LabelStages::default(),
            _ => return Ok(None),
        };
        let refine = RefineParams::default();
        let stationary_speed_mps = refine.stationary_speed_mps;
        let labeler = Labeler::new(TrackerParams::default(), refine, stages)
            .context("tracking and refinement parameters")?;
        Ok(Some(Self {
            labeler,
            method,
            stationary_speed_mps,
        }))
    }

    /// The frame's labels after tracking (and online refinement). Offline refinement labels the
    /// earlier frames of each track that ended here: those boxes go straight into `labels`.
    fn frame(
        &mut self,
        stamp_ns: i64,
        objects: Vec<DiscoveredObject>,
        labels: &mut DetectionFile,
    ) -> anyhow::Result<Vec<DetectionBox>> {
        let out = self
            .labeler
            .push(stamp_ns, objects)
            .with_context(|| format!("tracking frame {stamp_ns}"))?;
        add_refined(labels, &out.offline);
        Ok(match self.method {
            Method::Online => out.online.iter().map(|b| b.detection_box()).collect(),
            Method::Tracked => out
                .tracked
                .iter()
                .map(|o| track_box(stamp_ns, o, self.stationary_speed_mps))
                .collect(),
            _ => Vec::new(),
        })
    }

    /// Offline refinement of the tracks still open at the end (`refined` only).
    fn finish(self, labels: &mut DetectionFile) -> anyhow::Result<()> {
        let (_, refined) = self.labeler.finish().context("offline refinement")?;
        add_refined(labels, &refined);
        Ok(())
    }
}

/// Adds refined tracks' boxes to the labels of their frames.
fn add_refined(labels: &mut DetectionFile, tracks: &[RefinedTrack]) {
    for t in tracks {
        for b in &t.boxes {
            labels
                .results
                .entry(DetectionFile::token(b.stamp_ns))
                .or_default()
                .push(b.detection_box());
        }
    }
}

/// The BEV box of a detection box.
pub fn bev_box(b: &DetectionBox) -> BevBox {
    BevBox {
        x_m: b.translation[0],
        y_m: b.translation[1],
        length_m: b.size[1],
        width_m: b.size[0],
        yaw: b.yaw(),
    }
}

/// All points of a frame (site frame) with the sensor index of each, for drawing.
pub fn frame_points(frame: &SyncFrame) -> (Vec<[f32; 3]>, Vec<u8>) {
    let mut pts = Vec::new();
    let mut idx = Vec::new();
    for c in &frame.clouds {
        pts.extend_from_slice(&c.xyz_site);
        idx.extend(std::iter::repeat_n(c.sensor, c.xyz_site.len()));
    }
    (pts, idx)
}

/// Renders one frame: points by sensor, labels, optional GT.
pub fn render_frame(
    path: &Path,
    frame: &SyncFrame,
    pred: &[DetectionBox],
    gt: &[DetectionBox],
    title: &str,
) -> anyhow::Result<()> {
    let (pts, idx) = frame_points(frame);
    let gt_boxes: Vec<BevBox> = gt
        .iter()
        .filter(|b| b.detection_name == VEHICLE)
        .map(bev_box)
        .collect();
    let pred_boxes: Vec<BevBox> = pred.iter().map(bev_box).collect();
    let scene = BevScene {
        points: &pts,
        point_index: &idx,
        gt: &gt_boxes,
        pred: &pred_boxes,
        range_m: Some(50.0),
        title: title.to_string(),
    };
    let canvas = render_bev(&scene, &BevView::default(), PointColouring::Index);
    canvas
        .write_png(path)
        .with_context(|| format!("writing {}", path.display()))
}

/// A bag opened for reading frames: the reader, the sorted sensor topics and their frame source.
pub(crate) struct OpenedBag {
    /// The reader.
    pub reader: BagReader,
    /// Sensor topics, sorted.
    pub topics: Vec<String>,
    /// The fixed (site) frame.
    pub fixed_frame: String,
    src: FrameSource,
}

/// Opens a bag and resolves its sensors (DESIGN.md's `rsu label` rules for topics, extrinsics and
/// the fixed frame); errors name what is missing.
pub(crate) fn open_bag(
    bag: &Path,
    topics_arg: &[String],
    site_path: &Option<PathBuf>,
    fixed_frame_arg: &Option<String>,
) -> anyhow::Result<OpenedBag> {
    let reader = BagReader::open(bag).with_context(|| format!("opening bag {}", bag.display()))?;
    let cloud_topics: Vec<String> = reader
        .topics()
        .iter()
        .filter(|t| t.type_name == PointCloud2::ROS_NAME)
        .map(|t| t.name.clone())
        .collect();
    let mut topics: Vec<String> = if topics_arg.is_empty() {
        if cloud_topics.is_empty() {
            let all: Vec<String> = reader
                .topics()
                .iter()
                .map(|t| format!("{} ({})", t.name, t.type_name))
                .collect();
            bail!(
                "bag {} has no {} topic to label (topics: {})",
                bag.display(),
                PointCloud2::ROS_NAME,
                if all.is_empty() {
                    "none".to_string()
                } else {
                    all.join(", ")
                }
            );
        }
        cloud_topics.clone()
    } else {
        for t in topics_arg {
            if !cloud_topics.contains(t) {
                bail!(
                    "--topics {t}: not a {} topic of bag {} (its cloud topics: {})",
                    PointCloud2::ROS_NAME,
                    bag.display(),
                    cloud_topics.join(", ")
                );
            }
        }
        topics_arg.to_vec()
    };
    topics.sort();
    topics.dedup();

    let site = match site_path {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("reading site config {}", p.display()))?;
            Some(
                serde_yaml::from_str::<SiteDescription>(&text)
                    .with_context(|| format!("parsing site config {}", p.display()))?,
            )
        }
        None => None,
    };
    let tf = read_tf_static(&reader)?;
    let mut sensors: Vec<Sensor> = topics
        .iter()
        .map(|t| Sensor {
            topic: t.clone(),
            site_from_sensor: None,
        })
        .collect();
    if let Some(site) = &site {
        for s in &mut sensors {
            if let Some(ss) = site.sensors.iter().find(|ss| ss.topic == s.topic) {
                s.site_from_sensor = Some(ss.site_from_sensor());
            }
        }
    }
    let unplaced: Vec<&str> = sensors
        .iter()
        .filter(|s| s.site_from_sensor.is_none())
        .map(|s| s.topic.as_str())
        .collect();
    if tf.is_empty() && !unplaced.is_empty() {
        bail!(
            "bag {} has no /tf_static and no --site config places sensor topic(s) {}: \
             cannot put their clouds in the site frame",
            bag.display(),
            unplaced.join(", ")
        );
    }
    let fixed_frame = match (fixed_frame_arg, &site) {
        (Some(f), _) => f.clone(),
        (None, Some(s)) => s.site_frame.clone(),
        (None, None) => tf
            .root()
            .context("choosing the fixed frame from /tf_static (use --fixed-frame)")?,
    };
    let n = sensors.len();
    let src = FrameSource {
        sensors,
        tf,
        fixed_frame: fixed_frame.clone(),
        decoders: (0..n)
            .map(|_| {
                Decoder::new(DecodeOptions {
                    intensity: false,
                    ring: false,
                    time: true,
                })
            })
            .collect(),
        malformed: vec![0; n],
    };
    Ok(OpenedBag {
        reader,
        topics,
        fixed_frame,
        src,
    })
}

impl OpenedBag {
    /// Streams synchronized frames (see [`for_each_frame`]); returns the bag error that ended
    /// reading early, if any.
    pub(crate) fn frames(
        &mut self,
        max_gap_ns: i64,
        max_frames: Option<usize>,
        each: impl FnMut(SyncFrame) -> anyhow::Result<()>,
    ) -> anyhow::Result<Option<String>> {
        let mut missing = Vec::new();
        for_each_frame(
            &self.reader,
            &mut self.src,
            max_gap_ns,
            max_frames,
            &mut missing,
            each,
        )
    }
}

/// Runs `rsu label`.
pub fn run(args: Args) -> anyhow::Result<Summary> {
    let start = Instant::now();
    for f in &args.format {
        if f != "nuscenes" {
            bail!("--format {f}: unknown output format (supported today: nuscenes)");
        }
    }
    anyhow::ensure!(
        args.max_sync_gap_ms.is_finite() && args.max_sync_gap_ms >= 0.0,
        "--max-sync-gap-ms must be a non-negative number, got {}",
        args.max_sync_gap_ms
    );
    let OpenedBag {
        reader,
        topics,
        fixed_frame,
        mut src,
    } = open_bag(&args.bag, &args.topics, &args.site, &args.fixed_frame)?;
    let n = topics.len();
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    if let Some(r) = &args.render {
        std::fs::create_dir_all(r).with_context(|| format!("creating {}", r.display()))?;
    }
    let gt = match (&args.render, &args.gt) {
        (Some(_), Some(p)) => {
            Some(DetectionFile::read(p).with_context(|| format!("reading --gt {}", p.display()))?)
        }
        _ => None,
    };
    let max_gap_ns = (args.max_sync_gap_ms * 1e6).round() as i64;
    let params = args.method.params(args.roi_range_m, args.flow);
    let mut discoverer = Discoverer::new(params, n as u32).context("discovery parameters")?;
    let mut missing = vec![0_u64; n];

    // Pass 1: learn the site's ground model.
    if args.ground_warmup_frames > 0 {
        let t = Instant::now();
        let mut k = 0;
        for_each_frame(
            &reader,
            &mut src,
            max_gap_ns,
            Some(args.ground_warmup_frames),
            &mut missing,
            |f| {
                discoverer.learn_ground(&f);
                k += 1;
                Ok(())
            },
        )?;
        tracing::info!(
            frames = k,
            seconds = format!("{:.2}", t.elapsed().as_secs_f64()),
            "ground model warmed up"
        );
    }

    let expected = reader.topic(&topics[0]).map_or(0, |t| t.message_count);
    // MODEST baselines: snapshots spread over the bag are the traversals of the persistence prior.
    if let Some(t) = args.method.traversals() {
        let picks: Vec<u64> = (0..t as u64)
            .map(|k| ((2 * k + 1) * expected) / (2 * t as u64))
            .collect();
        let r2 = args.roi_range_m * args.roi_range_m;
        let mut snapshots = Vec::with_capacity(t);
        let mut k = 0_u64;
        for_each_frame(&reader, &mut src, max_gap_ns, None, &mut missing, |f| {
            if picks.contains(&k) {
                snapshots.push(
                    f.clouds
                        .iter()
                        .flat_map(|c| c.xyz_site.iter().copied())
                        .filter(|p| p[0] * p[0] + p[1] * p[1] <= r2)
                        .collect::<Vec<[f32; 3]>>(),
                );
            }
            k += 1;
            Ok(())
        })?;
        let pp = PpParams::default();
        let traversals = Traversals::new(snapshots, &pp).with_context(|| {
            format!(
                "{}: building the persistence prior from {t} snapshots of {k} frames",
                args.method.name()
            )
        })?;
        tracing::info!(snapshots = ?picks, "MODEST traversals indexed");
        discoverer.set_traversals(traversals, pp);
    }

    // Pass 2: label every frame.
    let bar = if args.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(expected)
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} frames, {per_sec}, ETA {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    bar.set_prefix(format!("rsu label ({})", args.method.name()));
    let mut labels = DetectionFile::default();
    let mut stages = Stages::new(args.method)?;
    let mut times_ms = Vec::new();
    let mut frames = 0_u64;
    let mut boxes = 0_u64;
    let log_every = (expected / 10).max(20);
    let pass_start = Instant::now();
    // Frames to render once every label is known (offline refinement labels a frame when the
    // tracks through it end, after the frame has gone by): path, frame, title.
    let defer_render = matches!(args.method, Method::Refined);
    let mut deferred: Vec<(PathBuf, SyncFrame, String)> = Vec::new();
    let bag_error = for_each_frame(&reader, &mut src, max_gap_ns, None, &mut missing, |f| {
        let t = Instant::now();
        let (objects, stats) = discoverer.process(&f);
        let b = match &mut stages {
            Some(st) => st.frame(f.stamp_ns, objects, &mut labels)?,
            None => boxes_of(f.stamp_ns, &objects),
        };
        times_ms.push(t.elapsed().as_secs_f64() * 1e3);
        boxes += b.len() as u64;
        if let Some(dir) = &args.render
            && frames.is_multiple_of(args.render_every.max(1) as u64)
        {
            let token = DetectionFile::token(f.stamp_ns);
            let gt_boxes = gt
                .as_ref()
                .and_then(|g| g.results.get(&token))
                .map_or(&[][..], |v| v.as_slice());
            let title = format!(
                "{} {} {}",
                args.method.name(),
                token,
                if stats.learned_ground {
                    ""
                } else {
                    "(ground: per-frame)"
                }
            );
            let path = dir.join(format!("{token}.png"));
            if defer_render {
                deferred.push((path, f.clone(), title));
            } else {
                render_frame(&path, &f, &b, gt_boxes, &title)?;
            }
        }
        // Offline refinement may already have labeled this frame (a track that ended here).
        labels
            .results
            .entry(DetectionFile::token(f.stamp_ns))
            .or_default()
            .extend(b);
        frames += 1;
        bar.inc(1);
        if frames.is_multiple_of(log_every) {
            let rate = frames as f64 / pass_start.elapsed().as_secs_f64().max(1e-9);
            let eta = expected.saturating_sub(frames) as f64 / rate.max(1e-9);
            tracing::info!(
                frames,
                of = expected,
                rate = format!("{rate:.1}/s"),
                eta_s = format!("{eta:.0}"),
                "labeling"
            );
        }
        Ok(())
    })?;
    bar.finish_and_clear();
    if let Some(st) = stages {
        let t = Instant::now();
        st.finish(&mut labels)?;
        tracing::info!(
            seconds = format!("{:.2}", t.elapsed().as_secs_f64()),
            "tracking and refinement finished"
        );
    }
    for boxes in labels.results.values_mut() {
        boxes.sort_by(|a, b| {
            b.detection_score
                .total_cmp(&a.detection_score)
                .then(a.translation[0].total_cmp(&b.translation[0]))
                .then(a.translation[1].total_cmp(&b.translation[1]))
        });
    }
    for (path, frame, title) in &deferred {
        let token = DetectionFile::token(frame.stamp_ns);
        let pred = labels.results.get(&token).map_or(&[][..], |v| v.as_slice());
        let gt_boxes = gt
            .as_ref()
            .and_then(|g| g.results.get(&token))
            .map_or(&[][..], |v| v.as_slice());
        render_frame(path, frame, pred, gt_boxes, title)?;
    }
    if let Some(e) = &bag_error {
        tracing::warn!(
            "bag {} is damaged: {e}; labeled the {frames} frames before the damage",
            args.bag.display()
        );
    }

    labels
        .meta
        .insert("method".into(), json!(args.method.name()));
    labels
        .meta
        .insert("bag".into(), json!(args.bag.display().to_string()));
    labels.meta.insert("fixed_frame".into(), json!(fixed_frame));
    labels.meta.insert("sensors".into(), json!(topics));
    labels.meta.insert("use_lidar".into(), json!(true));
    labels.meta.insert("use_camera".into(), json!(false));
    if let Some(e) = &bag_error {
        labels.meta.insert("bag_error".into(), json!(e));
    }
    let labels_path = args.out.join("labels.json");
    labels
        .write(&labels_path)
        .with_context(|| format!("writing {}", labels_path.display()))?;
    std::fs::write(
        args.out.join("ground_model.json"),
        discoverer
            .ground()
            .to_json()
            .context("serialising the ground model")?,
    )
    .with_context(|| format!("writing {}", args.out.join("ground_model.json").display()))?;

    let mut sorted = times_ms.clone();
    sorted.sort_by(f64::total_cmp);
    let summary = Summary {
        labels_path,
        frames,
        boxes,
        discovery_ms: [
            quantile(&mut sorted, 0.5).unwrap_or(0.0),
            quantile(&mut sorted, 0.95).unwrap_or(0.0),
            sorted.last().copied().unwrap_or(0.0),
        ],
        wall_s: start.elapsed().as_secs_f64(),
        malformed: topics
            .iter()
            .cloned()
            .zip(src.malformed.iter().copied())
            .filter(|(_, c)| *c > 0)
            .collect(),
        missing: topics
            .iter()
            .cloned()
            .zip(missing.iter().copied())
            .filter(|(_, c)| *c > 0)
            .collect(),
        bag_error,
    };
    tracing::info!(
        frames = summary.frames,
        boxes = summary.boxes,
        discovery_ms_median = format!("{:.1}", summary.discovery_ms[0]),
        discovery_ms_p95 = format!("{:.1}", summary.discovery_ms[1]),
        discovery_ms_max = format!("{:.1}", summary.discovery_ms[2]),
        wall_s = format!("{:.1}", summary.wall_s),
        "wrote {}",
        summary.labels_path.display()
    );
    for (t, c) in &summary.malformed {
        tracing::warn!(topic = %t, skipped = c, "malformed messages skipped");
    }
    for (t, c) in &summary.missing {
        tracing::warn!(topic = %t, frames = c, "frames labeled without this sensor");
    }
    Ok(summary)
}
