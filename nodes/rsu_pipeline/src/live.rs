//! The discovery core as a live node runs it, split where the node splits it: the cheap receive
//! side ([`DiscoveryIntake`]: decode, placement, frame sync) and the heavy side
//! ([`DiscoveryWorker`]: ground warm-up and discovery), with a bounded [`FrameQueue`] between
//! them. Clock-free and thread-free: the node owns the threads and the DDS endpoints.
//!
//! ```text
//! PointCloud2 (any arrival order) ─► DiscoveryIntake ─► IntakeFrame ─► FrameQueue (bounded,
//!   /tf_static or site file ──────────┘  (site frame     drops the oldest when full and frames
//!                                         from the tf     older than max age, counted)
//!                                         root)                 │
//!                                                               ▼
//!                                   DiscoveryWorker: first N frames learn the ground, then every
//!                                   frame is discovered in order ─► DiscoveredObjectArray
//! ```
//!
//! Fed the clouds of a bag in the bag's order, the two halves make exactly the calls `rsu label`
//! makes (same warm-up frames, same frames discovered in the same order), so a replay through
//! the nodes writes the labels the offline run writes.

use std::collections::VecDeque;

use nalgebra::Isometry3;
use rsu_msgs::sensor_msgs::PointCloud2;
use rsu_msgs::tf2_msgs::TFMessage;
use rsu_perception::discovery::{BoxSource, DiscoveryParams, PriorParams, SiteMemory, SyncFrame};
use rsu_perception::ground::GroundModel;
use rsu_perception::sim::SiteDescription;
use rsu_perception::sync::SyncStats;
use rsu_perception::transform::TfTree;

use crate::discovery::{DiscoveredFrame, DiscoveryCore, DiscoveryCoreError, FrameAssembler};
use crate::edge::{SensorPlacer, add_transforms};

/// Clouds held at most while the transforms that place them are unknown (the /tf_static sample
/// and the first clouds race each other at start-up); beyond it the oldest is dropped.
pub const MAX_PENDING_CLOUDS: usize = 64;

/// A synchronized frame from the intake, with what the worker needs to discover it as
/// `rsu label` would.
#[derive(Debug, Clone)]
pub struct IntakeFrame {
    /// The frame (site frame).
    pub frame: SyncFrame,
    /// The sensors' names (frame ids, or topics until a cloud told them) when the frame was
    /// completed.
    pub sensor_names: Vec<String>,
    /// The site (fixed) frame.
    pub site_frame: String,
}

/// Counters of the intake.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct IntakeCounts {
    /// Clouds received, per sensor (sorted topics).
    pub received: Vec<u64>,
    /// Clouds dropped because no transform placed their sensor before too many others waited
    /// (or the input ended), per sensor.
    pub unplaced: Vec<u64>,
}

/// The receive side of the discovery node: PointCloud2 samples and /tf_static in, synchronized
/// site-frame frames out.
#[derive(Debug)]
pub struct DiscoveryIntake {
    topics: Vec<String>,
    site_poses: Vec<Option<Isometry3<f64>>>,
    /// The fixed frame asked for (params or site file); `None`: the root of the tf tree.
    fixed_frame: Option<String>,
    max_gap_ns: i64,
    tf: TfTree,
    running: Option<(SensorPlacer, FrameAssembler)>,
    pending: VecDeque<(usize, PointCloud2)>,
    names: Vec<String>,
    counts: IntakeCounts,
}

impl DiscoveryIntake {
    /// An intake for the sensor `topics` (sorted here); `site` poses override /tf_static and
    /// give the site frame unless `fixed_frame` is set.
    pub fn new(
        mut topics: Vec<String>,
        site: Option<&SiteDescription>,
        fixed_frame: Option<String>,
        max_gap_ns: i64,
    ) -> Self {
        topics.sort();
        topics.dedup();
        let site_poses = topics
            .iter()
            .map(|t| {
                site.and_then(|s| s.sensors.iter().find(|ss| &ss.topic == t))
                    .map(|ss| ss.site_from_sensor())
            })
            .collect();
        let fixed_frame = fixed_frame.or_else(|| site.map(|s| s.site_frame.clone()));
        let n = topics.len();
        let mut intake = Self {
            names: topics.clone(),
            topics,
            site_poses,
            fixed_frame,
            max_gap_ns,
            tf: TfTree::new(),
            running: None,
            pending: VecDeque::new(),
            counts: IntakeCounts {
                received: vec![0; n],
                unplaced: vec![0; n],
            },
        };
        intake.try_start();
        intake
    }

    /// The sensor topics, sorted (a cloud's sensor index is its topic's position here).
    pub fn topics(&self) -> &[String] {
        &self.topics
    }

    /// The sensor index of `topic`.
    pub fn index_of(&self, topic: &str) -> Option<usize> {
        self.topics.iter().position(|t| t == topic)
    }

    /// The site frame, once known.
    pub fn site_frame(&self) -> Option<&str> {
        self.running.as_ref().map(|(p, _)| p.fixed_frame())
    }

    /// Counters: clouds received and clouds never placed.
    pub fn counts(&self) -> &IntakeCounts {
        &self.counts
    }

    /// Clouds dropped as malformed, per sensor.
    pub fn malformed(&self) -> Vec<u64> {
        self.running.as_ref().map_or_else(
            || vec![0; self.topics.len()],
            |(p, _)| p.malformed().to_vec(),
        )
    }

    /// Clouds whose every point was NaN or infinite, per sensor.
    pub fn all_non_finite(&self) -> Vec<u64> {
        self.running.as_ref().map_or_else(
            || vec![0; self.topics.len()],
            |(p, _)| p.all_non_finite().to_vec(),
        )
    }

    /// The frame sync's counters.
    pub fn sync_stats(&self) -> SyncStats {
        self.running
            .as_ref()
            .map(|(_, a)| a.stats().clone())
            .unwrap_or_default()
    }

    /// Clouds waiting for a transform.
    pub fn pending(&self) -> usize {
        self.pending.len()
    }

    /// Adds a /tf_static message; returns the frames completed by clouds that were waiting for it.
    pub fn add_tf(&mut self, tf: &TFMessage) -> anyhow::Result<Vec<IntakeFrame>> {
        add_transforms(&mut self.tf, tf)?;
        if let Some((placer, _)) = &mut self.running {
            placer.add_tf(tf)?;
        } else {
            self.try_start();
        }
        Ok(self.retry_pending())
    }

    /// Takes one cloud of sensor `idx`; returns the frames it completed, oldest first.
    pub fn push(&mut self, idx: usize, cloud: PointCloud2) -> Vec<IntakeFrame> {
        let Some(count) = self.counts.received.get_mut(idx) else {
            return Vec::new();
        };
        *count += 1;
        if self.running.is_none() || !self.pending.is_empty() {
            self.hold(idx, cloud);
            return self.retry_pending();
        }
        match self.place(idx, &cloud) {
            Placed::Frames(f) => f,
            Placed::Unplaced => {
                self.hold(idx, cloud);
                Vec::new()
            }
        }
    }

    /// Ends the input: clouds still waiting for a transform are dropped (counted), the frames
    /// still in the sync are emitted.
    pub fn finish(&mut self) -> Vec<IntakeFrame> {
        let mut out = self.retry_pending();
        for (idx, _) in self.pending.drain(..) {
            self.counts.unplaced[idx] += 1;
        }
        if let Some((placer, assembler)) = &mut self.running {
            let site_frame = placer.fixed_frame().to_owned();
            out.extend(assembler.finish().into_iter().map(|frame| IntakeFrame {
                frame,
                sensor_names: self.names.clone(),
                site_frame: site_frame.clone(),
            }));
        }
        out
    }

    fn hold(&mut self, idx: usize, cloud: PointCloud2) {
        if self.pending.len() >= MAX_PENDING_CLOUDS
            && let Some((old, _)) = self.pending.pop_front()
        {
            self.counts.unplaced[old] += 1;
        }
        self.pending.push_back((idx, cloud));
    }

    /// Places the waiting clouds in arrival order, up to the first that still cannot be placed.
    fn retry_pending(&mut self) -> Vec<IntakeFrame> {
        let mut out = Vec::new();
        if self.running.is_none() {
            return out;
        }
        while let Some((idx, cloud)) = self.pending.pop_front() {
            match self.place(idx, &cloud) {
                Placed::Frames(f) => out.extend(f),
                Placed::Unplaced => {
                    self.pending.push_front((idx, cloud));
                    break;
                }
            }
        }
        out
    }

    fn place(&mut self, idx: usize, cloud: &PointCloud2) -> Placed {
        let Some((placer, assembler)) = &mut self.running else {
            return Placed::Unplaced;
        };
        let input = match placer.decode(idx, cloud) {
            Ok(Some(input)) => input,
            // Malformed: counted by the placer, dropped.
            Ok(None) => return Placed::Frames(Vec::new()),
            Err(_) => return Placed::Unplaced,
        };
        if let Some(name) = self.names.get_mut(input.sensor)
            && *name != input.frame_id
            && !input.frame_id.is_empty()
        {
            name.clone_from(&input.frame_id);
        }
        let site_frame = placer.fixed_frame().to_owned();
        match assembler.push(input) {
            Ok(frames) => Placed::Frames(
                frames
                    .into_iter()
                    .map(|frame| IntakeFrame {
                        frame,
                        sensor_names: self.names.clone(),
                        site_frame: site_frame.clone(),
                    })
                    .collect(),
            ),
            Err(_) => Placed::Frames(Vec::new()),
        }
    }

    /// Starts once the site frame is known: given, or the single root of the tf tree.
    fn try_start(&mut self) {
        if self.running.is_some() {
            return;
        }
        let all_placed_by_site = self.site_poses.iter().all(Option::is_some);
        let fixed_frame = match &self.fixed_frame {
            Some(f) if all_placed_by_site || !self.tf.is_empty() => f.clone(),
            Some(_) => return,
            None => match self.tf.root() {
                Ok(root) => root,
                Err(_) => return,
            },
        };
        tracing::info!(site_frame = %fixed_frame, sensors = ?self.topics, "sensors can be placed: intake started");
        let placer = SensorPlacer::new(
            self.topics.clone(),
            self.site_poses.clone(),
            self.tf.clone(),
            fixed_frame,
        );
        let assembler = FrameAssembler::new(self.topics.clone(), self.max_gap_ns);
        self.running = Some((placer, assembler));
    }
}

enum Placed {
    Frames(Vec<IntakeFrame>),
    Unplaced,
}

/// The heavy side of the discovery node: warm-up of the ground model, then discovery of every
/// frame in order.
#[derive(Debug)]
pub struct DiscoveryWorker {
    params: DiscoveryParams,
    topics: Vec<String>,
    max_gap_ns: i64,
    warmup_frames: usize,
    loaded_ground: Option<GroundModel>,
    core: Option<DiscoveryCore>,
    warmup: Vec<IntakeFrame>,
    warmup_max_age_ns: Option<i64>,
    warmup_skipped: u64,
    boxes: Option<(Box<dyn BoxSource>, PriorParams)>,
    site_memory: Option<SiteMemory>,
}

impl DiscoveryWorker {
    /// A worker for the sorted sensor `topics`. With a loaded `ground` model there is no warm-up;
    /// otherwise the first `warmup_frames` frames learn the ground before any is discovered.
    pub fn new(
        params: DiscoveryParams,
        mut topics: Vec<String>,
        max_gap_ns: i64,
        warmup_frames: usize,
        ground: Option<GroundModel>,
    ) -> Result<Self, DiscoveryCoreError> {
        topics.sort();
        topics.dedup();
        // Checks the params and the sensor count now, not at the first frame.
        DiscoveryCore::new(params.clone(), topics.clone(), max_gap_ns, String::new())?;
        let warmup_frames = if ground.is_some() { 0 } else { warmup_frames };
        Ok(Self {
            params,
            topics,
            max_gap_ns,
            warmup_frames,
            loaded_ground: ground,
            core: None,
            warmup: Vec::new(),
            warmup_max_age_ns: None,
            warmup_skipped: 0,
            boxes: None,
            site_memory: None,
        })
    }

    /// Objects on what `memory` (of earlier recordings) holds for permanent structure are
    /// dropped ([`DiscoveryCore::set_site_memory`]).
    pub fn with_site_memory(mut self, memory: SiteMemory) -> Self {
        self.site_memory = Some(memory);
        self
    }

    /// The site memory with this run added, to save for the next run (`None` before the first
    /// frame).
    pub fn updated_site_memory(&self) -> Option<SiteMemory> {
        self.core.as_ref().map(DiscoveryCore::updated_site_memory)
    }

    /// `source: detector`: every frame's objects are `source`'s boxes with their points
    /// ([`DiscoveryCore::detect`]) instead of discovery's clusters. The ground warm-up is the
    /// same (the boxes' points are the non-ground ones).
    pub fn with_box_source(mut self, source: Box<dyn BoxSource>, prior: PriorParams) -> Self {
        self.boxes = Some((source, prior));
        self
    }

    /// Live use: of the warm-up frames, only those at most `max_age_ns` older than the last one
    /// are discovered once the ground is learned (the others are seconds old by then: nobody
    /// watching live wants them). `None` (the default, and a replay) discovers every one, as
    /// `rsu label` does.
    pub fn with_warmup_max_age_ns(mut self, max_age_ns: Option<i64>) -> Self {
        self.warmup_max_age_ns = max_age_ns;
        self
    }

    /// Warm-up frames not discovered because they were older than the maximum age when the
    /// ground was learned ([`Self::with_warmup_max_age_ns`]).
    pub fn warmup_skipped(&self) -> u64 {
        self.warmup_skipped
    }

    /// Frames held for the ground warm-up so far.
    pub fn warming_up(&self) -> usize {
        self.warmup.len()
    }

    /// The ground model as learned so far (`None` before the first frame).
    pub fn ground(&self) -> Option<&GroundModel> {
        self.core.as_ref().map(DiscoveryCore::ground)
    }

    /// Frames whose clustering failed, by kind.
    pub fn clustering_errors(&self) -> Option<&std::collections::BTreeMap<&'static str, u64>> {
        self.core.as_ref().map(DiscoveryCore::clustering_errors)
    }

    /// Takes one frame; returns the frames discovered (none while warming up; the warm-up
    /// frames, in order, when it completes).
    pub fn push(&mut self, f: IntakeFrame) -> Result<Vec<DiscoveredFrame>, DiscoveryCoreError> {
        self.ensure_core(&f.site_frame)?;
        if self.warmup_frames > 0 {
            self.warmup.push(f);
            if self.warmup.len() < self.warmup_frames {
                return Ok(Vec::new());
            }
            return Ok(self.end_warmup());
        }
        Ok(vec![self.discover(f)])
    }

    /// Ends the input: a warm-up still running learns from the frames it has, which are then
    /// discovered (as `rsu label` does on a bag shorter than its warm-up).
    pub fn finish(&mut self) -> Vec<DiscoveredFrame> {
        if self.warmup_frames > 0 && !self.warmup.is_empty() {
            return self.end_warmup();
        }
        Vec::new()
    }

    fn end_warmup(&mut self) -> Vec<DiscoveredFrame> {
        self.warmup_frames = 0;
        let frames = std::mem::take(&mut self.warmup);
        let n_frames = frames.len();
        if let Some(core) = &mut self.core {
            for f in &frames {
                core.learn_ground(&f.frame);
            }
            tracing::info!(frames = frames.len(), "ground model warmed up");
        }
        let newest = frames.last().map_or(i64::MIN, |f| f.frame.stamp_ns);
        let cutoff = self
            .warmup_max_age_ns
            .map_or(i64::MIN, |age| newest.saturating_sub(age));
        let kept: Vec<IntakeFrame> = frames
            .into_iter()
            .filter(|f| f.frame.stamp_ns >= cutoff)
            .collect();
        self.warmup_skipped += (n_frames - kept.len()) as u64;
        kept.into_iter().map(|f| self.discover(f)).collect()
    }

    fn discover(&mut self, f: IntakeFrame) -> DiscoveredFrame {
        let core = self
            .core
            .as_mut()
            .expect("ensure_core ran before any frame is discovered");
        core.set_sensor_names(f.sensor_names);
        match &mut self.boxes {
            Some((source, prior)) => core.detect(f.frame, source.as_mut(), prior),
            None => core.discover(f.frame),
        }
    }

    fn ensure_core(&mut self, site_frame: &str) -> Result<(), DiscoveryCoreError> {
        if self.core.is_none() {
            let (p, t, g, s) = (
                self.params.clone(),
                self.topics.clone(),
                self.max_gap_ns,
                site_frame.to_owned(),
            );
            let mut core = match self.loaded_ground.take() {
                Some(ground) => DiscoveryCore::with_ground(p, ground, t, g, s)?,
                None => DiscoveryCore::new(p, t, g, s)?,
            };
            if let Some(m) = self.site_memory.take() {
                core.set_site_memory(m);
            }
            self.core = Some(core);
        }
        Ok(())
    }
}

/// Why [`FrameQueue`] dropped a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QueueDrop {
    /// The queue was full: the oldest waiting frame made room.
    Full,
    /// Older than the newest frame received by more than the maximum age.
    Stale,
}

/// The bounded queue between the receive side and the worker, in message time: when full the
/// oldest frame makes room; a frame taken more than `max_age_ns` older than the newest frame put
/// in is dropped instead of returned. Both are counted by the caller from what it returns.
#[derive(Debug)]
pub struct FrameQueue<T> {
    items: VecDeque<(i64, T)>,
    depth: usize,
    max_age_ns: Option<i64>,
    newest_ns: Option<i64>,
}

impl<T> FrameQueue<T> {
    /// A queue of at most `depth` (>= 1) frames; `max_age_ns` `None` never drops for age.
    pub fn new(depth: usize, max_age_ns: Option<i64>) -> Self {
        Self {
            items: VecDeque::new(),
            depth: depth.max(1),
            max_age_ns,
            newest_ns: None,
        }
    }

    /// Puts a frame stamped `stamp_ns`; returns the frame dropped to make room, if any.
    pub fn put(&mut self, stamp_ns: i64, item: T) -> Option<(i64, T)> {
        self.newest_ns = Some(self.newest_ns.map_or(stamp_ns, |n| n.max(stamp_ns)));
        let dropped = if self.items.len() >= self.depth {
            self.items.pop_front()
        } else {
            None
        };
        self.items.push_back((stamp_ns, item));
        dropped
    }

    /// Takes the oldest frame young enough; returns it and the number of stale frames dropped
    /// on the way.
    pub fn take(&mut self) -> (Option<(i64, T)>, u64) {
        let mut stale = 0;
        while let Some((stamp_ns, item)) = self.items.pop_front() {
            let too_old = match (self.max_age_ns, self.newest_ns) {
                (Some(age), Some(newest)) => newest.saturating_sub(stamp_ns) > age,
                _ => false,
            };
            if too_old {
                stale += 1;
                continue;
            }
            return (Some((stamp_ns, item)), stale);
        }
        (None, stale)
    }

    /// Changes the depth (>= 1; frames beyond a smaller depth go at the next put) and the age
    /// limit: a runtime parameter change.
    pub fn reconfigure(&mut self, depth: usize, max_age_ns: Option<i64>) {
        self.depth = depth.max(1);
        self.max_age_ns = max_age_ns;
    }

    /// Frames waiting.
    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// True when no frame waits.
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }
}

#[cfg(test)]
mod tests;
