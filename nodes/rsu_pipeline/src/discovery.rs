//! The discovery core: sensor clouds in, discovered-object frames out.
//!
//! ```text
//! SensorInput ─► site transform ─► ApproxSync by header stamp ─► SyncFrame
//!   ─► Discoverer (ground model, sliding window, scene flow where configured, clustering,
//!      box fitting, scores) ─► DiscoveredObjectArray
//! ```
//!
//! The same struct runs inside `rsu label` and inside the `rsu_discovery` node: time is the
//! clouds' header stamps, never a clock.

use std::collections::BTreeMap;

use nalgebra::Isometry3;
use rsu_msgs::rsu::DiscoveredObjectArray;
use rsu_perception::discovery::modest::{PpParams, Traversals};
use rsu_perception::discovery::{
    BoxPrior, BoxSource, DiscoveredObject, Discoverer, DiscoveryParams, FrameStats, PriorParams,
    SensorCloud, SiteMemory, SiteObservation, SyncFrame,
};
use rsu_perception::ground::{GroundModel, GroundParamsError};
use rsu_perception::sync::{ApproxSync, Group, SyncStats};
use rsu_perception::transform::transform_points;

use crate::convert::{ObjectFrame, to_discovered_msg};
use crate::edge::{BagSource, Flow, SensorInput};

/// The stamp difference below which the sync's lateness never falls, nanoseconds: a group is
/// decided once messages at least twice this much (or twice the sync gap, if larger) newer than
/// its window have been seen.
const MIN_LATENESS_NS: i64 = 50_000_000;

/// Errors of the discovery core.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DiscoveryCoreError {
    /// The ground parameters are invalid.
    #[error("discovery parameters: {0}")]
    Params(#[from] GroundParamsError),
    /// A cloud for a sensor the core was not built with.
    #[error("sensor index {index} is out of range: the site has {sensors} sensors")]
    UnknownSensor {
        /// The index given.
        index: usize,
        /// Sensors of the core.
        sensors: usize,
    },
    /// The site has no sensors or more than a point source can name.
    #[error("a site needs 1 to 255 sensor topics, got {0}")]
    SensorCount(usize),
}

/// One sensor's cloud in the site frame, waiting in the sync.
#[derive(Debug, Clone)]
struct SiteCloud {
    xyz: Vec<[f32; 3]>,
    time_offset_ns: Vec<u32>,
    intensity: Vec<f32>,
}

/// Sensor clouds -> synchronized site-frame frames: the site transform of each cloud and the
/// approximate-time sync of the sensors by header stamp.
#[derive(Debug, Clone)]
pub struct FrameAssembler {
    sync: ApproxSync<SiteCloud>,
    origins: Vec<Option<[f32; 3]>>,
}

impl FrameAssembler {
    /// An assembler for `sensors` sensors whose stamps within one frame differ by at most
    /// `max_gap_ns`.
    pub fn new(topics: Vec<String>, max_gap_ns: i64) -> Self {
        let n = topics.len();
        let lateness_ns = max_gap_ns.max(MIN_LATENESS_NS).saturating_mul(2);
        Self {
            sync: ApproxSync::new(topics, max_gap_ns, lateness_ns),
            origins: vec![None; n],
        }
    }

    /// Takes one cloud; returns the frames it completed, oldest first.
    pub fn push(&mut self, input: SensorInput) -> Result<Vec<SyncFrame>, DiscoveryCoreError> {
        let sensors = self.origins.len();
        if input.sensor >= sensors {
            return Err(DiscoveryCoreError::UnknownSensor {
                index: input.sensor,
                sensors,
            });
        }
        let t = input.site_from_sensor;
        self.origins[input.sensor] = Some(origin_of(&t));
        let mut xyz = input.cloud.xyz;
        transform_points(&t, &mut xyz);
        let cloud = SiteCloud {
            xyz,
            time_offset_ns: input.cloud.time_offset_ns,
            intensity: input.cloud.intensity,
        };
        let groups = self.sync.push(input.sensor, input.stamp_ns, cloud);
        Ok(groups.into_iter().map(|g| self.to_frame(g)).collect())
    }

    /// Emits every frame still waiting (end of input).
    pub fn finish(&mut self) -> Vec<SyncFrame> {
        let groups = self.sync.finish();
        groups.into_iter().map(|g| self.to_frame(g)).collect()
    }

    /// The sync's counters.
    pub fn stats(&self) -> &SyncStats {
        self.sync.stats()
    }

    fn to_frame(&self, g: Group<SiteCloud>) -> SyncFrame {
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
                        origin_site: self.origins[i],
                        intensity: c.intensity,
                    }
                })
                .collect(),
        }
    }
}

/// One frame the discovery core produced.
#[derive(Debug, Clone)]
pub struct DiscoveredFrame {
    /// The message (what the discovery node publishes on `/rsu/discovered`).
    pub msg: DiscoveredObjectArray,
    /// The frame's counters.
    pub stats: FrameStats,
    /// The synchronized frame itself (all its points in the site frame), for rendering.
    pub frame: SyncFrame,
}

/// The discovery core: frame sync of N sensors, site transforms, and the discoverer (sliding
/// window, scene flow where configured, ground model, clustering, box fitting).
#[derive(Debug)]
pub struct DiscoveryCore {
    assembler: FrameAssembler,
    discoverer: Discoverer,
    topics: Vec<String>,
    max_gap_ns: i64,
    site_frame: String,
    /// Frame id of each sensor (its topic until a cloud has told it).
    sensor_names: Vec<String>,
    /// Frames whose clustering call failed (they yield no objects), by error kind
    /// ([`FrameStats::clustering_error`]).
    clustering_errors: BTreeMap<&'static str, u64>,
    /// The site memory of earlier recordings, when one was loaded (it filters structure).
    memory: Option<SiteMemory>,
    /// This run's observation of the site (every object, before the memory's filter).
    observation: SiteObservation,
    /// Objects the memory dropped as structure so far.
    site_structure: u64,
}

impl DiscoveryCore {
    /// A core for the sensor `topics` (sorted), with an empty ground model learned as frames
    /// arrive (per-frame fallback until it is learned).
    pub fn new(
        params: DiscoveryParams,
        topics: Vec<String>,
        max_gap_ns: i64,
        site_frame: String,
    ) -> Result<Self, DiscoveryCoreError> {
        let n = Self::check_sensors(&topics)?;
        let discoverer = Discoverer::new(params, n)?;
        Ok(Self::with_discoverer(
            discoverer, topics, max_gap_ns, site_frame,
        ))
    }

    /// A core starting from a learned (e.g. loaded) ground model.
    pub fn with_ground(
        params: DiscoveryParams,
        ground: GroundModel,
        topics: Vec<String>,
        max_gap_ns: i64,
        site_frame: String,
    ) -> Result<Self, DiscoveryCoreError> {
        let n = Self::check_sensors(&topics)?;
        let discoverer = Discoverer::with_ground(params, ground, n);
        Ok(Self::with_discoverer(
            discoverer, topics, max_gap_ns, site_frame,
        ))
    }

    fn check_sensors(topics: &[String]) -> Result<u32, DiscoveryCoreError> {
        match topics.len() {
            n @ 1..=255 => Ok(n as u32),
            n => Err(DiscoveryCoreError::SensorCount(n)),
        }
    }

    fn with_discoverer(
        discoverer: Discoverer,
        topics: Vec<String>,
        max_gap_ns: i64,
        site_frame: String,
    ) -> Self {
        Self {
            assembler: FrameAssembler::new(topics.clone(), max_gap_ns),
            observation: SiteObservation::new(&discoverer.params().site_memory),
            memory: None,
            site_structure: 0,
            discoverer,
            sensor_names: topics.clone(),
            topics,
            max_gap_ns,
            site_frame,
            clustering_errors: BTreeMap::new(),
        }
    }

    /// A fresh assembler with this core's sensors and sync gap, for a pass over the input that
    /// only learns the ground ([`Self::learn_ground`]) or builds MODEST's traversals.
    pub fn new_assembler(&self) -> FrameAssembler {
        FrameAssembler::new(self.topics.clone(), self.max_gap_ns)
    }

    /// Integrates a frame into the ground model only (no discovery).
    pub fn learn_ground(&mut self, frame: &SyncFrame) {
        self.discoverer.learn_ground(frame);
    }

    /// Makes the single-scale clusterer the MODEST baseline (see [`Discoverer::set_traversals`]).
    pub fn set_traversals(&mut self, traversals: Traversals, pp: PpParams) {
        self.discoverer.set_traversals(traversals, pp);
    }

    /// The ground model as learned so far (to save beside the labels or for the next start).
    pub fn ground(&self) -> &GroundModel {
        self.discoverer.ground()
    }

    /// Filters the objects of the frames discovered next by a site memory of earlier recordings
    /// (objects on its permanent structure are dropped and counted).
    pub fn set_site_memory(&mut self, memory: SiteMemory) {
        self.memory = Some(memory);
    }

    /// The site memory with this run added (the loaded one, or an empty one, plus what this run
    /// observed; unchanged when the run was too short to vote), to save for the next run.
    pub fn updated_site_memory(&self) -> SiteMemory {
        let mut m = self.memory.clone().unwrap_or_default();
        m.add_recording(&self.observation, &self.discoverer.params().site_memory);
        m
    }

    /// Objects dropped as site structure by the loaded memory so far.
    pub fn site_structure_dropped(&self) -> u64 {
        self.site_structure
    }

    /// The sync's counters (groups, frames without each sensor, late messages).
    pub fn sync_stats(&self) -> &SyncStats {
        self.assembler.stats()
    }

    /// Frames discovered so far whose clustering call failed, by error kind (those frames have
    /// no objects; a healthy run has none).
    pub fn clustering_errors(&self) -> &BTreeMap<&'static str, u64> {
        &self.clustering_errors
    }

    /// The site (fixed) frame the output is in.
    pub fn site_frame(&self) -> &str {
        &self.site_frame
    }

    /// Takes one sensor's cloud; returns the frames it completed, discovered, oldest first
    /// ([`Self::assemble`], then [`Self::discover`] on each frame).
    pub fn push(&mut self, input: SensorInput) -> Result<Vec<DiscoveredFrame>, DiscoveryCoreError> {
        let frames = self.assemble(input)?;
        Ok(frames.into_iter().map(|f| self.discover(f)).collect())
    }

    /// Discovers every frame still waiting in the sync (end of input).
    pub fn finish(&mut self) -> Vec<DiscoveredFrame> {
        let frames = self.finish_sync();
        frames.into_iter().map(|f| self.discover(f)).collect()
    }

    /// The first half of [`Self::push`]: puts the cloud in the site frame and through the sync;
    /// returns the frames it completed, to be given to [`Self::discover`] in order.
    pub fn assemble(&mut self, input: SensorInput) -> Result<Vec<SyncFrame>, DiscoveryCoreError> {
        if let Some(name) = self.sensor_names.get_mut(input.sensor)
            && *name != input.frame_id
            && !input.frame_id.is_empty()
        {
            name.clone_from(&input.frame_id);
        }
        self.assembler.push(input)
    }

    /// Names the sensors (their frame ids) in the messages of the frames discovered next, as
    /// [`Self::assemble`] does from each cloud; for a caller that synchronizes frames with its
    /// own [`FrameAssembler`] (the discovery node's receive side).
    pub fn set_sensor_names(&mut self, names: Vec<String>) {
        if names.len() == self.sensor_names.len() {
            self.sensor_names = names;
        }
    }

    /// The first half of [`Self::finish`]: the frames still waiting in the sync.
    pub fn finish_sync(&mut self) -> Vec<SyncFrame> {
        self.assembler.finish()
    }

    /// Discovers one synchronized frame (the frames [`Self::push`] completes go through here).
    pub fn discover(&mut self, frame: SyncFrame) -> DiscoveredFrame {
        let (objects, stats) = self.discoverer.process(&frame);
        if let Some(kind) = stats.clustering_error {
            *self.clustering_errors.entry(kind).or_default() += 1;
        }
        self.discovered(frame, objects, stats)
    }
    /// The frame with its objects as the message the next cores take: the site observed, then
    /// the loaded memory's structure dropped.
    fn discovered(
        &mut self,
        frame: SyncFrame,
        mut objects: Vec<DiscoveredObject>,
        mut stats: FrameStats,
    ) -> DiscoveredFrame {
        self.observation.observe(objects.iter().map(|o| &o.fitted));
        if let Some(m) = &self.memory {
            let p = &self.discoverer.params().site_memory;
            let before = objects.len();
            objects.retain(|o| !m.is_structure(&o.fitted, p));
            stats.site_structure = (before - objects.len()) as u32;
            stats.objects = objects.len() as u32;
            self.site_structure += u64::from(stats.site_structure);
        }
        let objects = ObjectFrame {
            stamp_ns: frame.stamp_ns,
            objects,
        };
        DiscoveredFrame {
            msg: to_discovered_msg(&objects, &self.site_frame, &self.sensor_names),
            stats,
            frame,
        }
    }

    /// The objects of boxes another detector found in one synchronized frame (self-training's
    /// pseudo-labels, the detector node): each box with the frame's non-ground points inside it
    /// ([`Discoverer::objects_in_boxes`]), as the message the tracker and recorder cores take.
    pub fn boxes_frame(
        &mut self,
        frame: SyncFrame,
        boxes: &[BoxPrior],
        prior: &PriorParams,
    ) -> DiscoveredFrame {
        let objects = self.discoverer.objects_in_boxes(&frame, boxes, prior);
        let stats = FrameStats {
            learned_ground: self.discoverer.ground().is_learned(),
            objects: objects.len() as u32,
            ..FrameStats::default()
        };
        self.discovered(frame, objects, stats)
    }

    /// The objects of one frame from a box source (the detector of `source: detector`): its
    /// boxes of the frame through [`Self::boxes_frame`].
    pub fn detect(
        &mut self,
        frame: SyncFrame,
        source: &mut dyn BoxSource,
        prior: &PriorParams,
    ) -> DiscoveredFrame {
        let boxes = source.boxes(&frame);
        self.boxes_frame(frame, &boxes, prior)
    }
}

/// The position of a sensor (the ray origin of its points) in the site frame, metres.
fn origin_of(site_from_sensor: &Isometry3<f64>) -> [f32; 3] {
    let o = site_from_sensor.translation.vector;
    [o.x as f32, o.y as f32, o.z as f32]
}

/// Streams a bag's synchronized frames through `assembler` into `each`, at most `max_frames`
/// (the sync is flushed at the end unless that many were delivered); returns the bag error that
/// ended reading early, if any (the frames before it were delivered).
pub fn for_each_frame(
    src: &mut BagSource,
    assembler: &mut FrameAssembler,
    max_frames: Option<usize>,
    mut each: impl FnMut(SyncFrame) -> anyhow::Result<()>,
) -> anyhow::Result<Option<String>> {
    let mut done = 0_usize;
    let full = |done: usize| max_frames.is_some_and(|n| done >= n);
    let bag_error = src.for_each_input(|input| {
        for f in assembler.push(input)? {
            each(f)?;
            done += 1;
            if full(done) {
                return Ok(Flow::Stop);
            }
        }
        Ok(Flow::Continue)
    })?;
    if !full(done) {
        for f in assembler.finish() {
            if full(done) {
                break;
            }
            each(f)?;
            done += 1;
        }
    }
    Ok(bag_error)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A frame of one sensor: a 20 m x 20 m grid of points at z = 0 and a 2 m x 1 m block above.
    fn frame(stamp_ns: i64) -> SyncFrame {
        let mut xyz = Vec::new();
        for i in 0..100 {
            for j in 0..100 {
                xyz.push([i as f32 * 0.2 - 10.0, j as f32 * 0.2 - 10.0, 0.0]);
            }
        }
        for i in 0..20 {
            for j in 0..10 {
                xyz.push([i as f32 * 0.1, j as f32 * 0.1, 1.0]);
            }
        }
        SyncFrame {
            stamp_ns,
            clouds: vec![SensorCloud {
                sensor: 0,
                time_s: Vec::new(),
                xyz_site: xyz,
                origin_site: None,
                intensity: Vec::new(),
            }],
        }
    }

    #[test]
    fn counts_frames_whose_clustering_failed_by_kind() {
        let mut params = DiscoveryParams {
            window_frames: 1,
            ..DiscoveryParams::default()
        };
        // A radius DBSCAN refuses: every frame's clustering call fails.
        params.multi_scale.eps_m = 0.0;
        let mut core =
            DiscoveryCore::new(params, vec!["/lidar".to_owned()], 50_000_000, "site".into())
                .expect("one sensor");
        assert!(core.clustering_errors().is_empty());
        for k in 0..3 {
            let f = core.discover(frame(k * 100_000_000));
            assert_eq!(f.stats.clustering_error, Some("InvalidEps"));
            assert!(f.msg.objects.is_empty());
        }
        assert_eq!(
            core.clustering_errors(),
            &BTreeMap::from([("InvalidEps", 3)])
        );
    }

    /// A frame of flat ground with a solid car-sized block (4.4 x 1.8 x 1.5 m, its top and two
    /// sides sampled every 0.1 m) centred at `(x, 5)`.
    fn frame_with_block(stamp_ns: i64, x: f32) -> SyncFrame {
        let mut f = frame(stamp_ns);
        let pts = &mut f.clouds[0].xyz_site;
        for i in 0..=44 {
            let px = x - 2.2 + i as f32 * 0.1;
            for j in 0..=18 {
                pts.push([px, 4.1 + j as f32 * 0.1, 1.5]);
            }
            for k in 1..15 {
                pts.push([px, 4.1, k as f32 * 0.1]);
            }
        }
        for j in 0..=18 {
            for k in 1..15 {
                pts.push([x - 2.2, 4.1 + j as f32 * 0.1, k as f32 * 0.1]);
            }
        }
        f
    }

    #[test]
    fn a_site_memory_drops_structure_static_in_every_recording_and_nothing_else() {
        let mut params = DiscoveryParams {
            window_frames: 1,
            ..DiscoveryParams::default()
        };
        params.site_memory.min_frames = 5;
        let core = |memory: Option<SiteMemory>| {
            let mut c = DiscoveryCore::new(
                params.clone(),
                vec!["/lidar".to_owned()],
                50_000_000,
                "site".into(),
            )
            .expect("one sensor");
            if let Some(m) = memory {
                c.set_site_memory(m);
            }
            c
        };
        // Three recordings of a block that never moves.
        let mut memory = None;
        for _ in 0..3 {
            let mut c = core(memory.take());
            for k in 0..6 {
                let f = c.discover(frame_with_block(k * 100_000_000, 0.0));
                assert_eq!(f.msg.objects.len(), 1, "the block is discovered");
                assert_eq!(f.stats.site_structure, 0, "fewer than 3 recordings");
            }
            memory = Some(c.updated_site_memory());
        }
        let memory = memory.expect("three recordings");
        assert_eq!(memory.recordings, 3);
        // The fourth recording: the block is dropped and counted; a block 3 m away is not.
        let mut c = core(Some(memory.clone()));
        let f = c.discover(frame_with_block(0, 0.0));
        assert!(f.msg.objects.is_empty());
        assert_eq!((f.stats.site_structure, f.stats.objects), (1, 0));
        let f = c.discover(frame_with_block(100_000_000, -3.0));
        assert_eq!(f.msg.objects.len(), 1);
        assert_eq!(c.site_structure_dropped(), 1);
        // Too short a recording leaves the memory as it was.
        assert_eq!(c.updated_site_memory(), memory);
    }

    #[test]
    fn healthy_frames_count_no_clustering_error() {
        let params = DiscoveryParams {
            window_frames: 1,
            ..DiscoveryParams::default()
        };
        let mut core =
            DiscoveryCore::new(params, vec!["/lidar".to_owned()], 50_000_000, "site".into())
                .expect("one sensor");
        let f = core.discover(frame(0));
        assert_eq!(f.stats.clustering_error, None);
        assert!(core.clustering_errors().is_empty());
    }
}
