//! The edge: from what arrives (a rosbag2 record or a DDS sample of `sensor_msgs/PointCloud2`,
//! `/tf_static`, a site file) to what the discovery core takes ([`SensorInput`]: one sensor's
//! decoded cloud with its stamp and its pose in the site frame).
//!
//! ```text
//! PointCloud2 (CDR or struct) ─► decode (malformed: counted, dropped) ─┐
//! /tf_static or site file ─► site_from_sensor per topic ───────────────┴─► SensorInput
//! ```
//!
//! [`SensorPlacer`] does the per-message work for both sources; [`BagSource`] opens a bag,
//! resolves its sensors (DESIGN.md's `rsu label` rules for topics, extrinsics and the fixed
//! frame) and streams its sensor messages as [`SensorInput`]s.

use std::path::{Path, PathBuf};

use anyhow::{Context as _, bail};
use nalgebra::Isometry3;
use rsu_bag::{BagMessage, BagReader, ReadFilter};
use rsu_msgs::RosMsg;
use rsu_msgs::pointcloud2::{DecodeOptions, Decoder};
use rsu_msgs::sensor_msgs::PointCloud2;
use rsu_msgs::tf2_msgs::TFMessage;
use rsu_perception::sim::SiteDescription;
use rsu_perception::transform::{TfTree, isometry_from_ros};

use crate::cdr::from_cdr;

/// The static TF topic.
pub const TF_STATIC_TOPIC: &str = "/tf_static";

/// One sensor's decoded cloud, in the sensor's own frame.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DecodedCloud {
    /// Points in the sensor frame, metres.
    pub xyz: Vec<[f32; 3]>,
    /// Per-point offsets within the sweep from the cloud's stamp, nanoseconds (empty when the
    /// cloud has no time field).
    pub time_offset_ns: Vec<u32>,
    /// Return intensity per point (empty when the cloud has no intensity field).
    pub intensity: Vec<f32>,
}

/// What the discovery core takes: one sensor's cloud with its stamp and pose.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorInput {
    /// Index of the sensor in the sorted sensor topics.
    pub sensor: usize,
    /// The cloud's `header.stamp`, nanoseconds.
    pub stamp_ns: i64,
    /// The cloud's `header.frame_id`.
    pub frame_id: String,
    /// The sensor's pose: `p_site = site_from_sensor * p_sensor`.
    pub site_from_sensor: Isometry3<f64>,
    /// The points.
    pub cloud: DecodedCloud,
}

/// Turns sensor messages into [`SensorInput`]s: decodes them (a malformed message is counted
/// and dropped) and places each sensor in the site frame, from a site file's pose or, at its
/// first message, from the `/tf_static` tree.
#[derive(Debug)]
pub struct SensorPlacer {
    topics: Vec<String>,
    site_from_sensor: Vec<Option<Isometry3<f64>>>,
    /// Each sensor's frame id, from its first decoded message.
    frame_ids: Vec<Option<String>>,
    tf: TfTree,
    fixed_frame: String,
    decoders: Vec<Decoder>,
    malformed: Vec<u64>,
    non_finite: Vec<u64>,
    /// Log each dropped message (off for repeated passes over the same bag).
    pub warn: bool,
}

/// What the decoders keep: xyz and per-point times always (discovery needs them), intensity
/// only for dataset exports (discovery does not use it, and skipping it saves decode time).
fn decode_options(intensity: bool) -> DecodeOptions {
    DecodeOptions {
        intensity,
        ring: false,
        time: true,
    }
}

impl SensorPlacer {
    /// Keeps each point's intensity from now on ([`DecodedCloud::intensity`]; dataset exports).
    pub fn keep_intensity(&mut self) {
        for d in &mut self.decoders {
            *d = Decoder::new(decode_options(true));
        }
    }

    /// A placer for `topics` (sorted) in `fixed_frame`; `site_from_sensor[i]` is a known pose
    /// (e.g. from a site file) that overrides `tf`.
    pub fn new(
        topics: Vec<String>,
        site_from_sensor: Vec<Option<Isometry3<f64>>>,
        tf: TfTree,
        fixed_frame: String,
    ) -> Self {
        let n = topics.len();
        Self {
            topics,
            site_from_sensor,
            frame_ids: vec![None; n],
            tf,
            fixed_frame,
            decoders: (0..n)
                .map(|_| Decoder::new(decode_options(false)))
                .collect(),
            malformed: vec![0; n],
            non_finite: vec![0; n],
            warn: true,
        }
    }

    /// The sensor topics, sorted.
    pub fn topics(&self) -> &[String] {
        &self.topics
    }

    /// The fixed (site) frame.
    pub fn fixed_frame(&self) -> &str {
        &self.fixed_frame
    }

    /// Per sensor (by index): its frame id and pose in the site frame, once a message of it has
    /// been placed.
    pub fn placed(&self) -> Vec<Option<(String, Isometry3<f64>)>> {
        self.frame_ids
            .iter()
            .zip(&self.site_from_sensor)
            .map(|(f, t)| Some((f.clone()?, (*t)?)))
            .collect()
    }

    /// Messages dropped as malformed, per sensor index.
    pub fn malformed(&self) -> &[u64] {
        &self.malformed
    }

    /// Clouds whose points were all NaN or infinite (decoded as empty clouds), per sensor index.
    pub fn all_non_finite(&self) -> &[u64] {
        &self.non_finite
    }

    /// Zeroes the counts (before a pass whose counts are the ones reported).
    pub fn reset_counts(&mut self) {
        self.malformed.iter_mut().for_each(|c| *c = 0);
        self.non_finite.iter_mut().for_each(|c| *c = 0);
    }

    /// Adds transforms (a later `/tf_static` message) to the tree.
    pub fn add_tf(&mut self, tf: &TFMessage) -> anyhow::Result<()> {
        add_transforms(&mut self.tf, tf)
    }

    /// Decodes a CDR-encoded cloud of sensor `idx`; `Ok(None)` for a malformed message
    /// (counted), `Err` for what must stop the run (a sensor that cannot be placed).
    pub fn decode_cdr(
        &mut self,
        idx: usize,
        data: &[u8],
        log_time_ns: i64,
    ) -> anyhow::Result<Option<SensorInput>> {
        match from_cdr::<PointCloud2>(data) {
            Ok(m) => self.decode(idx, &m),
            Err(e) => {
                self.malformed[idx] += 1;
                if self.warn {
                    tracing::warn!(topic = %self.topics[idx], log_time_ns, "skipping message that is not a PointCloud2: {e:#}");
                }
                Ok(None)
            }
        }
    }

    /// Decodes a cloud of sensor `idx` (see [`Self::decode_cdr`]).
    pub fn decode(
        &mut self,
        idx: usize,
        cloud_msg: &PointCloud2,
    ) -> anyhow::Result<Option<SensorInput>> {
        let stamp_ns = cloud_msg.header.stamp.to_nanos();
        let (cloud, stats) = match self.decoders[idx].decode(cloud_msg) {
            Ok(c) => c,
            Err(e) => {
                self.malformed[idx] += 1;
                if self.warn {
                    tracing::warn!(topic = %self.topics[idx], stamp_ns, "skipping malformed cloud: {e}");
                }
                return Ok(None);
            }
        };
        if stats.total_points > 0 && stats.kept_points == 0 {
            // Kept (an empty cloud still marks the sensor present) but never silently.
            self.non_finite[idx] += 1;
            if self.warn && self.non_finite[idx] == 1 {
                tracing::warn!(topic = %self.topics[idx], stamp_ns, points = stats.total_points, "every point of the cloud is NaN or infinite");
            }
        }
        let frame = &cloud_msg.header.frame_id;
        if self.frame_ids[idx].is_none() {
            self.frame_ids[idx] = Some(frame.clone());
        }
        let site_from_sensor = match self.site_from_sensor[idx] {
            Some(t) => t,
            None => {
                let t = self.tf.lookup(&self.fixed_frame, frame).with_context(|| {
                    format!(
                        "sensor topic {} (frame `{frame}`) cannot be placed in the site frame `{}`: \
                         no /tf_static chain and no --site entry for it",
                        self.topics[idx], self.fixed_frame
                    )
                })?;
                self.site_from_sensor[idx] = Some(t);
                t
            }
        };
        Ok(Some(SensorInput {
            sensor: idx,
            stamp_ns,
            frame_id: frame.clone(),
            site_from_sensor,
            cloud: DecodedCloud {
                xyz: cloud.xyz,
                time_offset_ns: cloud.time_offset_ns,
                intensity: cloud.intensity,
            },
        }))
    }
}

/// Adds a `/tf_static` message's transforms to `tree` (a later transform of an edge replaces an
/// earlier one; a non-finite transform is skipped with a warning).
pub fn add_transforms(tree: &mut TfTree, tf: &TFMessage) -> anyhow::Result<()> {
    for t in &tf.transforms {
        let tr = &t.transform.translation;
        let q = &t.transform.rotation;
        let Some(iso) = isometry_from_ros([tr.x, tr.y, tr.z], [q.x, q.y, q.z, q.w]) else {
            tracing::warn!(parent = %t.header.frame_id, child = %t.child_frame_id, "skipping non-finite /tf_static transform");
            continue;
        };
        tree.insert(&t.header.frame_id, &t.child_frame_id, iso)?;
    }
    Ok(())
}

/// Reads a site description (as `rsu simulate` writes site.yaml).
pub fn read_site(path: &Path) -> anyhow::Result<SiteDescription> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading site config {}", path.display()))?;
    serde_norway::from_str::<SiteDescription>(&text)
        .with_context(|| format!("parsing site config {}", path.display()))
}

/// Reads a bag's /tf_static into a tree (later transforms of the same edge replace earlier ones).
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
        add_transforms(&mut tree, &tf)
            .with_context(|| format!("/tf_static in {}", reader.path().display()))?;
    }
    Ok(tree)
}

/// What a callback tells [`BagSource::for_each_input`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    /// Go on reading.
    Continue,
    /// Stop reading (the rest of the bag is not wanted).
    Stop,
}

/// A bag opened for labeling: the reader, the sorted sensor topics and their placer.
#[derive(Debug)]
pub struct BagSource {
    /// The reader.
    pub reader: BagReader,
    /// The sensors.
    pub placer: SensorPlacer,
}

/// Where a bag's sensors and frames come from.
#[derive(Debug, Clone, Default)]
pub struct BagSourceOptions {
    /// Sensor topics; empty: every `sensor_msgs/msg/PointCloud2` topic of the bag.
    pub topics: Vec<String>,
    /// A site description whose sensor poses override /tf_static.
    pub site: Option<PathBuf>,
    /// The fixed (site) frame; default: the site file's, else the root of the /tf_static tree.
    pub fixed_frame: Option<String>,
}

impl BagSource {
    /// Opens a bag and resolves its sensors (DESIGN.md's `rsu label` rules for topics,
    /// extrinsics and the fixed frame); errors name what is missing.
    pub fn open(bag: &Path, options: &BagSourceOptions) -> anyhow::Result<Self> {
        let reader =
            BagReader::open(bag).with_context(|| format!("opening bag {}", bag.display()))?;
        let topics = sensor_topics(&reader, bag, &options.topics)?;
        let site = options.site.as_deref().map(read_site).transpose()?;
        let tf = read_tf_static(&reader)?;
        let poses: Vec<Option<Isometry3<f64>>> = topics
            .iter()
            .map(|t| {
                site.as_ref()
                    .and_then(|s| s.sensors.iter().find(|ss| &ss.topic == t))
                    .map(|ss| ss.site_from_sensor())
            })
            .collect();
        let unplaced: Vec<&str> = topics
            .iter()
            .zip(&poses)
            .filter(|(_, p)| p.is_none())
            .map(|(t, _)| t.as_str())
            .collect();
        if tf.is_empty() && !unplaced.is_empty() {
            bail!(
                "bag {} has no /tf_static and no --site config places sensor topic(s) {}: \
                 cannot put their clouds in the site frame",
                bag.display(),
                unplaced.join(", ")
            );
        }
        let fixed_frame = match (&options.fixed_frame, &site) {
            (Some(f), _) => f.clone(),
            (None, Some(s)) => s.site_frame.clone(),
            (None, None) => tf
                .root()
                .context("choosing the fixed frame from /tf_static (use --fixed-frame)")?,
        };
        Ok(Self {
            reader,
            placer: SensorPlacer::new(topics, poses, tf, fixed_frame),
        })
    }

    /// Messages of the first sensor topic in the bag (the frames to expect).
    pub fn expected_frames(&self) -> u64 {
        self.placer
            .topics()
            .first()
            .and_then(|t| self.reader.topic(t))
            .map_or(0, |t| t.message_count)
    }

    /// Streams every sensor message of the bag, in the bag's order, as [`SensorInput`] into
    /// `each` until it says [`Flow::Stop`]; malformed messages are counted and skipped. Returns
    /// the bag error that ended reading early, if any (the messages before it were delivered).
    pub fn for_each_input(
        &mut self,
        mut each: impl FnMut(SensorInput) -> anyhow::Result<Flow>,
    ) -> anyhow::Result<Option<String>> {
        let topics = self.placer.topics().to_vec();
        let filter = ReadFilter {
            topics: Some(topics.iter().cloned().collect()),
            ..ReadFilter::all()
        };
        for m in self.reader.messages(&filter) {
            let msg: BagMessage = match m {
                Ok(m) => m,
                Err(e) => return Ok(Some(format!("{e}"))),
            };
            let Ok(idx) = topics.binary_search(&msg.topic) else {
                continue;
            };
            let Some(input) = self.placer.decode_cdr(idx, &msg.data, msg.log_time_ns)? else {
                continue;
            };
            if each(input)? == Flow::Stop {
                break;
            }
        }
        Ok(None)
    }
}

/// The sensor topics of a bag, sorted: `requested` (each must be a cloud topic of the bag) or
/// every PointCloud2 topic.
fn sensor_topics(
    reader: &BagReader,
    bag: &Path,
    requested: &[String],
) -> anyhow::Result<Vec<String>> {
    let cloud_topics: Vec<String> = reader
        .topics()
        .iter()
        .filter(|t| t.type_name == PointCloud2::ROS_NAME)
        .map(|t| t.name.clone())
        .collect();
    let mut topics: Vec<String> = if requested.is_empty() {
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
        cloud_topics
    } else {
        for t in requested {
            if !cloud_topics.contains(t) {
                bail!(
                    "--topics {t}: not a {} topic of bag {} (its cloud topics: {})",
                    PointCloud2::ROS_NAME,
                    bag.display(),
                    cloud_topics.join(", ")
                );
            }
        }
        requested.to_vec()
    };
    topics.sort();
    topics.dedup();
    Ok(topics)
}
