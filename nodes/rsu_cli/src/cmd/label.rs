//! `rsu label --bag PATH --out DIR [--method M] [--fixed-frame F] [--topics T1,T2] [--format LIST]`:
//! runs the pipeline cores straight on a rosbag2 bag (no DDS) and writes `DIR/labels.json`
//! (nuScenes detection-results format, one key per synchronized frame).
//!
//! ```text
//! bag ─► BagSource (topics, /tf_static or --site, decode; malformed: counted, skipped)
//!     ─► [ground warm-up pass: first N frames]  [MODEST: snapshot pass]
//!     ─► DiscoveryCore ─► DiscoveredObjectArray ─┬─► labels (discovery methods)
//!                                                ├─► TrackerCore ─► TrackedObjectArray ─► labels
//!                                                └─► RecorderCore ─► refined labels as tracklets end
//!     ─► labels.json, ground_model.json, optional bird's-eye PNGs
//! ```
//!
//! Every frame passes between the cores as the message the nodes exchange, so this run and a
//! replay through the nodes make the same calls in the same order.
//!
//! Streams: memory does not grow with the bag for the discovery, tracked and online methods (the
//! sync queue is bounded in message time; only the labels are kept); `refined` keeps the
//! discovered objects a live track reaches back to. A damaged bag labels every frame before the
//! damage, then reports the error.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context as _, bail};
use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
use rsu_detector::FrameDetector;
use rsu_perception::discovery::modest::{PpParams, Traversals};
use rsu_perception::discovery::{PriorParams, SiteMemory, SyncFrame};
use rsu_perception::export::frames::{self, Layout};
use rsu_perception::ground::GroundModel;
use rsu_perception::labels::{DetectionBox, DetectionFile, VEHICLE};
use rsu_perception::render::{BevBox, BevScene, BevView, PointColouring, render_bev};
use rsu_perception::stats::quantile_nearest_rank;
use rsu_pipeline::convert::{boxes_of_discovered, boxes_of_tracked, from_discovered_msg};
use rsu_pipeline::params::{LabelParams, Source};
use rsu_pipeline::{
    BagSource, BagSourceOptions, DiscoveredFrame, DiscoveryCore, Flow, LabelSet, RecorderCore,
    Stage, TrackerCore, for_each_frame,
};
use serde_json::json;

pub use rsu_pipeline::Method;

/// The `--method` parser: every method's name, with its help line.
fn method_parser() -> impl TypedValueParser<Value = Method> {
    PossibleValuesParser::new(Method::ALL.map(|m| PossibleValue::new(m.name()).help(m.help())))
        .try_map(|name| Method::from_name(&name).ok_or_else(|| format!("unknown method {name}")))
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
    /// Discovery method (the default is the best full pipeline the project has). The method's
    /// preset wins over the params files for what distinguishes it: `discovery.clusterer`,
    /// `discovery.window_frames`, scene flow on for the `-flow` methods, which cores run after
    /// discovery (the tracker file's `online_refinement` is not read); the files set the rest.
    #[arg(long, value_parser = method_parser(), default_value = "refined")]
    pub method: Method,
    /// A ROS 2 params file of the nodes (config/rsu_discovery.params.yaml,
    /// config/rsu_tracker.params.yaml, config/rsu_recorder.params.yaml, or one of your own in the
    /// same shape); repeatable, merged in order as rcl does (later files win key by key). The
    /// discovery keys drive discovery, the recorder's `tracker` and `refine` keys the `refined`
    /// method, the tracker's the `online` and `tracked` methods. The topic keys are not read (the
    /// bag's topics, or --topics, are the sensors). A misspelled key or an out-of-range value
    /// stops the run with an error naming the key. Without files: the files' defaults, the same
    /// values as config/. `source: detector` (with `detector.checkpoint`) labels a trained
    /// detector's boxes, each with its points, through the same tracking and refinement.
    #[arg(long = "params-file", value_name = "FILE")]
    pub params_file: Vec<PathBuf>,
    /// Align the earlier frames of a multi-frame window onto the current one by scene flow
    /// (ICP-Flow) before aggregating them, and deskew every point with the flow's velocity and its
    /// capture time.
    #[arg(long)]
    pub flow: bool,
    /// The fixed (site) frame; default: the params file's `fixed_frame` if set, else the site
    /// config's, else the root of the /tf_static tree.
    #[arg(long)]
    pub fixed_frame: Option<String>,
    /// Sensor topics, comma separated; default: every sensor_msgs/msg/PointCloud2 topic in the bag.
    #[arg(long, value_delimiter = ',')]
    pub topics: Vec<String>,
    /// Output formats, comma separated: `nuscenes` (DIR/labels.json, always written),
    /// `nuscenes-tracking` (DIR/nuscenes-tracking/results.json: tracked boxes with tracking_id)
    /// `openpcdet` (DIR/openpcdet/: OpenPCDet's custom dataset, points and labels per frame) and
    /// `kitti` (DIR/kitti/: KITTI object layout, velodyne/ label_2/ calib/, camera-free) and
    /// `openlabel` (DIR/openlabel/<sequence>.json: ASAM OpenLABEL 1.0, one object per track).
    #[arg(long, value_delimiter = ',', default_value = "nuscenes")]
    pub format: Vec<String>,
    /// Seed of the dataset exports' train/val split (whole sequences, never single frames).
    #[arg(long, default_value_t = 20240917)]
    pub split_seed: u64,
    /// Fraction of the sequences (bags) in a dataset export's val split.
    #[arg(long, default_value_t = 0.2)]
    pub val_fraction: f64,
    /// A site description (as `rsu simulate` writes site.yaml) whose sensor poses override /tf_static.
    #[arg(long)]
    pub site: Option<PathBuf>,
    /// Largest stamp difference between sensors of one synchronized frame, milliseconds; wins over
    /// the params files' `max_sync_gap_ms` [default: 50, the files' default].
    #[arg(long)]
    pub max_sync_gap_ms: Option<f64>,
    /// Region of interest: BEV distance from the site origin, metres; wins over the params files'
    /// `discovery.roi_range_m` [default: 60, the files' default].
    #[arg(long)]
    pub roi_range_m: Option<f32>,
    /// Frames read first to learn the site's ground model (0: learn while labeling); wins over
    /// the params files' `ground_warmup_frames` [default: 30, the files' default]. Ignored with
    /// --ground-model.
    #[arg(long)]
    pub ground_warmup_frames: Option<usize>,
    /// Start from a ground model saved by an earlier run (its DIR/ground_model.json, e.g. of
    /// another recording of the same site) instead of a warm-up pass; it keeps learning from
    /// this bag, and the updated model is written to DIR/ground_model.json.
    #[arg(long)]
    pub ground_model: Option<PathBuf>,
    /// Start from a site memory saved by earlier runs of the same site (their
    /// DIR/site_memory.json): objects it holds for permanent structure (static with the same box
    /// in 3 of every 4 recordings, `discovery.site_memory` of the params files) are dropped. This run is
    /// added to it and the result written to DIR/site_memory.json (without this flag: a memory of
    /// this run alone).
    #[arg(long)]
    pub site_memory: Option<PathBuf>,
    /// Write bird's-eye PNGs of labeled frames into this directory. With `--method refined` a
    /// frame's labels are known only once every track through it has ended, so its rendered
    /// frames are held (points and all) and drawn after the last frame.
    #[arg(long)]
    pub render: Option<PathBuf>,
    /// With --render: every N-th frame, >= 1.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..))]
    pub render_every: u64,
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
    /// Damage the reader skipped past (one line each: what, where, messages lost), if any.
    pub bag_damage: Vec<String>,
    /// True when some of that damage lost messages (the labels miss those frames).
    pub damage_lost_messages: bool,
    /// Frames dropped because a stage after discovery refused them, by reason (the run goes on).
    pub dropped_frames: BTreeMap<String, u64>,
    /// Sensor messages the sync dropped: arrived after a later frame was decided (`late`),
    /// recorded twice (`duplicate`), or stamped more than 10 s ahead of (1 s behind) the other
    /// sensors (a clock fault).
    pub sync_dropped: BTreeMap<&'static str, u64>,
    /// Frames whose clustering call failed (labeled with no objects), by error kind.
    pub clustering_errors: BTreeMap<&'static str, u64>,
    /// Objects the loaded site memory dropped as permanent structure.
    pub site_structure: u64,
}

impl Summary {
    /// True when the labels cover the whole bag: it was read to its end and no damage the
    /// reader skipped lost a message.
    pub fn complete(&self) -> bool {
        self.bag_error.is_none() && !self.damage_lost_messages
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

/// The largest `--max-sync-gap-ms`: one minute (sensors of one frame further apart than that
/// are not one frame).
const MAX_SYNC_GAP_MS: f64 = rsu_pipeline::params::MAX_SYNC_GAP_MS;

/// The cores after discovery, as the method asks.
enum After {
    Discovery,
    Tracker(TrackerCore),
    Recorder(RecorderCore),
}

impl After {
    fn new(method: Method, params: &LabelParams) -> anyhow::Result<Self> {
        Ok(match method.stage() {
            Stage::Discovery => After::Discovery,
            Stage::Tracker { online } => {
                let (t, r) = (params.tracker.tracker, params.tracker.refine);
                After::Tracker(
                    TrackerCore::new(t, r, online).context("tracking and refinement parameters")?,
                )
            }
            Stage::Recorder => {
                let (t, r) = (params.recorder.tracker, params.recorder.refine);
                After::Recorder(
                    RecorderCore::new(t, r).context("tracking and refinement parameters")?,
                )
            }
        })
    }

    /// The frame's own labels; the recorder's refined labels of earlier frames go straight into
    /// `labels`.
    fn frame(
        &mut self,
        frame: &DiscoveredFrame,
        labels: &mut LabelSet,
    ) -> anyhow::Result<Vec<DetectionBox>> {
        Ok(match self {
            After::Discovery => boxes_of_discovered(
                &from_discovered_msg(&frame.msg).context("reading back a discovered frame")?,
            ),
            After::Tracker(core) => boxes_of_tracked(&core.push(&frame.msg)?),
            After::Recorder(core) => {
                labels.add(core.push(&frame.msg)?);
                Vec::new()
            }
        })
    }

    /// Ends the input (the recorder refines the tracklets still open).
    fn finish(self, labels: &mut LabelSet) -> anyhow::Result<()> {
        if let After::Recorder(core) = self {
            labels.add(core.finish().context("offline refinement")?);
        }
        Ok(())
    }
}

/// Learns the ground model from the bag's first `frames` synchronized frames (a pass of its own,
/// before labeling from the start).
pub(crate) fn warm_up_ground(
    src: &mut BagSource,
    core: &mut DiscoveryCore,
    frames: usize,
) -> anyhow::Result<usize> {
    let mut assembler = core.new_assembler();
    let mut k = 0;
    for_each_frame(src, &mut assembler, Some(frames), |f| {
        core.learn_ground(&f);
        k += 1;
        Ok(())
    })?;
    Ok(k)
}

/// MODEST baselines: `t` snapshots spread over the bag become the traversals of the persistence
/// prior (a pass over the whole bag; offline only).
fn build_traversals(
    src: &mut BagSource,
    core: &mut DiscoveryCore,
    method: Method,
    t: usize,
    roi_range_m: f32,
) -> anyhow::Result<()> {
    let expected = src.expected_frames();
    let picks: Vec<u64> = (0..t as u64)
        .map(|k| ((2 * k + 1) * expected) / (2 * t as u64))
        .collect();
    let r2 = roi_range_m * roi_range_m;
    let mut snapshots = Vec::with_capacity(t);
    let mut k = 0_u64;
    let mut assembler = core.new_assembler();
    for_each_frame(src, &mut assembler, None, |f| {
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
            method.name()
        )
    })?;
    tracing::info!(snapshots = ?picks, "MODEST traversals indexed");
    core.set_traversals(traversals, pp);
    Ok(())
}

/// The class of a frame-level error, for the summary's counts: its root cause with every number
/// (stamps, counts) written as `N`.
fn drop_reason(e: &anyhow::Error) -> String {
    let text = e.root_cause().to_string();
    let mut out = String::with_capacity(text.len());
    let mut in_number = false;
    for c in text.chars() {
        if c.is_ascii_digit() {
            if !in_number {
                out.push('N');
            }
            in_number = true;
        } else {
            in_number = false;
            out.push(c);
        }
    }
    out
}

/// Checks, before any work, that the outputs can be written: `dir` is (or can be made) a
/// writable directory and no output path in it is a directory.
fn check_writable(dir: &Path, outputs: &[&str]) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    for name in outputs {
        let p = dir.join(name);
        if p.is_dir() {
            bail!("cannot write {}: it is a directory", p.display());
        }
    }
    let probe = dir.join(format!(".rsu-write-test-{}", std::process::id()));
    std::fs::write(&probe, b"")
        .with_context(|| format!("output directory {} is not writable", dir.display()))?;
    std::fs::remove_file(&probe)
        .with_context(|| format!("removing the write test file {}", probe.display()))?;
    Ok(())
}

/// Writes `text` to `path` atomically (a temporary file beside it, then a rename).
pub(crate) fn write_atomic(path: &Path, text: &str) -> anyhow::Result<()> {
    rsu_perception::export::write_atomic(path, text.as_bytes())
        .with_context(|| format!("writing {}", path.display()))
}

/// The progress bar of the labeling pass.
fn progress_bar(quiet: bool, expected: u64, method: Method) -> indicatif::ProgressBar {
    let bar = if quiet {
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
    bar.set_prefix(format!("rsu label ({})", method.name()));
    bar
}

/// The labeling pass's state: what each discovered frame updates.
struct Pass<'a> {
    args: &'a Args,
    gt: Option<DetectionFile>,
    after: After,
    labels: LabelSet,
    times_ms: Vec<f64>,
    frames: u64,
    expected: u64,
    log_every: u64,
    started: Instant,
    bar: indicatif::ProgressBar,
    /// Frames to render once every label is known (offline refinement labels a frame when the
    /// tracks through it end, after the frame has gone by): path, frame, title.
    deferred: Vec<(PathBuf, SyncFrame, String)>,
    /// Frames a stage after discovery refused, by reason.
    dropped: BTreeMap<String, u64>,
    /// Discovered objects whose box was completed from a partial view.
    completed: u64,
}

/// Warnings logged per reason a frame is dropped; the rest are counted in the summary only.
const DROP_WARNINGS: u64 = 5;

impl Pass<'_> {
    /// Labels one discovered frame; `t` is when its discovery started.
    fn frame(&mut self, f: DiscoveredFrame, t: Instant) -> anyhow::Result<()> {
        let stamp_ns = f.frame.stamp_ns;
        self.completed += u64::from(f.stats.completed);
        let b = match self.after.frame(&f, &mut self.labels) {
            Ok(b) => b,
            Err(e) => {
                // A frame-level error (e.g. a stamp the tracker has already seen) costs that
                // frame, never the run.
                let reason = drop_reason(&e);
                let count = self.dropped.entry(reason).or_default();
                *count += 1;
                if *count <= DROP_WARNINGS {
                    tracing::warn!(stamp_ns, "dropping frame: {e:#}");
                }
                return Ok(());
            }
        };
        self.times_ms.push(t.elapsed().as_secs_f64() * 1e3);
        if let Some(dir) = &self.args.render
            && self.frames.is_multiple_of(self.args.render_every)
        {
            let token = DetectionFile::token(stamp_ns);
            let title = format!(
                "{} {} {}",
                self.args.method.name(),
                token,
                if f.stats.learned_ground {
                    ""
                } else {
                    "(ground: per-frame)"
                }
            );
            let path = dir.join(format!("{token}.png"));
            if matches!(self.after, After::Recorder(_)) {
                self.deferred.push((path, f.frame, title));
            } else {
                let gt_boxes = self
                    .gt
                    .as_ref()
                    .and_then(|g| g.results.get(&token))
                    .map_or(&[][..], |v| v.as_slice());
                render_frame(&path, &f.frame, &b, gt_boxes, &title)?;
            }
        }
        // The recorder may already have labeled this frame (a track that ended here).
        self.labels.frame(stamp_ns, b);
        self.frames += 1;
        self.bar.inc(1);
        if self.frames.is_multiple_of(self.log_every) {
            let rate = self.frames as f64 / self.started.elapsed().as_secs_f64().max(1e-9);
            let eta = self.expected.saturating_sub(self.frames) as f64 / rate.max(1e-9);
            tracing::info!(
                frames = self.frames,
                of = self.expected,
                rate = format!("{rate:.1}/s"),
                eta_s = format!("{eta:.0}"),
                "labeling"
            );
        }
        Ok(())
    }

    /// Renders the frames held for the refined labels.
    fn render_deferred(&self) -> anyhow::Result<()> {
        for (path, frame, title) in &self.deferred {
            let token = DetectionFile::token(frame.stamp_ns);
            let gt_boxes = self
                .gt
                .as_ref()
                .and_then(|g| g.results.get(&token))
                .map_or(&[][..], |v| v.as_slice());
            render_frame(
                path,
                frame,
                self.labels.get(frame.stamp_ns),
                gt_boxes,
                title,
            )?;
        }
        Ok(())
    }
}

/// What the run uses after the params files, the command line and the method preset are merged.
struct Resolved {
    discovery: rsu_perception::discovery::DiscoveryParams,
    max_sync_gap_ms: f64,
    fixed_frame: Option<String>,
}

/// The detector of `source: detector` (none for `source: discovery`) with how its boxes gather
/// their points.
fn detector_source(
    p: &LabelParams,
    method: Method,
) -> anyhow::Result<Option<(FrameDetector, PriorParams)>> {
    let d = &p.discovery;
    if d.source == Source::Discovery {
        return Ok(None);
    }
    if method.traversals().is_some() {
        bail!(
            "--method {} clusters with MODEST's traversals; source: detector takes the detector's \
             boxes instead (use refined, online or tracked)",
            method.name()
        );
    }
    let detector = FrameDetector::load(
        Path::new(&d.detector.checkpoint),
        d.detector.score_threshold as f32,
    )
    .with_context(|| format!("detector.checkpoint {}", d.detector.checkpoint))?;
    tracing::info!(
        checkpoint = d.detector.checkpoint,
        score_threshold = d.detector.score_threshold,
        "source: detector"
    );
    Ok(Some((detector, d.detector.prior())))
}

/// One frame's objects from the params' source.
fn objects(
    core: &mut DiscoveryCore,
    detector: &mut Option<(FrameDetector, PriorParams)>,
    frame: SyncFrame,
) -> DiscoveredFrame {
    match detector {
        Some((d, prior)) => core.detect(frame, d, prior),
        None => core.discover(frame),
    }
}

/// Merges, in rising precedence: the params files (their defaults where they say nothing), the
/// command-line values given (`--max-sync-gap-ms`, `--roi-range-m`, `--fixed-frame`), then the
/// method preset (clusterer, window length, scene flow for the `-flow` methods or `--flow`).
/// A file value the preset overrides is logged. Without files and flags this is exactly
/// `Method::params(60, --flow)` with a 50 ms gap, as before params files existed.
fn resolve(args: &Args, p: &LabelParams) -> anyhow::Result<Resolved> {
    let mut base = p.discovery.discovery.clone();
    if let Some(roi) = args.roi_range_m {
        base.roi_range_m = roi;
    }
    let (clusterer, window_frames) = args.method.preset();
    if !args.params_file.is_empty()
        && (base.clusterer != clusterer || base.window_frames != window_frames)
    {
        tracing::info!(
            method = args.method.name(),
            "--method sets discovery.clusterer = {clusterer:?} and discovery.window_frames = \
             {window_frames} over the params files' {:?} and {}",
            base.clusterer,
            base.window_frames
        );
    }
    let discovery = args.method.apply(base, args.flow);
    discovery
        .validate()
        .map_err(|e| anyhow::anyhow!("{}", e.under("discovery")))?;
    let file_frame = &p.discovery.fixed_frame;
    Ok(Resolved {
        discovery,
        max_sync_gap_ms: args.max_sync_gap_ms.unwrap_or(p.discovery.max_sync_gap_ms),
        fixed_frame: args
            .fixed_frame
            .clone()
            .or_else(|| (!file_frame.is_empty()).then(|| file_frame.clone())),
    })
}

/// Runs `rsu label`.
pub fn run(args: Args) -> anyhow::Result<Summary> {
    let start = Instant::now();
    for f in &args.format {
        if !FORMATS.contains(&f.as_str()) {
            bail!(
                "--format {f}: unknown output format (supported today: {})",
                FORMATS.join(", ")
            );
        }
    }
    anyhow::ensure!(
        (0.0..=1.0).contains(&args.val_fraction),
        "--val-fraction must be in 0..=1, got {}",
        args.val_fraction
    );
    if let Some(gap) = args.max_sync_gap_ms {
        anyhow::ensure!(
            gap.is_finite() && (0.0..=MAX_SYNC_GAP_MS).contains(&gap),
            "--max-sync-gap-ms must be in 0..={MAX_SYNC_GAP_MS}, got {gap}"
        );
    }
    if let Some(roi) = args.roi_range_m {
        anyhow::ensure!(
            roi.is_finite() && roi > 0.0,
            "--roi-range-m must be a positive number of metres, got {roi}"
        );
    }
    let node_params = LabelParams::load(&args.params_file).context("--params-file")?;
    let resolved = resolve(&args, &node_params)?;
    let mut src = BagSource::open(
        &args.bag,
        &BagSourceOptions {
            topics: args.topics.clone(),
            site: args.site.clone(),
            fixed_frame: resolved.fixed_frame.clone(),
        },
    )?;
    let topics = src.placer.topics().to_vec();
    let fixed_frame = src.placer.fixed_frame().to_owned();
    check_writable(
        &args.out,
        &["labels.json", "ground_model.json", "site_memory.json"],
    )?;
    let mut export = Vec::new();
    for layout in [Layout::OpenPcdet, Layout::Kitti] {
        if args.format.iter().any(|f| f == layout.name()) {
            let root = args.out.join(layout.name());
            let sequence = frames::sequence_name(&args.bag);
            let exp = frames::FrameExport::create(
                layout,
                &root,
                &sequence,
                &args.bag.display().to_string(),
            )
            .with_context(|| format!("--format {}", layout.name()))?;
            export.push(FrameExport { exp, next: 0 });
        }
    }
    if !export.is_empty() {
        src.placer.keep_intensity();
    }
    if let Some(r) = &args.render {
        check_writable(r, &[])?;
    }
    let gt = match (&args.render, &args.gt) {
        (Some(_), Some(p)) => {
            Some(DetectionFile::read(p).with_context(|| format!("reading --gt {}", p.display()))?)
        }
        _ => None,
    };
    let max_gap_ns = (resolved.max_sync_gap_ms * 1e6).round() as i64;
    let params = resolved.discovery;
    let memory_params = params.site_memory;
    let roi_range_m = params.roi_range_m;
    let loaded_ground = match &args.ground_model {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("reading --ground-model {}", p.display()))?;
            Some(
                GroundModel::from_json(&text)
                    .with_context(|| format!("parsing --ground-model {}", p.display()))?,
            )
        }
        None => None,
    };
    let warmup_frames = if loaded_ground.is_some() {
        0
    } else {
        args.ground_warmup_frames
            .unwrap_or(node_params.discovery.ground_warmup_frames as usize)
    };
    let mut core = match loaded_ground {
        Some(g) => {
            DiscoveryCore::with_ground(params, g, topics.clone(), max_gap_ns, fixed_frame.clone())
        }
        None => DiscoveryCore::new(params, topics.clone(), max_gap_ns, fixed_frame.clone()),
    }
    .context("discovery parameters")?;
    if let Some(p) = &args.site_memory {
        let text = std::fs::read_to_string(p)
            .with_context(|| format!("reading --site-memory {}", p.display()))?;
        let m = SiteMemory::from_json(&text)
            .with_context(|| format!("parsing --site-memory {}", p.display()))?;
        tracing::info!(
            recordings = m.recordings,
            landmarks = m.landmarks.len(),
            structures = m.structures(&memory_params).len(),
            "site memory loaded"
        );
        core.set_site_memory(m);
    }
    let mut detector = detector_source(&node_params, args.method)?;

    // Passes before labeling: the site's ground model, MODEST's traversals.
    src.placer.warn = false;
    if warmup_frames > 0 {
        let t = Instant::now();
        let k = warm_up_ground(&mut src, &mut core, warmup_frames)?;
        tracing::info!(
            frames = k,
            seconds = format!("{:.2}", t.elapsed().as_secs_f64()),
            "ground model warmed up"
        );
    }
    if let Some(t) = args.method.traversals() {
        build_traversals(&mut src, &mut core, args.method, t, roi_range_m)?;
    }
    src.placer.warn = true;
    src.placer.reset_counts();

    // The labeling pass.
    let expected = src.expected_frames();
    let mut pass = Pass {
        args: &args,
        gt,
        after: After::new(args.method, &node_params)?,
        labels: LabelSet::new(),
        times_ms: Vec::new(),
        frames: 0,
        expected,
        log_every: (expected / 10).max(20),
        started: Instant::now(),
        bar: progress_bar(args.quiet, expected, args.method),
        deferred: Vec::new(),
        dropped: BTreeMap::new(),
        completed: 0,
    };
    let bag_error = src.for_each_input(|input| {
        for frame in core.assemble(input)? {
            push_exports(&mut export, &frame)?;
            let t = Instant::now();
            pass.frame(objects(&mut core, &mut detector, frame), t)?;
        }
        Ok(Flow::Continue)
    })?;
    for frame in core.finish_sync() {
        push_exports(&mut export, &frame)?;
        let t = Instant::now();
        pass.frame(objects(&mut core, &mut detector, frame), t)?;
    }
    pass.bar.finish_and_clear();
    let t = Instant::now();
    let after = std::mem::replace(&mut pass.after, After::Discovery);
    after.finish(&mut pass.labels)?;
    tracing::info!(
        seconds = format!("{:.2}", t.elapsed().as_secs_f64()),
        "tracking and refinement finished"
    );
    pass.labels.sort();
    pass.render_deferred()?;
    let frames = pass.frames;
    let completed = pass.completed;
    let damage = src.reader.damage();
    let bag_damage: Vec<String> = damage.items.iter().map(ToString::to_string).collect();
    if let Some(e) = &bag_error {
        tracing::warn!(
            "bag {} is damaged: {e}; labeled the {frames} frames before the damage",
            args.bag.display()
        );
    }

    let mut labels = pass.labels;
    let meta = labels.meta_mut();
    meta.insert("method".into(), json!(args.method.name()));
    // Discovered objects (before tracking) whose box was grown from a partial view.
    meta.insert("partial_views_completed".into(), json!(completed));
    if let Some((d, _)) = &detector {
        meta.insert("source".into(), json!(Source::Detector.name()));
        meta.insert(
            "checkpoint".into(),
            json!(node_params.discovery.detector.checkpoint),
        );
        meta.insert("detections_kept".into(), json!(d.boxes_found()));
    }
    if let Some(p) = &args.site_memory {
        meta.insert(
            "site_memory".into(),
            json!({
                "file": p.display().to_string(),
                "structure_dropped": core.site_structure_dropped(),
            }),
        );
    }
    meta.insert("bag".into(), json!(args.bag.display().to_string()));
    meta.insert("fixed_frame".into(), json!(fixed_frame));
    meta.insert("sensors".into(), json!(topics));
    meta.insert("use_lidar".into(), json!(true));
    meta.insert("use_camera".into(), json!(false));
    if let Some(e) = &bag_error {
        meta.insert("bag_error".into(), json!(e));
    }
    if !bag_damage.is_empty() {
        meta.insert("bag_damage".into(), json!(bag_damage));
    }
    let labels_path = args.out.join("labels.json");
    labels
        .write(&labels_path)
        .with_context(|| format!("writing {}", labels_path.display()))?;
    if args.format.iter().any(|f| f == "nuscenes-tracking") {
        let dir = args.out.join("nuscenes-tracking");
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let path = dir.join("results.json");
        let s = rsu_perception::export::nuscenes_tracking::write(labels.file(), &path)
            .with_context(|| format!("writing {}", path.display()))?;
        if s.skipped > 0 {
            tracing::warn!(
                skipped = s.skipped,
                method = args.method.name(),
                "nuscenes-tracking: boxes without a track id (or of a class nuScenes does not \
                 track) left out"
            );
        }
        tracing::info!(frames = s.frames, boxes = s.boxes, path = %path.display(), "nuScenes tracking results written");
    }
    if args.format.iter().any(|f| f == "openlabel") {
        use rsu_perception::export::openlabel;
        let sensors: Vec<openlabel::SensorInfo> = src
            .placer
            .placed()
            .into_iter()
            .zip(&topics)
            .filter_map(|(p, topic)| {
                let (frame_id, site_from_sensor) = p?;
                Some(openlabel::SensorInfo {
                    frame_id,
                    topic: topic.clone(),
                    site_from_sensor,
                })
            })
            .collect();
        let sequence = frames::sequence_name(&args.bag);
        let bag = args.bag.display().to_string();
        let info = openlabel::SequenceInfo {
            sequence: &sequence,
            bag: &bag,
            site_frame: &fixed_frame,
            method: args.method.name(),
            sensors: &sensors,
        };
        let dir = args.out.join("openlabel");
        let path = openlabel::write(&dir, &info, labels.file())
            .with_context(|| format!("--format openlabel: writing into {}", dir.display()))?;
        tracing::info!(path = %path.display(), "OpenLABEL written");
    }
    if !export.is_empty() {
        let run = json!({
            "method": args.method.name(),
            "bag": args.bag.display().to_string(),
            "fixed_frame": fixed_frame,
            "sensors": topics,
            "params_files": args.params_file.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
            "discovery": serde_json::to_value(&*node_params.discovery).unwrap_or_default(),
            "tracker": serde_json::to_value(&*node_params.tracker).unwrap_or_default(),
            "recorder": serde_json::to_value(&*node_params.recorder).unwrap_or_default(),
        });
        for e in export {
            let name = e.exp.layout().name();
            let s = e
                .exp
                .finish(
                    labels.file(),
                    run.clone(),
                    args.split_seed,
                    args.val_fraction,
                )
                .with_context(|| format!("--format {name}"))?;
            tracing::info!(
                frames = s.frames,
                labeled_frames = s.labeled_frames,
                boxes = s.boxes,
                train = s.train,
                val = s.val,
                dir = %args.out.join(name).display(),
                "{name} dataset written"
            );
        }
    }
    write_atomic(
        &args.out.join("ground_model.json"),
        &core
            .ground()
            .to_json()
            .context("serialising the ground model")?,
    )?;

    let memory = core.updated_site_memory();
    write_atomic(
        &args.out.join("site_memory.json"),
        &memory.to_json().context("serialising the site memory")?,
    )?;
    tracing::info!(
        recordings = memory.recordings,
        landmarks = memory.landmarks.len(),
        structures_dropped = core.site_structure_dropped(),
        "site memory written"
    );

    let dropped_frames = std::mem::take(&mut pass.dropped);
    let mut sorted = pass.times_ms;
    sorted.sort_by(f64::total_cmp);
    let sync = core.sync_stats();
    let missing = &sync.missing;
    let summary = Summary {
        labels_path,
        frames,
        boxes: labels.boxes() as u64,
        discovery_ms: [
            quantile_nearest_rank(&mut sorted, 0.5).unwrap_or(0.0),
            quantile_nearest_rank(&mut sorted, 0.95).unwrap_or(0.0),
            sorted.last().copied().unwrap_or(0.0),
        ],
        wall_s: start.elapsed().as_secs_f64(),
        malformed: topics
            .iter()
            .cloned()
            .zip(src.placer.malformed().iter().copied())
            .filter(|(_, c)| *c > 0)
            .collect(),
        missing: topics
            .iter()
            .cloned()
            .zip(missing.iter().copied())
            .filter(|(_, c)| *c > 0)
            .collect(),
        bag_error,
        damage_lost_messages: damage.loses_messages(),
        bag_damage,
        dropped_frames,
        sync_dropped: [
            ("late", sync.late),
            ("duplicate", sync.duplicates),
            ("stamp out of step with the other sensors", sync.out_of_step),
        ]
        .into_iter()
        .filter(|(_, c)| *c > 0)
        .collect(),
        clustering_errors: core.clustering_errors().clone(),
        site_structure: core.site_structure_dropped(),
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
    for (t, c) in topics.iter().zip(src.placer.all_non_finite()) {
        if *c > 0 {
            tracing::warn!(topic = %t, clouds = c, "clouds whose points were all NaN or infinite");
        }
    }
    if summary.damage_lost_messages {
        tracing::warn!(
            damaged_regions = summary.bag_damage.len(),
            messages_lost = damage.known_messages_lost(),
            unknown_losses = damage.has_unknown_losses(),
            "bag {} is damaged: labeled what could be read (exit status 3)",
            args.bag.display()
        );
    }
    if sync.rebases > 0 {
        tracing::warn!(
            times = sync.rebases,
            "every sensor's stamps jumped together (a loop or a clock reset): the sync restarted"
        );
    }
    for (why, c) in &summary.sync_dropped {
        tracing::warn!(
            messages = c,
            "sensor messages dropped by the frame sync ({why})"
        );
    }
    for (why, c) in &summary.dropped_frames {
        tracing::warn!(frames = c, "frames dropped: {why}");
    }
    for (kind, c) in &summary.clustering_errors {
        tracing::warn!(
            frames = c,
            "clustering failed ({kind}): those frames have no objects"
        );
    }
    for (t, n) in topics
        .iter()
        .map(|t| (t, src.reader.topic(t).map_or(0, |i| i.message_count)))
    {
        if n == 0 {
            tracing::warn!(topic = %t, "sensor topic has no messages in the bag");
        }
    }
    if summary.frames == 0 {
        tracing::warn!(
            "no frame was labeled: {} holds no decodable cloud of {}",
            args.bag.display(),
            topics.join(", ")
        );
    }
    Ok(summary)
}

/// The output formats `--format` accepts.
const FORMATS: [&str; 5] = [
    "nuscenes",
    "nuscenes-tracking",
    "openpcdet",
    "kitti",
    "openlabel",
];

/// A dataset export fed frame by frame (points as they pass, labels at the end).
struct FrameExport {
    exp: frames::FrameExport,
    next: usize,
}

/// Writes one synchronized frame's points (every sensor, site frame, with intensity) into every
/// per-frame export.
fn push_exports(exports: &mut [FrameExport], frame: &SyncFrame) -> anyhow::Result<()> {
    if exports.is_empty() {
        return Ok(());
    }
    let n: usize = frame.clouds.iter().map(|c| c.xyz_site.len()).sum();
    let mut points = Vec::with_capacity(n);
    for c in &frame.clouds {
        for (k, p) in c.xyz_site.iter().enumerate() {
            let i = c.intensity.get(k).copied().unwrap_or(0.0);
            points.push([p[0], p[1], p[2], i]);
        }
    }
    for e in exports {
        e.exp
            .write_points(e.next, frame.stamp_ns, &points)
            .with_context(|| format!("--format {}", e.exp.layout().name()))?;
        e.next += 1;
    }
    Ok(())
}
